"""``siamtrack-train``: the Hydra training app."""

from __future__ import annotations

import logging
import os
import sys
from typing import Any

from hydra.core.hydra_config import HydraConfig
from hydra.experimental.callback import Callback
from omegaconf import DictConfig, OmegaConf

from siamtrack.cli._hydra import run_hydra
from siamtrack.engine.build import build_trainer, check_moved_keys, check_train_config
from siamtrack.engine.checkpoint import CheckpointError
from siamtrack.engine.distributed import shutdown_distributed
from siamtrack.engine.run_lock import RunLockError, acquire_run_lock, check_run_folder_free, release_run_lock
from siamtrack.engine.settings import ConfigError
from siamtrack.engine.sweep import write_final_metrics
from siamtrack.engine.tasks import NonFiniteLossError

log = logging.getLogger(__name__)

#: Errors ``siamtrack-train`` reports as one line (exit code 1) instead of a traceback.
REPORTED_ERRORS = (ConfigError, CheckpointError, RunLockError, NonFiniteLossError)


class SettingsCheck(Callback):
    """Hydra callback (``configs/train.yaml``): refuse a bad config before Hydra writes anything.

    An unknown key, a moved one or a bad value (:func:`~siamtrack.engine.build.check_train_config`)
    ends the run as one ``error:`` line (exit code 1) before the run folder, its ``.hydra/`` or its
    log exist. Multirun jobs are checked by the trainer's build, each with its own overrides.
    """

    def on_run_start(self, config: DictConfig, **kwargs: Any) -> None:
        try:
            check_train_config(config)
        except ConfigError as exc:
            print(f"error: {exc}", file=sys.stderr)
            sys.exit(1)


class RunFolderCheck(Callback):
    """Hydra callback (``configs/train.yaml``): stop before Hydra writes ``.hydra/`` into a run folder in use.

    Runs before the job starts, so a second run with the same ``run_name``
    leaves the first one's files alone; the lock itself is taken in
    :func:`_train` (and again, re-entrantly, by the trainer).
    """

    def on_run_start(self, config: DictConfig, **kwargs: Any) -> None:
        run_dir = OmegaConf.select(config, "hydra.run.dir")
        if run_dir and _is_rank0():
            try:
                check_run_folder_free(run_dir)
            except RunLockError as exc:
                print(f"error: {exc}", file=sys.stderr)
                sys.exit(1)


def _is_rank0() -> bool:
    # Under torchrun only rank 0 owns the run folder; RANK is set before Hydra starts.
    return os.environ.get("RANK", "0") == "0"


def _train(cfg: DictConfig) -> dict:
    run_dir = HydraConfig.get().runtime.output_dir
    took_lock = False
    try:
        # Before anything is built, and held until the results are written (the trainer re-enters it).
        took_lock = _is_rank0() and acquire_run_lock(run_dir)
        trainer = build_trainer(cfg, run_dir)
        trainer.command = " ".join(["siamtrack-train", *HydraConfig.get().overrides.task])
        result = trainer.fit()
        shutdown_distributed()
        if trainer.dist.is_main:
            _report(run_dir, result)
        return result
    except REPORTED_ERRORS as exc:
        print(f"error: {exc}", file=sys.stderr)
        sys.exit(1)
    finally:
        shutdown_distributed()
        if took_lock:
            release_run_lock(run_dir)


def _report(run_dir: str, result: dict) -> None:
    write_final_metrics(run_dir, list(HydraConfig.get().overrides.task), result)
    before, after = result["initial"], result["final"]
    if before and after:
        log.info("validation before -> after training:")
        for key in after:
            log.info(f"  {key:>14}: {before[key]:10.4f} -> {after[key]:10.4f}")
    log.info(f"checkpoint: {result['checkpoint']}")


def main() -> None:
    """Console entry point."""
    try:  # before Hydra, whose own error for a key that is gone would not say where it went
        check_moved_keys(sys.argv[1:])
    except ConfigError as exc:
        print(f"error: {exc}", file=sys.stderr)
        sys.exit(1)
    run_hydra(_train, "train")


if __name__ == "__main__":
    main()
