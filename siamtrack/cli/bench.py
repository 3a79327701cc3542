"""``siamtrack-bench``: throughput measurements, one sub-command per thing measured.

Usage::

    siamtrack-bench data  [pairs=96] [steps=6] [e2e_steps=0] [hydra overrides of configs/train.yaml]
    siamtrack-bench train model=siamfc [precisions=[fp32,bf16]] [channels_last=[false,true]] [curve_steps=0]
    siamtrack-bench runtime bundle=exported/demo [bundle=[exported/a,exported/b]] [threads=[1,2]] [frames=60] [profile=true]
                            [checkpoint=runs/<run>/checkpoints/step_XXXXXXXX.pt]  # torch baseline: only from an
                            # explicit checkpoint (bundle.json's recorded source is never followed on its own)
                            [backend=<name>] [backend_options={key:value}]  # the bundles' backend (onnxruntime)

Every command prints a table; ``out=<file.json>`` also writes the figures and
the machine they were measured on. The measurements live in
:mod:`siamtrack.bench`; add a command as ``name: (function(cfg), {own keys:
defaults}, help)`` in :data:`COMMANDS`. The training config is composed for
every command, so ``model=...``, ``data=...`` and ``trainer.*`` overrides apply.
"""

from __future__ import annotations

from siamtrack.bench.data import bench_data
from siamtrack.bench.runtime import bench_runtime
from siamtrack.bench.train import bench_train
from siamtrack.cli.data import run_subcommand

COMMANDS = {
    "data": (bench_data, {"pairs": 96, "steps": 6, "rounds": 3, "e2e_steps": 0},
             "generator pairs/s per worker vs. training pairs/s of the configured model"),
    "train": (bench_train, {"precisions": "[fp32,bf16]", "channels_last": "[false,true]", "steps": 6, "rounds": 3,
                            "curve_steps": 0, "out": "null"},
              "training pairs/s, GFLOP/s and fraction of a matmul peak per precision x memory format"),
    "runtime": (bench_runtime, {"bundle": "null", "checkpoint": "null", "threads": "[1,2]", "frames": 60,
                                "rounds": 3, "clip_seed": 7, "frame_size": "[288,384]", "torch": "true",
                                "profile": "false", "out": "null", "backend": "onnxruntime",
                                "backend_options": "{}"},
                "per-frame latency and fps of bundles (onnxruntime) and, with checkpoint=, the torch eager tracker"),
}


def main() -> None:
    """Console entry point."""
    run_subcommand(COMMANDS, "siamtrack-bench")


if __name__ == "__main__":
    main()
