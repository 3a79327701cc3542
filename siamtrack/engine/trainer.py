"""The one training loop every family plugs into through a :class:`~siamtrack.engine.tasks.Task`.

The loop itself is small: a step of the task, the schedules, the step count.
Everything else (run-folder lock, resume, non-finite policy, logging,
validation, images, checkpoints, signals, and any hook from config) is a
:class:`~siamtrack.engine.hooks.Hook`.
"""

from __future__ import annotations

import contextlib
import json
import logging
import os
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from types import MappingProxyType
from typing import Any

import torch
from torch.utils.data import DataLoader, Dataset

from siamtrack.data.synthetic import worker_init
from siamtrack.engine.checkpoint import (checkpoint_path, find_latest, init_from_checkpoint, load_checkpoint,
                                        save_checkpoint)
from siamtrack.engine.distributed import DistInfo
from siamtrack.engine.hooks import NONFINITE_POLICIES, Hook, check_ema_decay, check_hook_api, default_hooks, name_hooks
from siamtrack.engine.provenance import package_versions
from siamtrack.engine.sampler import StepBatchSampler
from siamtrack.engine.schedules import Multiplier
from siamtrack.engine.settings import ConfigError, check_choice, check_int, check_number
from siamtrack.engine.tasks.base import NonFiniteLossError, Task
from siamtrack.models.backbones import pretrained_records

log = logging.getLogger(__name__)

PRECISIONS = ("fp32", "bf16", "fp16")

#: ``factory(param_groups) -> optimizer``: a ``torch.optim`` class with its settings bound (``configs/optim/``).
OptimizerFactory = Callable[[list[dict[str, Any]]], torch.optim.Optimizer]
#: ``factory(total_steps) -> multiplier``: a schedule of :mod:`siamtrack.engine.schedules` with its settings bound.
ScheduleFactory = Callable[[int], Multiplier]


class _NullWriter:
    """Stands in for SummaryWriter on ranks that do not log."""

    def __getattr__(self, _name):
        return lambda *args, **kwargs: None


