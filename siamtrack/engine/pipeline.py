"""Train → export → evaluate: the pipeline every comparison script shares (``scripts/compare_*.py``).

:func:`train_export_evaluate` composes the training config with a set of
overrides, trains it (:func:`siamtrack.engine.build.build_trainer`), exports the
final checkpoint (:func:`siamtrack.export.bundle_from_checkpoint.export_checkpoint`)
and evaluates the bundle (:func:`siamtrack.eval.evaluate_trackers`); each run
leaves a record (``<bundle>.run.json``) so an interrupted comparison reuses what
it already has. The orchestration lives here, apart from the composition root,
which builds training objects only.
"""

from __future__ import annotations

import functools
import json
import logging
import math
import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from siamtrack.engine.build import build_trainer, compose_train_config
from siamtrack.engine.settings import ConfigError
from siamtrack.runtime.bundle import BundleMeta

__all__ = ["RunRecord", "train_export_evaluate"]

log = logging.getLogger(__name__)


@dataclass
class RunRecord:
    """What :func:`train_export_evaluate` did for one configuration.

    Attributes:
        name: The run's name (its folders under ``out``).
        overrides: The Hydra overrides it was composed with.
        checkpoint: The final checkpoint (``None`` for a reused bundle without a record of it).
        bundle: The exported bundle (``None`` with ``export=False``).
        train_seconds: Wall time of ``fit`` (NaN when reused without a record).
        initial, final: Validation metrics before and after training.
        meta: The bundle's typed ``bundle.json``.
        parity_worst_rel: Worst relative ONNX-vs-PyTorch difference of the export (``None`` when reused).
        reused: Whether an earlier run's bundle was taken instead of training.
        config: The run's resolved config (as its checkpoints store it).
        results: Benchmark name → this run's :class:`~siamtrack.eval.BenchmarkResult`.
    """

    name: str
    overrides: list[str]
    checkpoint: Path | None = None
    bundle: Path | None = None
    train_seconds: float = math.nan
    steps: int = 0
    initial: dict[str, float] = field(default_factory=dict)
    final: dict[str, float] = field(default_factory=dict)
    meta: BundleMeta | None = None
    parity_worst_rel: float | None = None
    reused: bool = False
    config: dict[str, Any] = field(default_factory=dict)
    results: dict[str, Any] = field(default_factory=dict)

    def summary(self) -> dict[str, Any]:
        """The plain-data fields (what ``<bundle>.run.json`` records), without results and metadata."""
        return {"name": self.name, "overrides": self.overrides, "checkpoint": _str(self.checkpoint),
                "bundle": _str(self.bundle), "train_seconds": self.train_seconds, "steps": self.steps,
                "initial": self.initial, "final": self.final, "config": self.config}


def _str(path: Path | None) -> str | None:
    return None if path is None else str(path)


def _reused(name: str, overrides: list[str], bundle: Path) -> RunRecord | None:
    """The record of a bundle an earlier call exported with the same overrides; ``None`` if there is none.

    Raises:
        ConfigError: when the bundle was trained with other overrides.
    """
    if not (bundle / "bundle.json").is_file():
        return None
    meta = BundleMeta.from_dict(json.loads((bundle / "bundle.json").read_text()), str(bundle / "bundle.json"))
    record = bundle.parent / f"{name}.run.json"
    legacy = bundle.parent / f"{name}.overrides.json"  # written before the run record existed
    if record.is_file():
        done = json.loads(record.read_text())
    elif legacy.is_file():
        done = {"overrides": json.loads(legacy.read_text())}
    else:
        log.info(f"[{name}] reusing {bundle} (no recorded overrides: trusting the name)")
        return RunRecord(name, overrides, bundle=bundle, meta=meta, reused=True)
    if done["overrides"] != overrides:
        raise ConfigError(f"[{name}] {bundle} was trained with {done['overrides']}, not with {overrides}; give "
                          "this set of options its own output folder, or train it again")
    log.info(f"[{name}] reusing {bundle}")
    checkpoint = done.get("checkpoint")
    return RunRecord(name, overrides, checkpoint=Path(checkpoint) if checkpoint else None, bundle=bundle,
                     train_seconds=done.get("train_seconds", math.nan), steps=done.get("steps", 0),
                     initial=done.get("initial", {}), final=done.get("final", {}), meta=meta, reused=True,
                     config=done.get("config", {}))


