"""``siamtrack-bench data``: does the generator keep training fed?

It renders pairs in this process with one cv2 thread (what one DataLoader
worker does) and runs a few optimisation steps of the configured model on
pre-rendered batches (pure training consumption), in interleaved rounds so both
see the same machine load, and prints pairs/s of both and their ratio with the
configured ``trainer.num_workers``. With ``e2e_steps > 0`` it also runs the
real trainer loop (DataLoader workers and training sharing the machine) and
prints its pairs/s next to the compute-only rate.
"""

from __future__ import annotations

import tempfile
import time

import cv2
import torch

__all__ = ["bench_data"]


def _render_time(dataset, indices: range) -> float:
    """Seconds to render ``indices`` in this process with one cv2 thread (like a DataLoader worker)."""
    threads = cv2.getNumThreads()
    cv2.setNumThreads(1)
    try:
        t0 = time.perf_counter()
        for i in indices:
            dataset[i]
        return time.perf_counter() - t0
    finally:
        cv2.setNumThreads(threads)


def bench_data(cfg) -> dict[str, float]:
    """Generator pairs/s per worker vs. training pairs/s of the configured model (see module doc)."""
    from hydra.utils import instantiate
    from omegaconf import OmegaConf
    from torch.utils.data import DataLoader

    from siamtrack.engine.build import build_trainer

    opts = cfg.cli
    pairs, steps, e2e_steps = int(opts.pairs), int(opts.steps), int(opts.e2e_steps)
    dataset = instantiate(cfg.data.train)
    workers = int(cfg.trainer.num_workers)
    batch = int(cfg.trainer.batch_size)
    print(f"data: {type(dataset).__name__} ({cfg.data.exemplar_size}/{cfg.data.search_size}), "
          f"model width {cfg.model.net.backbone.get('width', '?')}, batch {batch}, "
          f"precision {cfg.trainer.precision}, channels_last {cfg.trainer.channels_last}, "
          f"torch threads {torch.get_num_threads()}, trainer.num_workers {workers}")
    OmegaConf.set_struct(cfg, False)
    cfg.data.val = None
    with tempfile.TemporaryDirectory() as run_dir:
        trainer = build_trainer(cfg, run_dir)
        loader = DataLoader(dataset, batch_size=batch, shuffle=False, num_workers=0)
        batches = [trainer.to_device(b) for b, _ in zip(loader, range(2))]

        def step(t: int) -> None:
            trainer.train_step(batches[t % len(batches)])

        step(0)  # warm-up: allocator, first-call overheads (the texture bank was built by the batches above)
        # Round-robin blocks of rendering and training: this shared machine's speed drifts by tens of
        # percent over minutes, and interleaving makes both rates see the same conditions.
        rounds = max(1, min(int(opts.rounds), steps, pairs))
        t_gen = t_train = 0.0
        next_index = 2 * batch
        for r in range(rounds):
            n = pairs // rounds + (r < pairs % rounds)
            t_gen += _render_time(dataset, range(next_index, next_index + n))
            next_index += n
            t0 = time.perf_counter()
            for t in range(steps // rounds + (r < steps % rounds)):
                step(1 + t)
            t_train += time.perf_counter() - t0
        gen, train = pairs / t_gen, steps * batch / t_train
        print(f"generator: {gen:7.1f} pairs/s per worker (one process, one cv2 thread, {pairs} pairs)")
        print(f"training:  {train:7.1f} pairs/s (compute only, {steps} steps on cached batches; "
              f"{rounds} interleaved rounds)")
        supply = gen * max(workers, 1)
        ratio = supply / train
        verdict = "OK (>= 4x)" if ratio >= 4 else "TOO SLOW (< 4x)"
        print(f"ratio:     {ratio:7.1f}x  = {max(workers, 1)} worker(s) x {gen:.1f} / {train:.1f}   {verdict}")
        result = {"generator_pairs_per_s_per_worker": gen, "training_pairs_per_s": train, "ratio": ratio}
    if e2e_steps > 0:
        OmegaConf.update(cfg, "trainer.max_steps", e2e_steps + 2)
        OmegaConf.update(cfg, "trainer.progress", False)
        OmegaConf.update(cfg, "trainer.ckpt_every", 0)
        OmegaConf.update(cfg, "trainer.images_every", 0)
        OmegaConf.update(cfg, "trainer.val_every", 0)
        with tempfile.TemporaryDirectory() as run_dir:
            trainer = build_trainer(cfg, run_dir)
            stamps: list[float] = []
            original = trainer.task.train_step

            def timed(*args, **kwargs):
                out = original(*args, **kwargs)
                stamps.append(time.perf_counter())
                return out

            trainer.task.train_step = timed
            trainer.fit()
        # Skip the first two steps: worker start-up and first batches are not the steady state.
        e2e = e2e_steps * batch / (stamps[-1] - stamps[1])
        print(f"end to end: {e2e:6.1f} pairs/s (trainer.fit, {workers} worker(s) sharing the CPU with training, "
              f"{e2e_steps} steps) = {e2e / train:.0%} of compute-only")
        result["end_to_end_pairs_per_s"] = e2e
    return result
