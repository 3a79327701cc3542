"""``siamtrack-eval``: evaluate exported bundles and baselines side by side on a benchmark.

Prints one table (rows = trackers, columns = metrics) and writes to ``output``
(see ``configs/eval.yaml``): ``results.json`` (every figure), ``summary.csv``,
``sequences.csv``, ``attributes.csv``, ``curves.csv`` and the plots
(``success.png``, ``precision.png``, ``norm_precision.png``, ``attributes.png``,
``eao.png``, ``pr.png``).

Examples::

    siamtrack-eval bundle=exported/demo baselines=[ncc,static,mil]
    siamtrack-eval bundle=[exported/a,exported/b] name=[a,b] protocols=[ope]
    siamtrack-eval bundle=null benchmark=otb root=/data/OTB100 attributes=/data/otb_attrs.txt
    siamtrack-eval bundle=exported/demo benchmark=got10k root=/data/GOT-10k split=val
    siamtrack-eval bundle=exported/demo benchmark=lasot root=/data/LaSOTBenchmark        (split=test)
    siamtrack-eval bundle=exported/demo benchmark=vot root=/data/vot2018 protocols=[ope,vot]
    siamtrack-eval bundle=exported/demo benchmark=photos baselines=[ncc,mil]   (photo_split=eval: 24 clips)
    siamtrack-eval bundle=exported/demo benchmark=realvideo split=val baselines=[ncc,mil,nanotrack] \\
        nanotrack_dir=<folder with NanoTrack v2's backbone.onnx, head.onnx>   (real clips: siamtrack-data fetch realvideo)
    siamtrack-eval -m bundle=exported/demo baselines=[] tracker.window_influence=0.1,0.3 \\
        tracker.scale_lr=0.4,0.6 sweep.metric=eao

``benchmark`` is any sequence reader of :data:`siamtrack.data.registry.READERS`
(``synthetic``, ``photos``, ``realvideo``, ``otb``, ``vot``, ``got10k``, ``vid``, ``lasot``
and whatever is registered): the datasets training reads are the benchmarks here.

With ``-m`` (Hydra multirun) each job writes its results into its own
``<sweep dir>/<job>/`` and, after the last job,
:class:`siamtrack.eval.sweep.SweepSummaryCallback` writes
``sweep_summary.json`` / ``.csv`` and prints the best setting.

The runtime (onnxruntime) and the synthetic generator are imported only when
needed, so baseline-only OTB runs need neither; torch is never imported (the
dataset registry and its readers are numpy + cv2).
"""

from __future__ import annotations

import functools
import logging
import sys
from pathlib import Path
from typing import Callable

import numpy as np
from omegaconf import DictConfig, ListConfig, OmegaConf

from siamtrack.cli._hydra import run_hydra
from siamtrack.data.readers import LoadReport, apply_attributes, load_attributes
from siamtrack.data.registry import Reader, reader_of
from siamtrack.data.sequence import Sequence
from siamtrack.eval.baselines import available_opencv_trackers, baseline_settings, make_baseline
from siamtrack.eval.detection import DetectionSettings
from siamtrack.eval.report import print_table, save_csv, save_json, save_plots
from siamtrack.eval.runner import Tracker, check_workers, evaluate_trackers
from siamtrack.eval.vot import VotSettings
from siamtrack.runtime.bundle import BundleError
from siamtrack.runtime.settings import app_backend

log = logging.getLogger(__name__)

_PROTOCOLS = ("ope", "vot", "got10k")


def _from_first_box(sequences: list[Sequence], report: LoadReport) -> list[Sequence]:
    """Each sequence from its first frame with a box (the tracker is initialised there); empty ones dropped."""
    out, late, empty = [], 0, []
    for seq in sequences:
        boxed = np.flatnonzero(np.isfinite(seq.boxes).all(1))
        if not len(boxed):
            empty.append(seq.name)
        elif boxed[0] > 0:
            late += 1
            out.append(seq.starting_at(int(boxed[0])))
        else:
            out.append(seq)
    if late:
        report.notes.append(f"{late} sequence(s) whose target appears after frame 0 start at its first box")
    if empty:
        report.notes.append(f"{len(empty)} sequence(s) without a box left out: {', '.join(empty[:5])}"
                            + (" ..." if len(empty) > 5 else ""))
    return out