@dataclass
class TrainerConfig:
    """Loop settings (``configs/trainer/*.yaml``), type- and range-checked on construction.

    Attributes:
        max_steps: Optimisation steps in the whole run (the schedule spans them).
        batch_size: Pairs per step.
        precision: ``fp32``, ``bf16`` (autocast; CPU or CUDA) or ``fp16`` (CUDA, with a gradient scaler).
        channels_last: Run convolutions in NHWC memory format (faster with bf16 on CPU).
        num_workers: DataLoader worker processes (0 renders in the training process).
        log_every: Steps between TensorBoard scalars (0: never).
        val_every: Steps between validations (0: only before and after training).
        ckpt_every: Steps between checkpoints (one is always written at the end).
        resume: ``None``, ``"auto"`` (newest good checkpoint of this run) or a path.
        init_from: Checkpoint of another run whose weights under
            ``init_prefixes`` start this run (transfer, e.g. a SiamFC backbone
            for SiamRPN); used at step 0 only, a resume takes precedence.
        init_prefixes: State-dict name prefixes copied from ``init_from``.
        grad_clip: Max gradient norm, or ``None``.
        device: ``auto`` (CUDA when available), ``cpu`` or ``cuda[:i]``.
        progress: Show a tqdm bar.
        images_every: Steps between TensorBoard image grids (0: never).
        nonfinite: On a NaN/inf loss: ``stop`` (raise, naming the step) or
            ``skip`` (drop that step's update, count it, go on).
        max_nonfinite: With ``skip``, stop after this many non-finite steps in a row.
        ema: Decay of an exponential moving average of the trained network's
            weights (:class:`~siamtrack.engine.hooks.EMA`), e.g. 0.999;
            ``None`` or 0: off. When on, validation runs on the average and
            ``siamtrack-export`` exports it.
        threads: torch's intra-op threads while :meth:`Trainer.fit` runs on a
            CPU: ``auto`` (the cores this process may use minus the data
            workers, at least 1: see :func:`training_threads`), a number, or
            ``None`` (torch's default, every core). Ignored on CUDA.

    ``trainer.hooks`` (a list of ``_target_`` entries, each a
    :class:`~siamtrack.engine.hooks.Hook`) is read by the composition root,
    :func:`siamtrack.engine.build.build_trainer`.
    """

    max_steps: int = 3000
    batch_size: int = 8
    precision: str = "fp32"
    channels_last: bool = False
    num_workers: int = 1
    log_every: int = 10
    val_every: int = 500
    ckpt_every: int = 500
    resume: str | None = None
    init_from: str | None = None
    init_prefixes: tuple[str, ...] = ("backbone.",)
    grad_clip: float | None = None
    device: str = "auto"
    progress: bool = True
    images_every: int = 500
    nonfinite: str = "stop"
    max_nonfinite: int = 5
    ema: float | None = None
    threads: int | str | None = "auto"

    def __post_init__(self) -> None:
        """Type and range checks, so a bad value fails before anything is built, naming the setting.

        Raises:
            ConfigError: e.g. ``trainer.max_steps='abc' must be a positive integer``.
        """
        check_int(self.max_steps, "trainer.max_steps", 1)
        check_int(self.batch_size, "trainer.batch_size", 1)
        check_int(self.num_workers, "trainer.num_workers", 0)
        for name in ("log_every", "val_every", "ckpt_every", "images_every"):
            check_int(getattr(self, name), f"trainer.{name}", 0)
        check_int(self.max_nonfinite, "trainer.max_nonfinite", 1)
        check_choice(self.precision, "trainer.precision", PRECISIONS)
        check_choice(self.nonfinite, "trainer.nonfinite", NONFINITE_POLICIES)
        for name in ("channels_last", "progress"):
            if not isinstance(getattr(self, name), bool):
                raise ConfigError(f"trainer.{name}={getattr(self, name)!r} must be true or false")
        if self.grad_clip is not None:
            check_number(self.grad_clip, "trainer.grad_clip", 0.0, low_open=True)
        if not isinstance(self.device, str) or not self.device:
            raise ConfigError(f"trainer.device={self.device!r} must be auto, cpu, cuda or cuda:<i>")
        for name in ("resume", "init_from"):
            value = getattr(self, name)
            if value is not None and not isinstance(value, (str, os.PathLike)):
                raise ConfigError(f"trainer.{name}={value!r} must be null or a path")
        prefixes = self.init_prefixes
        if isinstance(prefixes, str) or not isinstance(prefixes, Sequence) \
                or not all(isinstance(p, str) for p in prefixes):
            raise ConfigError(f"trainer.init_prefixes={prefixes!r} must be a list of name prefixes, "
                              "e.g. [backbone.]")
        self.init_prefixes = tuple(prefixes)
        if self.ema is not None:
            check_ema_decay(self.ema, allow_off=True)
        if self.threads is not None and self.threads != "auto":
            try:
                check_int(self.threads, "trainer.threads", 1)
            except ConfigError as exc:  # name the other valid values, e.g. for a misspelt "Auto"
                raise ConfigError(f"{exc}, auto (cores / processes - workers) or null (torch's default)") from None


def usable_cores() -> int:
    """Cores this process may run on (its CPU affinity where the OS tells it, else ``os.cpu_count()``)."""
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # macOS, Windows
        return os.cpu_count() or 1


