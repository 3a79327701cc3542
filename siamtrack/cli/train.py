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
from siamtrack.engine.checkpoint import CheckpointError, check_new_run
from siamtrack.engine.distributed import shutdown_distributed
from siamtrack.engine.run_lock import RunLockError, acquire_run_lock, release_run_lock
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
    """Hydra callback (``configs/train.yaml``): take the run folder's lock before Hydra writes ``.hydra/`` into it.

    Runs before the job starts, so of two runs started at once with the same
    ``run_name`` only the one holding the lock ever writes there: the other
    fails naming the holder and leaves the folder (``.hydra/`` included) as
    the first one wrote it. :func:`_train` re-enters the lock (as does the
    trainer) and gives it back when the run ends. A run without
    ``trainer.resume`` into a folder holding another run's checkpoints fails
    here too (:func:`~siamtrack.engine.checkpoint.check_new_run`), before its
    ``.hydra/`` would replace that run's.
    """

    def on_run_start(self, config: DictConfig, **kwargs: Any) -> None:
        run_dir = OmegaConf.select(config, "hydra.run.dir")
        if run_dir and _is_rank0():
            try:
                took = acquire_run_lock(run_dir)
                try:
                    check_new_run(run_dir, OmegaConf.select(config, "trainer.resume"))
                except CheckpointError:
                    if took:
                        release_run_lock(run_dir)
                    raise
            except (RunLockError, CheckpointError) as exc:
                print(f"error: {exc}", file=sys.stderr)
                sys.exit(1)


def _is_rank0() -> bool:
    # Under torchrun only rank 0 owns the run folder; RANK is set before Hydra starts.
    return os.environ.get("RANK", "0") == "0"


def _train(cfg: DictConfig) -> dict:
    run_dir = HydraConfig.get().runtime.output_dir
    owns_folder = _is_rank0()
    try:
        # Held from RunFolderCheck (a multirun job takes it here) until the results are written; the
        # trainer re-enters it.
        if owns_folder:
            acquire_run_lock(run_dir)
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
        if owns_folder:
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