def load_benchmark(cfg: DictConfig) -> tuple[Reader, list[Sequence], dict | None]:
    """Read benchmark ``cfg.benchmark``: a sequence reader of :data:`siamtrack.data.registry.READERS`.

    ``root`` and ``split`` (null: the reader's evaluation split) go to the
    reader, and so do the config keys named in its ``options`` that are not
    null (``seed``, ``num_sequences``, ``length``, ``photo_split``). A track
    that starts later than its video (VID) is evaluated from its first box.
    Logs what was read; ``attributes`` (a tags file) then re-tags the sequences.

    Returns:
        The reader, its sequences, and what its ``describe`` records for ``results.json`` (or ``None``).

    Raises:
        ValueError: on an unknown benchmark, a still-image source, or a missing root.
    """
    reader = reader_of(str(cfg.benchmark), "sequences")
    options = {k: cfg[k] for k in reader.options if cfg.get(k) is not None}
    root, report = cfg.get("root"), LoadReport()
    sequences = _from_first_box(reader(root, split=cfg.get("split") or reader.eval_split, report=report, **options),
                                report)
    report.log(log, f"benchmark {reader.name}: {report.sequences} sequences, {report.frames} frames")
    if cfg.get("attributes"):
        unknown = apply_attributes(sequences, load_attributes(cfg.attributes))
        if unknown:
            log.warning(f"{cfg.attributes} names sequences not in the benchmark: {unknown}")
    return reader, sequences, reader.describe(sequences, root, **options) if reader.describe else None


def _as_list(value) -> list:
    if value is None:
        return []
    if isinstance(value, (list, tuple, ListConfig)):
        return list(value)
    return [value]


def _baseline_names(cfg: DictConfig) -> list[str]:
    names = []
    for name in _as_list(cfg.baselines):
        # "opencv" stands for every model-free OpenCV tracker this build has (none is an error
        # only if asked for by name, so the same command works across OpenCV builds).
        names += available_opencv_trackers() if name == "opencv" else [str(name)]
    return list(dict.fromkeys(names))


def _baseline_factory(name: str, cfg: DictConfig) -> Callable[[], Tracker]:
    """Fresh trackers of baseline ``name``, its arguments from the settings it registered (``ncc_search_factor``)."""
    kwargs = {arg: cfg.get(key) for arg, key in baseline_settings(name).items() if cfg.get(key) is not None}
    make_baseline(name, **kwargs)  # fail now, before any tracking: an unavailable one, an unset nanotrack_dir
    return functools.partial(make_baseline, name, **kwargs)


def _tracker_overrides(cfg: DictConfig) -> dict:
    tracker = cfg.get("tracker")
    if not tracker:
        return {}
    values = OmegaConf.to_container(tracker, resolve=True) if isinstance(tracker, DictConfig) else dict(tracker)
    return {str(k): v for k, v in values.items() if v is not None}  # null: keep the bundle's value


def _unique_name(name: str, taken: dict) -> str:
    out, k = name, 2
    while out in taken:
        out, k = f"{name}#{k}", k + 1
    return out


