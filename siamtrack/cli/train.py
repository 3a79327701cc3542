"""``siamtrack-train``: the Hydra training app."""

from __future__ import annotations

import sys

import torch
from hydra.core.hydra_config import HydraConfig
from hydra.utils import instantiate
from omegaconf import DictConfig, OmegaConf

from siamtrack.cli._hydra import run_hydra
from siamtrack.engine.distributed import init_distributed, shutdown_distributed
from siamtrack.engine.sweep import write_final_metrics
from siamtrack.engine.tasks import NonFiniteLossError
from siamtrack.engine.trainer import OptimConfig, Trainer, TrainerConfig, resolve_device


def build_trainer(cfg: DictConfig, run_dir: str) -> Trainer:
    """Assemble model, task, data and trainer from a composed config.

    Under ``torchrun`` this joins the process group first; every rank builds
    the same initial weights from ``cfg.seed`` (DDP also broadcasts rank 0's).
    """
    dist = init_distributed(resolve_device(cfg.trainer.device))
    torch.manual_seed(cfg.seed)
    model = instantiate(cfg.model.net)
    task = instantiate(cfg.model.task)(model=model)
    train_set = instantiate(cfg.data.train)
    val_set = instantiate(cfg.data.val) if cfg.data.get("val") is not None else None
    return Trainer(task, train_set, val_set, TrainerConfig(**cfg.trainer), OptimConfig(**cfg.optim), run_dir,
                   config=OmegaConf.to_container(cfg, resolve=True), seed=cfg.seed, dist=dist)


def _train(cfg: DictConfig) -> dict:
    run_dir = HydraConfig.get().runtime.output_dir
    trainer = build_trainer(cfg, run_dir)
    try:
        result = trainer.fit()
    except NonFiniteLossError as exc:
        print(f"error: {exc}", file=sys.stderr)
        sys.exit(1)
    finally:
        shutdown_distributed()
    if not trainer.dist.is_main:
        return result
    write_final_metrics(run_dir, list(HydraConfig.get().overrides.task), result)
    before, after = result["initial"], result["final"]
    if before and after:
        print("validation before -> after training:")
        for key in after:
            print(f"  {key:>14}: {before[key]:10.4f} -> {after[key]:10.4f}")
    print(f"checkpoint: {result['checkpoint']}")
    return result


def main() -> None:
    """Console entry point."""
    run_hydra(_train, "train")


if __name__ == "__main__":
    main()
