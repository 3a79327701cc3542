"""``siamtrack-eval``: evaluate an exported bundle and/or baselines on a benchmark.

Prints the table, writes ``success.png``, ``precision.png`` and ``results.json``
to ``output`` (see ``configs/eval.yaml``). The runtime and the synthetic
generator are imported only when needed, so baseline-only OTB runs need neither.
"""

from __future__ import annotations

import functools
from pathlib import Path
from typing import Callable

from omegaconf import DictConfig, OmegaConf

from siamtrack.cli._hydra import run_hydra
from siamtrack.data.sequence import Sequence
from siamtrack.eval.baselines import BASELINES, TemplateMatchingTracker, make_baseline
from siamtrack.eval.report import print_table, save_json, save_plots
from siamtrack.eval.runner import Tracker, evaluate_trackers


def load_benchmark(cfg: DictConfig) -> list[Sequence]:
    """The sequences named by ``cfg.benchmark`` (``synthetic`` or ``otb``)."""
    if cfg.benchmark == "synthetic":
        from siamtrack.data.sequences import synthetic_benchmark

        return synthetic_benchmark(seed=int(cfg.seed), num_sequences=int(cfg.num_sequences),
                                   length=int(cfg.length))
    if cfg.benchmark == "otb":
        if not cfg.root:
            raise ValueError("benchmark=otb needs root=<folder of OTB sequences>")
        from siamtrack.eval.otb import load_otb

        return load_otb(cfg.root)
    raise ValueError(f"unknown benchmark {cfg.benchmark!r}; choose synthetic or otb")


def _baseline_factory(name: str, cfg: DictConfig) -> Callable[[], Tracker]:
    if BASELINES.get(name) is TemplateMatchingTracker:
        return functools.partial(make_baseline, name, search_factor=float(cfg.ncc_search_factor))
    make_baseline(name)  # fail now, before any tracking, on an unknown name
    return functools.partial(make_baseline, name)


def build_trackers(cfg: DictConfig) -> dict[str, Callable[[], Tracker]]:
    """Tracker name → factory of fresh trackers: the bundle (if any), then the baselines."""
    trackers: dict[str, Callable[[], Tracker]] = {}
    if cfg.bundle:
        from siamtrack.runtime import load_tracker

        bundle = Path(cfg.bundle)
        providers = list(cfg.providers) if cfg.providers else None
        trackers[cfg.name or bundle.name] = functools.partial(
            load_tracker, bundle, providers=providers, threads=cfg.threads)
    for name in cfg.baselines or []:
        trackers[name] = _baseline_factory(name, cfg)
    if not trackers:
        raise ValueError("nothing to evaluate: give bundle=<dir> and/or baselines=[ncc,static]")
    return trackers


def _eval(cfg: DictConfig) -> None:
    trackers = build_trackers(cfg)  # before loading data: config errors should be cheap
    sequences = load_benchmark(cfg)
    results = evaluate_trackers(trackers, sequences, progress=bool(cfg.progress))
    print_table(results)
    out = Path(cfg.output)
    plots = save_plots(results, out)
    path = save_json(results, out / "results.json", extra={"config": OmegaConf.to_container(cfg, resolve=True)})
    print(f"wrote {path}, {plots[0].name}, {plots[1].name} to {out}")


def main() -> None:
    """Console entry point (``siamtrack-eval``)."""
    run_hydra(_eval, "eval")


if __name__ == "__main__":
    main()
