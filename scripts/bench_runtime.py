"""Tracking speed: the ONNX runtime tracker vs the torch eager tracker on the same clip.

Both trackers share the runtime's tracking code (crop, pyramid, upsampling,
window); only the backend differs. Variants run round-robin in one process,
clip by clip, because absolute times drift on a shared machine: compare the
ratios.

    python scripts/bench_runtime.py                       # default (full-width) SiamFC, untrained weights
    python scripts/bench_runtime.py --checkpoint runs/demo/checkpoints/step_00000400.pt
"""

from __future__ import annotations

import argparse
import json
import tempfile
import time
from pathlib import Path

import numpy as np
import torch
from hydra import compose, initialize_config_dir
from hydra.utils import instantiate
from omegaconf import OmegaConf

from siamtrack.cli._hydra import CONFIG_DIR
from siamtrack.data.sequences import render_sequence
from siamtrack.export.bundle_from_checkpoint import spec_from_config, synthetic_pair
from siamtrack.export.model_io import load_model
from siamtrack.export.onnx_export import export_bundle
from siamtrack.export.torch_backend import torch_tracker
from siamtrack.runtime import load_bundle_meta, load_tracker


def model_and_config(checkpoint: str | None, overrides: list[str]):
    if checkpoint:
        return load_model(checkpoint)
    with initialize_config_dir(config_dir=CONFIG_DIR, version_base="1.3"):
        cfg = compose("train", overrides=["run_name=bench", *overrides])
    config = OmegaConf.to_container(cfg, resolve=True)
    torch.manual_seed(0)
    return instantiate(cfg.model.net).eval(), config


def track_latencies(tracker, seq) -> np.ndarray:
    """Per-frame seconds of ``update`` (crop + inference + post-processing) over a clip."""
    tracker.init(seq.frame(0), seq.boxes[0])
    out = []
    for i in range(1, len(seq)):
        t = time.perf_counter()
        tracker.update(seq.frame(i))
        out.append(time.perf_counter() - t)
    return np.array(out)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--checkpoint", help="trained checkpoint (default: untrained model from configs)")
    ap.add_argument("--override", action="append", default=[], help="Hydra override, e.g. model.net.backbone.width=0.5")
    ap.add_argument("--threads", type=int, nargs="+", default=[1, 2])
    ap.add_argument("--frames", type=int, default=60)
    ap.add_argument("--rounds", type=int, default=3)
    ap.add_argument("--json", help="write the figures here")
    args = ap.parse_args()

    model, config = model_and_config(args.checkpoint, args.override)
    spec = spec_from_config(config)
    bundle = Path(tempfile.mkdtemp(prefix="bench_bundle_"))
    export_bundle(model, spec, bundle, real_pair=synthetic_pair(spec))
    meta = load_bundle_meta(bundle)
    seq = render_sequence(seed=7, index=0, length=args.frames + 1)
    width = config["model"]["net"]["backbone"].get("width", 1.0)
    print(f"model {config['model']['family']} (backbone width {width}), clip {args.frames} frames, "
          f"{meta['tracker']['scale_num']} scales, {args.rounds} rounds round-robin")
    rows = []
    for threads in args.threads:
        torch.set_num_threads(threads)
        trackers = {"onnxruntime": lambda: load_tracker(bundle, threads=threads),
                    "torch eager": lambda: torch_tracker(model, meta)}
        lat = {name: [] for name in trackers}
        for _ in range(args.rounds):
            for name, make in trackers.items():
                lat[name].append(track_latencies(make(), seq))
        for name in trackers:
            arr = np.concatenate(lat[name])
            rows.append({"threads": threads, "backend": name, "median_ms": 1e3 * float(np.median(arr)),
                         "p90_ms": 1e3 * float(np.percentile(arr, 90)), "fps": float(1.0 / arr.mean())})
        ratio = rows[-2]["fps"] / rows[-1]["fps"]
        rows[-2]["speedup_vs_torch"] = ratio
    print(f"{'threads':>7} {'backend':>12} {'median ms':>10} {'p90 ms':>8} {'fps':>7} {'onnx/torch':>10}")
    for r in rows:
        sp = f"{r['speedup_vs_torch']:.2f}x" if "speedup_vs_torch" in r else ""
        print(f"{r['threads']:>7} {r['backend']:>12} {r['median_ms']:>10.1f} {r['p90_ms']:>8.1f} {r['fps']:>7.1f} {sp:>10}")
    if args.json:
        Path(args.json).write_text(json.dumps(rows, indent=2))


if __name__ == "__main__":
    main()