def train_export_evaluate(overrides: Sequence[str], out: str | Path, *, name: str,
                          benchmarks: Mapping[str, Sequence] | None = None, export: bool = True,
                          export_search_size: int | None = None, reuse: bool = False, threads: int | None = None,
                          progress: bool = False) -> RunRecord:
    """Compose ``configs/train.yaml`` with ``overrides``, train, export the checkpoint, evaluate the bundle.

    The run trains in ``<out>/runs/<name>`` and is exported to
    ``<out>/bundles/<name>`` (parity-checked,
    :func:`siamtrack.export.bundle_from_checkpoint.export_checkpoint`), with
    ``<out>/bundles/<name>.run.json`` recording the overrides, the checkpoint,
    the training time and the validation metrics. With ``reuse`` a bundle
    exported there before with the same overrides is evaluated as it is
    (an interrupted comparison goes on from there); one trained with other
    overrides is refused rather than silently compared.

    Args:
        overrides: Hydra overrides of the training config (e.g. ``["model=siamrpn", "trainer.max_steps=300"]``).
        out: Output folder of the comparison.
        name: Folder name of this run under ``out``, and its tracker name in the results.
        benchmarks: Benchmark name → sequences to evaluate the bundle on one-pass
            (:func:`siamtrack.eval.evaluate_trackers`); ``None``: no evaluation.
        export: ``False``: train only (e.g. a shared pre-training stage); no bundle, no evaluation.
        export_search_size: Search-crop side of the bundle (default: the training crop).
        reuse: Take an earlier call's bundle (see above) instead of training.
        threads: onnxruntime threads of the evaluated tracker (default: onnxruntime's).
        progress: tqdm bars while evaluating (training's are ``trainer.progress``).

    Raises:
        ConfigError: for a bad or moved setting, or a reused bundle trained with other overrides.
    """
    out, overrides = Path(out), list(overrides)
    bundle = out / "bundles" / name
    record = _reused(name, overrides, bundle) if reuse and export else None
    if record is None:
        record = _train_and_export(name, overrides, out, bundle if export else None, export_search_size)
    if record.bundle is not None and benchmarks:
        from siamtrack.eval import evaluate_trackers
        from siamtrack.runtime import load_tracker

        make = functools.partial(load_tracker, record.bundle, threads=threads)
        for bench, sequences in benchmarks.items():
            record.results[bench] = evaluate_trackers({name: make}, sequences, progress=progress)[name]
    return record


def _train_and_export(name: str, overrides: list[str], out: Path, bundle: Path | None,
                      export_search_size: int | None) -> RunRecord:
    cfg = compose_train_config(overrides)
    trainer = build_trainer(cfg, out / "runs" / name)
    start = time.perf_counter()
    result = trainer.fit()
    record = RunRecord(name, overrides, checkpoint=Path(result["checkpoint"]),
                       train_seconds=time.perf_counter() - start, steps=result["step"], initial=result["initial"],
                       final=result["final"], config=trainer.config)
    log.info(f"[{name}] trained {record.steps} steps in {record.train_seconds:.0f} s; val {record.initial} -> "
             f"{record.final}")
    if bundle is None:
        return record
    from siamtrack.export.bundle_from_checkpoint import export_checkpoint

    record.bundle = bundle
    # Before the bundle: a complete bundle always has its record.
    bundle.parent.mkdir(parents=True, exist_ok=True)
    (bundle.parent / f"{name}.run.json").write_text(json.dumps(record.summary(), indent=2, default=str) + "\n")
    record.meta, report = export_checkpoint(record.checkpoint, bundle, search_size=export_search_size)
    record.parity_worst_rel = report.worst_rel
    log.info(f"[{name}] exported {bundle} (parity worst rel {report.worst_rel:.1e})")
    return record
