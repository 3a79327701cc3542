"""A resumable batch sampler: batch ``t`` is a pure function of ``(seed, t)``."""

from __future__ import annotations

from collections.abc import Iterator

import numpy as np
from torch.utils.data import Sampler


class StepBatchSampler(Sampler[list]):
    """Yields the index batches for steps ``start_step .. max_steps - 1``.

    Global sample ``g = t · batch_size + j`` is position ``g mod length`` of
    epoch ``g // length``'s permutation, drawn from ``(seed, epoch)``. Resuming
    at step ``K`` therefore continues with exactly the batches an
    uninterrupted run would have seen.

    Args:
        length: Dataset length.
        batch_size: Samples per step.
        seed: Shuffle seed.
        start_step: First step to yield.
        max_steps: One past the last step.
        rank: This process's rank; ranks take interleaved slices of each batch.
        world_size: Number of processes sharing a global batch.
        with_progress: Yield ``(index, t / max_steps)`` pairs instead of bare
            indices, for datasets whose items depend on how far training is
            (a curriculum: ``SyntheticPairs.wants_progress``). The progress is
            a function of the step alone, so a resumed run still sees exactly
            the batches of an uninterrupted one.
    """

    def __init__(self, length: int, batch_size: int, seed: int, start_step: int, max_steps: int,
                 rank: int = 0, world_size: int = 1, with_progress: bool = False):
        if batch_size % world_size:
            raise ValueError(f"batch size {batch_size} is not divisible by world size {world_size}")
        self.length, self.batch_size, self.seed = length, batch_size, seed
        self.start_step, self.max_steps = start_step, max_steps
        self.rank, self.world_size = rank, world_size
        self.with_progress = with_progress
        self._perm_epoch, self._perm = -1, np.empty(0, np.int64)

    def __len__(self) -> int:
        return max(0, self.max_steps - self.start_step)

    def _index(self, g: int) -> int:
        epoch = g // self.length
        if epoch != self._perm_epoch:
            self._perm = np.random.default_rng([self.seed, epoch]).permutation(self.length)
            self._perm_epoch = epoch
        return int(self._perm[g % self.length])

    def __iter__(self) -> Iterator[list[int] | list[tuple[int, float]]]:
        for t in range(self.start_step, self.max_steps):
            base = t * self.batch_size
            batch = [self._index(base + j) for j in range(self.rank, self.batch_size, self.world_size)]
            yield [(i, t / self.max_steps) for i in batch] if self.with_progress else batch