def training_threads(setting: int | str | None, num_workers: int, procs_per_node: int = 1) -> int | None:
    """torch intra-op threads for CPU training under ``trainer.threads`` (``None``: leave torch's default).

    ``auto`` leaves one core to each data worker: torch's default of one thread
    per core makes the step's threads and the workers, which render the pairs,
    preempt each other. Measured on 2 AMD EPYC cores with the demo recipe
    (``siamtrack-bench data experiment=demo e2e_steps=60``): 1 worker and 2
    threads 34-39 pairs/s, 1 worker and 1 thread 53-55 pairs/s (README: Train).

    Args:
        setting: ``trainer.threads``: ``auto``, a positive number or ``None``.
        num_workers: ``trainer.num_workers`` of each training process.
        procs_per_node: Training processes sharing this machine's cores (DDP).
    """
    if setting is None:
        return None
    if setting == "auto":
        return max(1, usable_cores() // max(1, procs_per_node) - num_workers)
    return int(setting)


def resolve_device(name: str) -> torch.device:
    """``auto`` → CUDA when available, else CPU."""
    if name == "auto":
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    return torch.device(name)


def weight_decay_groups(params: Sequence[torch.nn.Parameter],
                        lr_factors: dict[torch.nn.Parameter, float] | None = None) -> list[dict[str, Any]]:
    """Parameter groups: conv/linear weights (``ndim > 1``) with the optimiser's weight decay, the rest without.

    Biases and BatchNorm parameters get no decay, the usual practice (SiamFC's paper decays all).
    Parameters with a learning-rate factor (:meth:`Hook.lr_factors
    <siamtrack.engine.hooks.Hook.lr_factors>`) get groups of their own whose
    ``lr_factor`` entry :func:`apply_lr_factors` applies; empty groups are left out.
    """
    factors = lr_factors or {}
    groups = []
    for factor in sorted({1.0, *(factors.get(p, 1.0) for p in params)}, key=lambda f: (f != 1.0, f)):
        mine = [p for p in params if factors.get(p, 1.0) == factor]
        extra = {} if factor == 1.0 else {"lr_factor": factor}
        decay = [p for p in mine if p.ndim > 1]
        plain = [p for p in mine if p.ndim <= 1]
        if factor == 1.0 or decay:
            groups.append({"params": decay, **extra})
        if factor == 1.0 or plain:
            groups.append({"params": plain, "weight_decay": 0.0, **extra})
    return groups


def apply_lr_factors(optimizer: torch.optim.Optimizer) -> torch.optim.Optimizer:
    """Scale the rate of every group with an ``lr_factor`` (before a schedule reads the base rates)."""
    for group in optimizer.param_groups:
        group["lr"] = group["lr"] * group.get("lr_factor", 1.0)
    return optimizer


class Trainer:
    """Runs a task's steps with optimisers, schedule and precision; hooks do everything else.

    Args:
        task: What to train and how its loss is computed.
        train_set: Map-style dataset of training pairs.
        val_set: Fixed held-out pairs (rendered once and kept in memory).
        cfg: Loop settings; they also configure the built-in hooks
            (:func:`~siamtrack.engine.hooks.default_hooks`).
        optimizer: ``factory(param_groups)``, called once per entry of
            :meth:`Task.param_groups <siamtrack.engine.tasks.Task.param_groups>`
            with :func:`weight_decay_groups`.
        schedule: ``factory(total_steps) -> multiplier``; every optimiser's
            rate is its base rate times ``multiplier(step)``.
        run_dir: Folder for ``checkpoints/`` and ``tb/``.
        config: The resolved run configuration, stored in every checkpoint.
        seed: Seed of the batch order.
        dist: This process's place in a DDP job (default: single process). Each
            rank takes ``batch_size / world_size`` samples of every global batch;
            only rank 0 logs and writes checkpoints.
        hooks: Hooks beyond the built-in ones (EMA, staged training, hooks from config). Each
            gets a unique :attr:`Hook.name <siamtrack.engine.hooks.Hook.name>`, the key of its
            state in checkpoints (:func:`~siamtrack.engine.hooks.name_hooks`).
        plugins: The plugins the run's network needs (:func:`siamtrack.plugins.plugins_of_modules`),
            recorded in every checkpoint: loading one refuses unless the command line names them.

    Attributes:
        step: Steps done so far.
        batch: The current step's inputs on the device (for hooks).
        stats: The last step's statistics.
        lrs: Optimiser name → the learning rate the last step trained at (its schedule
            has moved on to the next step's rate by the time ``after_step`` runs).
        step_skipped: Whether the last step was undone by the non-finite policy.
        metrics: Validation metrics before (``initial``) and after (``final``) training.
        checkpoint: The newest checkpoint written (``checkpoint_step``: its step).
        completed: Whether :meth:`fit` ran to ``max_steps``.
    """

    def __init__(self, task: Task, train_set: Dataset, val_set: Dataset | None, cfg: TrainerConfig,
                 optimizer: OptimizerFactory, schedule: ScheduleFactory, run_dir: str | Path,
                 config: dict[str, Any], seed: int = 0, dist: DistInfo | None = None, hooks: Sequence[Hook] = (),
                 plugins: Sequence[str] = ()):
        self.task, self.train_set, self.cfg = task, train_set, cfg
        self.run_dir, self.config, self.seed = Path(run_dir), config, seed
        self.plugins = list(plugins)
        self.dist = dist or DistInfo()
        self.device = resolve_device(cfg.device)
        if self.device.type == "cuda" and self.dist.distributed:
            self.device = torch.device("cuda", self.dist.local_rank)
        if cfg.precision == "fp16" and self.device.type != "cuda":
            raise ConfigError("trainer.precision=fp16 needs CUDA; use bf16 on CPU")
        self.memory_format = torch.channels_last if cfg.channels_last else torch.contiguous_format
        # The unwrapped networks: checkpoints and eval/train switches use these.
        self.modules = dict(task.modules())
        for module in self.modules.values():
            module.to(self.device, memory_format=self.memory_format)
        if self.dist.distributed:
            from torch.nn.parallel import DistributedDataParallel as DDP

            ids = [self.device.index] if self.device.type == "cuda" else None
            task.wrap_modules(lambda m: DDP(m, device_ids=ids))
        factors: dict[torch.nn.Parameter, float] = {}
        for hook in hooks:
            factors.update(hook.lr_factors(self.modules))
        self.optimizers = {name: apply_lr_factors(optimizer(weight_decay_groups(params, factors)))
                           for name, params in task.param_groups().items()}
        multiplier = schedule(cfg.max_steps)
        self.schedulers = {n: torch.optim.lr_scheduler.LambdaLR(o, multiplier) for n, o in self.optimizers.items()}
        self.scaler = torch.amp.GradScaler("cuda") if cfg.precision == "fp16" else None
        self.step = 0
        self.skipped_steps = 0
        self.train_seconds = 0.0  # wall time in the step loop, summed over resumes (learning curves use it)
        self._loop_started: float | None = None
        self.command: str | None = None  # the command line that started the run, when a CLI sets it
        self.batch: dict[str, torch.Tensor] = {}
        self.stats: dict[str, float] = {}
        self.lrs: dict[str, float] = {}
        self.step_skipped = False
        self.grad_norms: dict[str, float] = {}
        self.metrics: dict[str, dict[str, float]] = {}
        self.checkpoint: Path | None = None
        self.checkpoint_step: int | None = None
        self.completed = False
        self._writer = None
        every = name_hooks([*default_hooks(cfg), *hooks])
        for hook in every:
            check_hook_api(hook)
        self.hooks = sorted(every, key=lambda h: h.priority)
        for hook in self.hooks:  # before the validation pairs are rendered: a bad hook setting fails first
            hook.register(self)
        self.val_batches = self._cache_val(val_set)

    # ----------------------------------------------------------------- set-up
    def _cache_val(self, val_set: Dataset | None) -> list[dict[str, torch.Tensor]]:
        if val_set is None or len(val_set) == 0:
            return []
        loader = DataLoader(val_set, batch_size=self.cfg.batch_size, shuffle=False, num_workers=0)
        return [self.to_device(b) for b in loader]

    def to_device(self, batch: dict[str, torch.Tensor]) -> dict[str, torch.Tensor]:
        """A collated batch on the training device, images in the configured memory format."""
        out = {}
        for k, v in batch.items():
            v = v.to(self.device, non_blocking=True)
            out[k] = v.contiguous(memory_format=self.memory_format) if v.ndim == 4 else v
        return out

    def autocast(self) -> contextlib.AbstractContextManager:
        """The forward-pass precision context (losses cast back to fp32 themselves)."""
        if self.cfg.precision == "fp32":
            return contextlib.nullcontext()
        dtype = torch.bfloat16 if self.cfg.precision == "bf16" else torch.float16
        return torch.autocast(self.device.type, dtype=dtype)

    def _nonfinite_buffer(self) -> str | None:
        """The first floating-point buffer of the networks holding NaN/inf (``"model.bn1.running_var"``), if any."""
        buffers = [(f"{m}.{b}", buf) for m, module in self.modules.items()
                   for b, buf in module.named_buffers() if buf.is_floating_point()]
        if not buffers or bool(torch.stack([torch.isfinite(buf).all() for _, buf in buffers]).all()):
            return None  # one device sync for all of them
        return next(name for name, buf in buffers if not bool(torch.isfinite(buf).all()))

    def _backward(self, loss: torch.Tensor, name: str) -> None:
        # A finite loss does not mean a clean forward pass: a value beyond float32's range in a batch (a pixel
        # of 3e38) makes BatchNorm's running variance inf while its batch statistics still normalise. Stop
        # before anything steps, so trainer.nonfinite=skip can restore the buffers as for a NaN loss.
        poisoned = self._nonfinite_buffer()
        if poisoned is not None:
            raise NonFiniteLossError(
                f"buffer {poisoned} holds NaN/inf after the forward pass of step {self.step} (the loss was "
                f"finite); stopping before the {name} optimiser step, so the last checkpoint is intact. A batch "
                "holds values beyond float32's range: check the data (trainer.nonfinite=skip skips such steps)")
        opt = self.optimizers[name]
        params = [p for g in opt.param_groups for p in g["params"]]
        if self.scaler is not None:
            self.scaler.scale(loss).backward()
            self.scaler.unscale_(opt)
        else:
            loss.backward()
        # clip_grad_norm_ with an infinite bound only measures: the norm is logged either way.
        norm = torch.nn.utils.clip_grad_norm_(params, self.cfg.grad_clip or float("inf"))
        self.grad_norms[name] = float(norm)
        if self.scaler is not None:
            self.scaler.step(opt)
            self.scaler.update()
        else:
            opt.step()

    # ---------------------------------------------------------------- output
    @property
    def writer(self):
        """TensorBoard writer, created on first use (rank 0 only; other ranks get a no-op)."""
        if not self.dist.is_main:
            return _NullWriter()
        if self._writer is None:
            from torch.utils.tensorboard import SummaryWriter

            self._writer = SummaryWriter(str(self.run_dir / "tb"))
        return self._writer

    def close_writer(self) -> None:
        """Flush and close the TensorBoard writer (a later write opens a new one)."""
        if self._writer is not None:
            self._writer.close()
            self._writer = None

    def write_run_info(self) -> None:
        """``run_info.json``: seed, package versions and the resolved config of this run (rank 0)."""
        if not self.dist.is_main:
            return
        self.run_dir.mkdir(parents=True, exist_ok=True)
        info = {"seed": self.seed, "command": self.command, "versions": package_versions(), "plugins": self.plugins,
                "config": self.config}
        (self.run_dir / "run_info.json").write_text(json.dumps(info, indent=2, default=str) + "\n")

    # ------------------------------------------------------------ checkpoints
    def state(self) -> dict[str, Any]:
        """Plain-data training state (what a checkpoint holds), the hooks' included.

        A hook's own state goes under ``hooks[<its name>]`` (:meth:`Hook.state_dict
        <siamtrack.engine.hooks.Hook.state_dict>`); the networks a hook keeps (EMA's average) go into
        ``modules`` beside the task's, where export finds them, and may not take one of their names.

        Raises:
            ValueError: when a hook's network would take the name of another network.
        """
        payload = {
            "step": self.step,
            "family": self.task.family,
            "modules": {n: m.state_dict() for n, m in self.modules.items()},
            "optimizers": {n: o.state_dict() for n, o in self.optimizers.items()},
            "schedulers": {n: s.state_dict() for n, s in self.schedulers.items()},
            "scaler": self.scaler.state_dict() if self.scaler is not None else None,
            "config": self.config,
            "rng_torch": torch.get_rng_state(),
            "skipped_steps": self.skipped_steps,
            "train_seconds": self.training_seconds(),
            "command": self.command,
            "versions": package_versions(),
            "plugins": self.plugins,
            # Where each pretrained backbone's weights came from (source, file, sha256): provenance, copied into
            # bundles; the weights themselves are in "modules".
            "pretrained": {f"{name}.{path}": record for name, m in self.modules.items()
                           for path, record in pretrained_records(m).items()},
        }
        payload["hooks"] = {}
        for hook in self.hooks:
            state = hook.state_dict()
            if state is not None:
                payload["hooks"][hook.name] = state
            for name, weights in hook.checkpoint_modules().items():
                if name in payload["modules"]:
                    raise ValueError(f"hook {hook.name} keeps a network named {name!r}, which another network of "
                                     f"the checkpoint has ({sorted(payload['modules'])}); give it another name")
                payload["modules"][name] = weights
        return payload

    def training_seconds(self) -> float:
        """Wall seconds spent in the step loop so far (hooks inside it included), over all resumes."""
        running = time.perf_counter() - self._loop_started if self._loop_started is not None else 0.0
        return self.train_seconds + running

    def save(self) -> Path:
        """Write ``checkpoints/step_<step>.pt`` atomically (rank 0 only) and return its path."""
        path = checkpoint_path(self.run_dir / "checkpoints", self.step)
        if self.dist.is_main:
            save_checkpoint(path, self.state())
            log.info(f"saved checkpoint {path}")
        self.checkpoint, self.checkpoint_step = path, self.step
        return path

    def load(self, path: str | Path) -> None:
        """Restore everything :meth:`state` saved.

        A checkpoint written before hooks kept their state under their names (it has no ``hooks``
        entry) resumes too: its only hook data, EMA's average, was in ``modules`` then as now; a hook
        with state that the checkpoint lacks starts afresh, with a logged note.
        """
        data = load_checkpoint(path, map_location=self.device)
        for name, module in self.modules.items():
            module.load_state_dict(data["modules"][name])
        for name, opt in self.optimizers.items():
            opt.load_state_dict(data["optimizers"][name])
        for name, sched in self.schedulers.items():
            sched.load_state_dict(data["schedulers"][name])
        if self.scaler is not None and data.get("scaler"):
            self.scaler.load_state_dict(data["scaler"])
        torch.set_rng_state(data["rng_torch"].cpu())
        self.step = int(data["step"])
        self.skipped_steps = int(data.get("skipped_steps", 0))
        self.train_seconds = float(data.get("train_seconds", 0.0))
        saved = data.get("hooks") or {}
        modules = MappingProxyType(data["modules"])
        for hook in self.hooks:
            hook.load_checkpoint_modules(modules)
            if hook.name in saved:
                hook.load_state_dict(saved[hook.name])
            elif hook.state_dict() is not None:
                log.info(f"note: checkpoint {path} has no state of hook {hook.name} (written before it was added, "
                         "or before hooks kept their state by name); it starts afresh")

    def maybe_init(self) -> None:
        """Apply ``trainer.init_from``: copy the ``init_prefixes`` weights of another run's checkpoint."""
        if not self.cfg.init_from:
            return
        if "model" not in self.modules:
            raise ValueError(f"trainer.init_from needs a task with a 'model' network; {self.task.family} has "
                             f"{sorted(self.modules)}")
        copied = init_from_checkpoint(self.modules["model"], self.cfg.init_from, self.cfg.init_prefixes)
        log.info(f"initialised {len(copied)} tensors under {list(self.cfg.init_prefixes)} from {self.cfg.init_from}")

    def maybe_resume(self) -> bool:
        """Apply ``trainer.resume``: nothing, ``auto`` or an explicit checkpoint; ``True`` if it resumed."""
        resume = self.cfg.resume
        if not resume:
            return False
        path = find_latest(self.run_dir / "checkpoints") if resume == "auto" else Path(resume)
        if path is None:
            log.info(f"resume=auto: no checkpoint in {self.run_dir / 'checkpoints'}, starting from step 0")
            return False
        self.load(path)
        log.info(f"resumed from {path} at step {self.step}")
        return True

    # ------------------------------------------------------------- validation
    @contextlib.contextmanager
    def evaluating(self):
        """Networks in eval mode under every hook's :meth:`~siamtrack.engine.hooks.Hook.evaluation_weights`."""
        for m in self.modules.values():
            m.eval()
        try:
            with contextlib.ExitStack() as stack:
                for hook in self.hooks:
                    stack.enter_context(hook.evaluation_weights())
                yield
        finally:
            for m in self.modules.values():
                m.train()

    def validate(self) -> dict[str, float]:
        """Average the task's per-sample validation values over the held-out pairs."""
        if not self.val_batches:
            return {}
        sums: dict[str, float] = {}
        count = 0
        with self.evaluating(), torch.no_grad(), self.autocast():
            for batch in self.val_batches:
                for k, v in self.task.validate(batch).items():
                    sums[k] = sums.get(k, 0.0) + float(v.float().sum())
                count += batch["search"].shape[0]
        return {k: v / count for k, v in sums.items()}

    def log_images(self) -> None:
        """The task's images of the first validation batch to TensorBoard (rank 0)."""
        if not self.val_batches or not self.dist.is_main:
            return
        with self.evaluating():
            for tag, img in self.task.images(self.val_batches[0]).items():
                self.writer.add_images(f"images/{tag}", img.float().cpu(), self.step)

    # ------------------------------------------------------------------- loop
    def train_step(self, batch: dict[str, torch.Tensor]) -> dict[str, float]:
        """One optimisation step on a :meth:`to_device` batch, outside :meth:`fit`.

        What ``siamtrack-bench`` times: the task's forward, backward and
        optimiser step at the configured precision and memory format; no
        hooks, no schedule step, ``self.step`` unchanged.
        """
        for module in self.modules.values():
            module.train()
        return self.task.train_step(batch, self.optimizers, self.autocast, self._backward, self.step)

    def fit(self) -> dict[str, Any]:
        """Train to ``max_steps`` and return the validation metrics before and after.

        Returns:
            ``initial`` and ``final`` validation metrics, the final ``checkpoint``
            path, ``step`` and ``skipped_steps``.

        Raises:
            NonFiniteLossError: when a loss is NaN/inf (nothing is saved for that step).
            RunLockError: when another live process trains in the same run folder.
            CheckpointError: when a checkpoint to write holds NaN/inf (nothing is written).
            Interrupted: after SIGINT/SIGTERM, once that step's checkpoint is written.
        """
        self.completed = False
        for m in self.modules.values():
            m.train()
        with contextlib.ExitStack() as running:
            threads = None if self.device.type == "cuda" else training_threads(
                self.cfg.threads, self.cfg.num_workers, self.dist.local_world_size)
            if threads is not None and threads != torch.get_num_threads():
                running.callback(torch.set_num_threads, torch.get_num_threads())  # a process-wide setting: undo it
                torch.set_num_threads(threads)
            for hook in self.hooks:  # set-up in order, undone in reverse, also after an error
                hook.before_train()
                running.callback(hook.after_train)
            self._loop_started = time.perf_counter()
            try:
                self._loop()
            finally:
                self.train_seconds, self._loop_started = self.training_seconds(), None
            self.completed = True
        return {"initial": self.metrics.get("initial", {}), "final": self.metrics.get("final", {}),
                "checkpoint": str(self.checkpoint), "step": self.step, "skipped_steps": self.skipped_steps,
                "train_seconds": self.train_seconds}

    def _loader(self) -> DataLoader:
        sampler = StepBatchSampler(len(self.train_set), self.cfg.batch_size, self.seed, self.step, self.cfg.max_steps,
                                   rank=self.dist.rank, world_size=self.dist.world_size,
                                   with_progress=bool(getattr(self.train_set, "wants_progress", False)))
        workers = self.cfg.num_workers
        return DataLoader(self.train_set, batch_sampler=sampler, num_workers=workers,
                          worker_init_fn=worker_init if workers else None,
                          # fork after cv2/OpenMP thread pools exist can deadlock the worker
                          multiprocessing_context="spawn" if workers else None,
                          pin_memory=self.device.type == "cuda")

    def _loop(self) -> None:
        for batch in self._loader():
            self.batch = self.to_device(batch)
            self._call("before_step")
            # The rates this step trains at (group 0: the optimiser's own rate; an lr_factor group scales
            # it); after the step the schedules move on to the next step's.
            self.lrs = {name: opt.param_groups[0]["lr"] for name, opt in self.optimizers.items()}
            try:
                self.stats = self.task.train_step(self.batch, self.optimizers, self.autocast, self._backward,
                                                  self.step)
                self.step_skipped = False
            except NonFiniteLossError as error:
                self.stats, self.step_skipped = self._on_nonfinite(error), True
            for sched in self.schedulers.values():
                sched.step()
            self.step += 1
            self._call("after_step")

    def _call(self, event: str) -> None:
        for hook in self.hooks:
            getattr(hook, event)()

    def _on_nonfinite(self, error: NonFiniteLossError) -> dict[str, float]:
        for hook in self.hooks:
            stats = hook.on_nonfinite(error)
            if stats is not None:
                return stats
        raise error