def build_trackers_with_info(cfg: DictConfig) -> tuple[dict[str, Callable[[], Tracker]], dict[str, dict]]:
    """Tracker name → factory of fresh trackers, and name → description (kind, bundle, overrides).

    Bundles first (``bundle`` may be one path or a list; ``name`` likewise),
    with the ``tracker`` overrides applied to each, then the baselines.
    """
    trackers: dict[str, Callable[[], Tracker]] = {}
    info: dict[str, dict] = {}
    bundles = [str(b) for b in _as_list(cfg.bundle)]
    names = [str(n) for n in _as_list(cfg.name)]
    if names and len(names) != len(bundles):
        raise ValueError(f"name has {len(names)} entries for {len(bundles)} bundle(s)")
    overrides = _tracker_overrides(cfg)
    if bundles:
        from siamtrack.eval.bundles import BundleTrackerFactory

        for i, bundle in enumerate(bundles):
            factory = BundleTrackerFactory(bundle, overrides, allow_new_keys=bool(cfg.get("tracker_allow_new", False)),
                                           **app_backend(cfg))
            name = _unique_name(names[i] if names else Path(bundle).name, trackers)
            trackers[name], info[name] = factory, factory.info()
    elif overrides:
        raise ValueError(f"tracker overrides {overrides} given but no bundle to apply them to")
    for name in _baseline_names(cfg):
        trackers[name] = _baseline_factory(name, cfg)
        info[name] = {"kind": "baseline", "baseline": name}
    if not trackers:
        raise ValueError("nothing to evaluate: give bundle=<dir> and/or baselines=[ncc,static,mil]")
    return trackers, info


def vot_settings(cfg: DictConfig) -> VotSettings | None:
    """The VOT protocol settings, or ``None`` if ``vot`` is not among ``cfg.protocols`` (names checked here)."""
    protocols = [str(p) for p in _as_list(cfg.protocols)]
    bad = sorted(set(protocols) - set(_PROTOCOLS))
    if bad:
        raise ValueError(f"unknown protocol(s) {bad}; choose from {list(_PROTOCOLS)} (ope always runs)")
    if "vot" not in protocols:
        return None
    v = cfg.vot
    rng = v.get("eao_range")
    return VotSettings(skip=int(v.skip), burnin=int(v.burnin), overlap=str(v.overlap),
                       eao_range=None if rng in (None, "auto") else (int(rng[0]), int(rng[1])))


def _task_overrides() -> list[str]:
    try:
        from hydra.core.hydra_config import HydraConfig

        return list(HydraConfig.get().overrides.task)
    except (ImportError, ValueError):  # called outside a Hydra app (tests)
        return []


def _eval(cfg: DictConfig) -> None:
    try:
        trackers, info = build_trackers_with_info(cfg)  # before loading data: config errors should be cheap
    except (BundleError, ValueError) as exc:  # a bad bundle, an unknown backend, ...: one line naming it
        sys.exit(f"error: {exc}")
    workers = check_workers(cfg.workers)
    vot = vot_settings(cfg)
    det = cfg.detection
    detection = DetectionSettings(iou_threshold=float(det.iou_threshold),
                                  score_threshold=None if det.score_threshold is None else float(det.score_threshold))
    try:
        reader, sequences, record = load_benchmark(cfg)
    except ValueError as exc:  # an unknown benchmark (listing the registered ones), a missing root, ...
        sys.exit(f"error: {exc}")
    # The GOT-10k protocol re-scores the one-pass boxes: on by itself for benchmark=got10k, else on request.
    got10k = "got10k" in (*reader.protocols, *[str(p) for p in _as_list(cfg.protocols)])
    results = evaluate_trackers(trackers, sequences, progress=bool(cfg.progress), vot=vot, detection=detection,
                                info=info, got10k=got10k, workers=workers)
    print_table(results)
    out = Path(cfg.output)
    plots = save_plots(results, out)
    csvs = save_csv(results, out)
    extra = {"config": OmegaConf.to_container(cfg, resolve=True), "overrides": _task_overrides()}
    if record is not None:  # what the data was made from (photos: the photos' digests)
        extra[reader.name] = record
    path = save_json(results, out / "results.json", extra=extra)
    log.info(f"wrote {path.name}, {', '.join(p.name for p in csvs + plots)} to {out}")


def main() -> None:
    """Console entry point (``siamtrack-eval``)."""
    run_hydra(_eval, "eval")


if __name__ == "__main__":
    main()
