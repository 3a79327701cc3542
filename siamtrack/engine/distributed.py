"""Process-group set-up for ``torchrun`` launches (DDP); a plain launch needs nothing."""

from __future__ import annotations

import os
from dataclasses import dataclass

import torch
import torch.distributed as dist


@dataclass(frozen=True)
class DistInfo:
    """Where this process sits in the job.

    Attributes:
        rank: Global rank (0 logs and checkpoints).
        world_size: Number of processes sharing each global batch.
        local_rank: Rank on this node (selects the CUDA device).
        local_world_size: Processes on this node (they share its CPU cores).
    """

    rank: int = 0
    world_size: int = 1
    local_rank: int = 0
    local_world_size: int = 1

    @property
    def is_main(self) -> bool:
        return self.rank == 0

    @property
    def distributed(self) -> bool:
        return self.world_size > 1


def init_distributed(device: torch.device) -> DistInfo:
    """Join the process group that ``torchrun`` describes through ``RANK``/``WORLD_SIZE``.

    Without those variables (a plain ``python``/``siamtrack-train`` launch) this
    is a single-process run and nothing is initialised. The backend is NCCL on
    CUDA and gloo on CPU.
    """
    world_size = int(os.environ.get("WORLD_SIZE", "1"))
    if world_size <= 1:
        return DistInfo()
    if not dist.is_initialized():
        dist.init_process_group("nccl" if device.type == "cuda" else "gloo")
    return DistInfo(dist.get_rank(), dist.get_world_size(), int(os.environ.get("LOCAL_RANK", "0")),
                    int(os.environ.get("LOCAL_WORLD_SIZE", str(dist.get_world_size()))))


def shutdown_distributed() -> None:
    """Leave the process group, if one was joined.

    No barrier here: after a failure on another rank it would hang; the end of
    a successful run is already synchronised by the replica check.
    """
    if dist.is_initialized():
        dist.destroy_process_group()


def max_parameter_divergence(modules: dict[str, torch.nn.Module]) -> float:
    """Largest |w − w_rank0| over all parameters and ranks (0 when replicas agree)."""
    worst = torch.zeros(1)
    for module in modules.values():
        for p in module.parameters():
            ref = p.detach().clone()
            dist.broadcast(ref, src=0)
            worst = torch.maximum(worst, (p.detach() - ref).abs().max().cpu().reshape(1))
    dist.all_reduce(worst, op=dist.ReduceOp.MAX)
    return float(worst)
