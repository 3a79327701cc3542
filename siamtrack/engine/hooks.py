"""Hooks: everything the training loop does besides the step itself (detectron2's shape).

:meth:`siamtrack.engine.trainer.Trainer.fit` runs::

    for hook in hooks: hook.before_train()          # in priority order
    for batch in loader:
        for hook in hooks: hook.before_step()
        trainer.lrs = each optimiser's current rate  # the rate this step trains at
        stats = task.train_step(...)                 # NonFiniteLossError: hook.on_nonfinite(error)
        schedules step; trainer.step += 1            # the optimisers now hold the next step's rate
        for hook in hooks: hook.after_step()         # trainer.step == 1 after the first step
    for hook in reversed(hooks): hook.after_train()  # also after an error, for the hooks whose
                                                     # before_train ran (set-up is undone in reverse)

Hooks run in ascending :attr:`Hook.priority` (ties keep their order): the
built-ins (:func:`default_hooks`) sit at the constants below, so a hook from
config (``trainer.hooks``, ``model.hooks``; :attr:`NORMAL`) runs after the
logging, validation and image hooks of a step and before its checkpoint. A
hook reads and changes the run through ``self.trainer`` (set by
:meth:`Hook.register` when the trainer is built); ``trainer.step`` is the
number of steps done. Each hook has a unique :attr:`Hook.name` (its key under
``model.hooks``, else its class name; :func:`name_hooks`): a checkpoint keeps
the hook's :meth:`Hook.state_dict` under ``hooks[<name>]``, and only there. A
new hook is one class with the methods it needs, named in config::

    trainer:
      hooks:
        - _target_: mypackage.hooks.StopAtLoss
          threshold: 0.1
"""

from __future__ import annotations

import contextlib
import logging
import signal
import threading
import time
from collections.abc import Mapping
from typing import TYPE_CHECKING, Any, Iterator, Sequence

import torch
from torch import nn
from torch.optim.swa_utils import AveragedModel, get_ema_multi_avg_fn
from tqdm import tqdm
from tqdm.contrib.logging import logging_redirect_tqdm

from siamtrack.engine.checkpoint import check_new_run
from siamtrack.engine.distributed import max_parameter_divergence
from siamtrack.engine.run_lock import acquire_run_lock, release_run_lock, remove_stale_temporaries
from siamtrack.engine.settings import ConfigError, check_choice, check_int, check_number
from siamtrack.engine.tasks.base import NonFiniteLossError
from siamtrack.torchvision_loader import TorchvisionUnavailable, load_torchvision

if TYPE_CHECKING:
    from siamtrack.engine.trainer import Trainer, TrainerConfig

__all__ = ["Hook", "Interrupted", "RunFolder", "ResumeOrInit", "NonFinitePolicy", "EMA", "TrainLogger",
           "HParams", "Validation", "ImageSummaries", "Checkpointer", "ReplicaCheck", "SignalHandler",
           "FreezeBackbone", "AdversarialStart", "default_hooks", "check_ema_decay", "check_hook_api", "flat_scalars",
           "name_hooks", "NONFINITE_POLICIES"]

log = logging.getLogger(__name__)

# Priorities of the built-in hooks (lower runs first; after_train runs in reverse).
RUN_FOLDER = 0
RESUME = 10
NONFINITE = 20
AVERAGE = 30
LOGGING = 40
REPLICAS = 45
HPARAMS = 47
VALIDATION = 50
IMAGES = 60
NORMAL = 70
CHECKPOINT = 80
SIGNALS = 90

NONFINITE_POLICIES = ("stop", "skip")


class Interrupted(SystemExit):
    """Raised after SIGINT/SIGTERM once the checkpoint is safely written (exit code ``128 + signal``)."""


class Hook:
    """Base class: every method does nothing; override the ones a hook needs.

    Attributes:
        priority: Place in the hook order (see the module constants).
        name: Its name in the run, unique (:func:`name_hooks`): the key of its state in checkpoints.
            A class may set its own; the trainer makes it unique.
        trainer: The trainer, set by :meth:`register`.
    """

    priority: int = NORMAL
    name: str = ""
    trainer: "Trainer"

    def register(self, trainer: "Trainer") -> None:
        """Called once when the trainer is built: keep it, check settings against its networks.

        Raise :class:`~siamtrack.engine.settings.ConfigError` here for a bad
        setting, so it fails before any data is rendered.
        """
        self.trainer = trainer

    def before_train(self) -> None:
        """Before the first step of :meth:`~siamtrack.engine.trainer.Trainer.fit`."""

    def before_step(self) -> None:
        """Before each step; ``trainer.batch`` holds the step's inputs on the device."""

    def on_nonfinite(self, error: NonFiniteLossError) -> dict[str, float] | None:
        """The step's loss was NaN/inf (no optimiser has stepped).

        Returns:
            ``None`` to let the error stop the run, or the stats to log for a
            step the hook has undone (the first hook that returns stats wins).
        """
        return None

    def after_step(self) -> None:
        """After each step, which ``trainer.step`` already counts: 1 after the first step, ``max_steps`` after the last.

        ``trainer.stats`` holds the step's statistics and ``trainer.lrs`` the learning rate it trained
        at, per optimiser. The schedules have already stepped, so an optimiser's ``param_groups`` (and
        its scheduler's ``get_last_lr()``) hold the *next* step's rate; in :meth:`before_step`,
        ``trainer.step`` is the number of steps done before this one (0 for the first).
        """

    def after_train(self) -> None:
        """After the loop, also when it failed (``trainer.completed`` is then ``False``)."""

    def state_dict(self) -> dict[str, Any] | None:
        """This hook's plain data for a checkpoint, kept under ``checkpoint["hooks"][self.name]``.

        Returns:
            Plain values and tensors (the checkpoint loads with ``weights_only=True``), or ``None``
            (the default) for a hook whose behaviour is a function of the step and its settings.
        """
        return None

    def load_state_dict(self, state: dict[str, Any]) -> None:
        """Restore what :meth:`state_dict` returned, from a checkpoint being resumed (only when it has it)."""

    def checkpoint_modules(self) -> dict[str, dict[str, torch.Tensor]]:
        """Weights of networks this hook keeps, saved in ``checkpoint["modules"]`` under these names.

        For a network a reader of the checkpoint needs besides the task's (EMA's average, which
        ``siamtrack-export`` exports); a name may not be one of the task's networks.
        """
        return {}

    def load_checkpoint_modules(self, modules: Mapping[str, Any]) -> None:
        """On resume: the checkpoint's ``modules`` (read-only), to restore what :meth:`checkpoint_modules` saved."""

    def evaluation_weights(self) -> contextlib.AbstractContextManager:
        """Context during which validation and image summaries run (e.g. with averaged weights)."""
        return contextlib.nullcontext()

    def lr_factors(self, modules: dict[str, nn.Module]) -> dict[nn.Parameter, float]:
        """Learning-rate factors this hook asks for, per parameter (default: none).

        Asked once, before :meth:`register` and before the optimisers are built:
        a parameter with factor ``f`` goes into a parameter group whose rate is
        ``f`` times the optimiser's (and follows the schedule from there).

        Args:
            modules: The task's networks by name (:meth:`Task.modules <siamtrack.engine.tasks.Task.modules>`).
        """
        return {}


# ------------------------------------------------------------------ run set-up
class RunFolder(Hook):
    """Lock the run folder for this process and remove stale temporaries of killed checkpoint writes.

    Rank 0 only (see :mod:`siamtrack.engine.run_lock`); the lock is given
    back after training, however it ended.
    """

    priority = RUN_FOLDER

    def __init__(self) -> None:
        self._took_lock = False

    def before_train(self) -> None:
        trainer = self.trainer
        if not trainer.dist.is_main:
            return
        self._took_lock = acquire_run_lock(trainer.run_dir)
        folder = trainer.run_dir / "checkpoints"
        removed = remove_stale_temporaries(folder)
        if removed:
            log.info(f"removed {removed} stale temporary file(s) of an interrupted checkpoint write from {folder}")

    def after_train(self) -> None:
        if self._took_lock:
            release_run_lock(self.trainer.run_dir)
            self._took_lock = False


class ResumeOrInit(Hook):
    """Apply ``trainer.resume`` or, when nothing was resumed, ``trainer.init_from``; then write ``run_info.json``.

    A run without ``trainer.resume`` into a folder that holds checkpoints fails first
    (:func:`~siamtrack.engine.checkpoint.check_new_run`): the two runs' files would mix.
    """

    priority = RESUME

    def before_train(self) -> None:
        check_new_run(self.trainer.run_dir, self.trainer.cfg.resume)
        if not self.trainer.maybe_resume():  # a resumed run has its own weights; init_from only starts a run
            self.trainer.maybe_init()
        self.trainer.write_run_info()


# -------------------------------------------------------------- step policies
class NonFinitePolicy(Hook):
    """``trainer.nonfinite``: ``stop`` lets a NaN/inf loss end the run; ``skip`` undoes that step and goes on.

    Under ``skip`` a skipped step leaves the networks as they were: the
    forward pass that found the bad loss has already folded the batch into
    BatchNorm's running statistics (NaN for a NaN batch), so every buffer is
    restored from a copy taken before the step. The loss is checked before
    any optimiser steps, so parameters and optimiser state have not moved
    (ALTO's D step precedes G's loss: a batch whose D loss is finite but G
    loss is not still updates D). After ``max_nonfinite`` skipped steps in a
    row the run stops.

    Args:
        policy: ``stop`` or ``skip``.
        max_nonfinite: With ``skip``, stop after this many non-finite steps in a row.
    """

    priority = NONFINITE

    def __init__(self, policy: str = "stop", max_nonfinite: int = 5):
        self.policy = check_choice(policy, "trainer.nonfinite", NONFINITE_POLICIES)
        self.max_nonfinite = check_int(max_nonfinite, "trainer.max_nonfinite", 1)
        self.consecutive = 0
        self._saved: list[tuple[torch.Tensor, torch.Tensor]] | None = None

    def before_step(self) -> None:
        if self.policy == "skip":
            # (buffer, copy) for every buffer of every network (BatchNorm statistics, counters, ...)
            self._saved = [(buf, buf.detach().clone()) for module in self.trainer.modules.values()
                           for buf in module.buffers()]

    def on_nonfinite(self, error: NonFiniteLossError) -> dict[str, float] | None:
        if self.policy == "stop":
            return None
        with torch.no_grad():
            for buf, saved in self._saved:
                buf.copy_(saved)
        self.consecutive += 1
        self.trainer.skipped_steps += 1
        for opt in self.trainer.optimizers.values():
            opt.zero_grad(set_to_none=True)
        if self.consecutive >= self.max_nonfinite:
            raise NonFiniteLossError(f"{self.consecutive} non-finite steps in a row (trainer.max_nonfinite="
                                     f"{self.max_nonfinite}); last: {error}") from error
        return {"skipped": 1.0}

    def after_step(self) -> None:
        self._saved = None
        if not self.trainer.step_skipped:
            self.consecutive = 0


def check_ema_decay(value: Any, allow_off: bool = False) -> float:
    """``value`` as a float if it is an EMA decay in ``(0, 1)`` (or 0 with ``allow_off``), else :class:`ConfigError`."""
    decay = check_number(value, "trainer.ema", 0.0, 1.0, low_open=not allow_off)
    if decay >= 1.0:
        raise ConfigError(f"trainer.ema={value!r} must be below 1 (null or 0: off)")
    return decay


class EMA(Hook):
    """An exponential moving average of a network's weights (``trainer.ema``), validated and exported.

    After every step that updated the weights, each parameter ``θ`` of the
    network moves its average ``θ̄ ← d · θ̄ + (1 − d) · θ``; buffers (BatchNorm
    statistics) are copied. The average is torch's
    :class:`~torch.optim.swa_utils.AveragedModel` with
    :func:`~torch.optim.swa_utils.get_ema_multi_avg_fn` (a copy of the network
    whose parameters it lerps); it starts as the weights the run starts from.
    It is checkpointed as ``modules["<module>_ema"]`` (:meth:`Hook.checkpoint_modules`;
    so a resumed run continues it exactly), validation and image summaries run on it, and
    ``siamtrack-export`` exports it instead of the raw weights.

    Args:
        decay: ``d`` in ``(0, 1)``, e.g. 0.999 (about the last 1000 steps).
        module: The checkpointed network to average (the run's ``model.export_module``).
    """

    priority = AVERAGE

    def __init__(self, decay: float, module: str = "model"):
        self.decay = check_ema_decay(decay)
        self.module = module
        #: The averaged copy of the network (``None`` before training starts).
        self.averaged: AveragedModel | None = None
        self._restored: dict[str, torch.Tensor] | None = None

    @property
    def entry(self) -> str:
        """Name of the average in a checkpoint's ``modules``."""
        return f"{self.module}_ema"

    @property
    def average(self) -> dict[str, torch.Tensor] | None:
        """The average, keyed like the network's ``state_dict`` (``None`` before training starts)."""
        return None if self.averaged is None else self.averaged.module.state_dict()

    def register(self, trainer: "Trainer") -> None:
        super().register(trainer)
        if self.module not in trainer.modules:
            raise ConfigError(f"trainer.ema averages the network {self.module!r}, but this task trains "
                              f"{sorted(trainer.modules)}")

    def before_train(self) -> None:
        net = self.trainer.modules[self.module]
        # use_buffers=False: BatchNorm statistics are copied (after_step), not averaged.
        self.averaged = AveragedModel(net, multi_avg_fn=get_ema_multi_avg_fn(self.decay), use_buffers=False)
        self.averaged.update_parameters(net)  # the first update copies: the average starts at the weights
        if self._restored is not None:
            self.averaged.module.load_state_dict(self._restored)
            self._restored = None

    @torch.no_grad()
    def after_step(self) -> None:
        if self.trainer.step_skipped:
            return  # a skipped step changed nothing, so the average stays too
        net = self.trainer.modules[self.module]
        self.averaged.update_parameters(net)
        for averaged, current in zip(self.averaged.module.buffers(), net.buffers()):
            averaged.copy_(current)

    def checkpoint_modules(self) -> dict[str, dict[str, torch.Tensor]]:
        return {} if self.averaged is None else {self.entry: self.average}

    def load_checkpoint_modules(self, modules: Mapping[str, Any]) -> None:
        self._restored = modules.get(self.entry)
        if self._restored is None:
            log.info(f"note: the checkpoint has no {self.entry}; the weight average starts from its weights")

    @contextlib.contextmanager
    def evaluation_weights(self) -> Iterator[None]:
        """The averaged weights in the network while validation runs; the trained ones back afterwards."""
        net = self.trainer.modules[self.module]
        trained = {k: v.clone() for k, v in net.state_dict().items()}
        net.load_state_dict(self.average)
        try:
            yield
        finally:
            net.load_state_dict(trained)


# ------------------------------------------------------------------- logging
class TrainLogger(Hook):
    """The tqdm bar (loss, lr, pairs/s) and TensorBoard scalars at step 1, every ``log_every`` steps and at
    the last step (so a run shorter than ``log_every`` still logs; ``log_every=0``: never).

    While the bar is shown, console log messages are written through it (``tqdm.write``), so a
    message line never breaks the bar; log files are unaffected.

    Scalars: ``train/<stat>`` of the task, ``train/grad_norm_<optimiser>``, the learning rate each
    logged step trained at (``train/lr``; with several optimisers, as ALTO and the ensemble have,
    ``train/lr_<optimiser>`` for each), ``train/pairs_per_s`` (global pairs, smoothed) and
    ``train/skipped_steps``. The bar shows the first optimiser's rate.
    """

    priority = LOGGING

    def __init__(self, log_every: int = 10, progress: bool = True):
        self.log_every, self.progress = log_every, progress
        self.bar: tqdm | None = None
        self._redirect = contextlib.ExitStack()
        self._rate: float | None = None
        self._last = 0.0

    def before_step(self) -> None:
        if self.bar is None:  # at the first step: after the initial validation, which is not timed
            t = self.trainer
            self.bar = tqdm(total=t.cfg.max_steps, initial=t.step, disable=not (self.progress and t.dist.is_main),
                            dynamic_ncols=True, desc=f"train {t.task.family}")
            if not self.bar.disable:
                self._redirect.enter_context(logging_redirect_tqdm())
            self._last = time.perf_counter()

    def after_step(self) -> None:
        t = self.trainer
        now = time.perf_counter()
        inst = t.cfg.batch_size / max(now - self._last, 1e-9)  # global pairs/s
        self._rate, self._last = (inst if self._rate is None else 0.9 * self._rate + 0.1 * inst), now
        # The rates the step trained at: the schedulers' get_last_lr() is already the next step's.
        first = next(iter(t.lrs.values()))
        lrs = {"lr": first} if len(t.lrs) == 1 else {f"lr_{k}": v for k, v in t.lrs.items()}
        self.bar.update(1)
        self.bar.set_postfix(loss=f"{t.stats.get('loss', float('nan')):.4f}", lr=f"{first:.2e}",
                             pairs_s=f"{self._rate:.1f}")
        if self.log_every and (t.step % self.log_every == 0 or t.step in (1, t.cfg.max_steps)):
            for k, v in t.stats.items():
                t.writer.add_scalar(f"train/{k}", v, t.step)
            for k, v in t.grad_norms.items():
                t.writer.add_scalar(f"train/grad_norm_{k}", v, t.step)
            for k, v in lrs.items():
                t.writer.add_scalar(f"train/{k}", v, t.step)
            t.writer.add_scalar("train/pairs_per_s", self._rate, t.step)
            t.writer.add_scalar("train/skipped_steps", t.skipped_steps, t.step)

    def after_train(self) -> None:
        self._redirect.close()
        if self.bar is not None:
            self.bar.close()
            self.bar = None
        self.trainer.close_writer()


class HParams(Hook):
    """TensorBoard's HParams view: every scalar leaf of the run's config next to its final validation metrics.

    Written once, at the end of a completed run (``hparam/<metric>``), into the run's own event folder,
    so the HParams tab of a sweep's parent folder lists one row per run. Runs between the final
    validation and the writer's close (see the priorities).
    """

    priority = HPARAMS

    def after_train(self) -> None:
        t = self.trainer
        if not (t.completed and t.dist.is_main):
            return
        final = t.metrics.get("final") or {}
        metrics = {f"hparam/{k}": float(v) for k, v in final.items()} or {"hparam/steps": float(t.step)}
        t.writer.add_hparams(flat_scalars(t.config), metrics, run_name=".")


def flat_scalars(config: Any, prefix: str = "") -> dict[str, bool | int | float | str]:
    """``{"trainer.max_steps": 800, ...}``: the bool/int/float/str leaves of a nested config (``None`` as ``"null"``)."""
    if isinstance(config, dict):
        out: dict[str, bool | int | float | str] = {}
        for key, value in config.items():
            out.update(flat_scalars(value, f"{prefix}{key}."))
        return out
    if isinstance(config, (list, tuple)):
        return {prefix[:-1]: str(list(config))} if prefix else {}
    if config is None:
        return {prefix[:-1]: "null"}
    return {prefix[:-1]: config} if isinstance(config, (bool, int, float, str)) else {prefix[:-1]: str(config)}


class Validation(Hook):
    """Validate before training, every ``val_every`` steps and after training (``trainer.metrics``)."""

    priority = VALIDATION

    def __init__(self, val_every: int = 500):
        self.val_every = val_every

    def _run(self, key: str | None = None) -> None:
        metrics = self.trainer.validate()
        if key is not None:
            self.trainer.metrics[key] = metrics
        if metrics and self.trainer.dist.is_main:
            log.info(f"val @ step {self.trainer.step}: " + ", ".join(f"{k} {v:.4g}" for k, v in metrics.items()))
            for k, v in metrics.items():
                self.trainer.writer.add_scalar(f"val/{k}", v, self.trainer.step)

    def before_train(self) -> None:
        self._run("initial")

    def after_step(self) -> None:
        step = self.trainer.step
        if self.val_every and step % self.val_every == 0 and step < self.trainer.cfg.max_steps:
            self._run()

    def after_train(self) -> None:
        if self.trainer.completed:
            self._run("final")


class ImageSummaries(Hook):
    """The task's TensorBoard images of the first validation batch every ``images_every`` steps."""

    priority = IMAGES

    def __init__(self, images_every: int = 500):
        self.images_every = images_every

    def register(self, trainer: "Trainer") -> None:
        super().register(trainer)
        if self.images_every and trainer.dist.is_main:
            # The grids draw boxes with torchvision: a torchvision that cannot load fails now, not at step 500.
            try:
                load_torchvision(f"trainer.images_every={self.images_every} (boxes drawn into TensorBoard images)")
            except TorchvisionUnavailable as exc:
                raise ConfigError(f"{exc}; or set trainer.images_every=0") from exc

    def after_step(self) -> None:
        if self.images_every and self.trainer.step % self.images_every == 0:
            self.trainer.log_images()


class ReplicaCheck(Hook):
    """Under DDP, after training: check (and report on rank 0) that every rank holds the same weights."""

    priority = REPLICAS

    def after_train(self) -> None:
        t = self.trainer
        if t.completed and t.dist.distributed:
            divergence = max_parameter_divergence(t.modules)
            if t.dist.is_main:
                log.info(f"DDP replicas agree: max |w - w_rank0| = {divergence:.3g} over {t.dist.world_size} ranks")


# ---------------------------------------------------------------- checkpoints
class Checkpointer(Hook):
    """A checkpoint every ``ckpt_every`` steps and one at the end (``trainer.checkpoint``)."""

    priority = CHECKPOINT

    def __init__(self, ckpt_every: int = 500):
        self.ckpt_every = ckpt_every

    def after_step(self) -> None:
        step = self.trainer.step
        if self.ckpt_every and step % self.ckpt_every == 0 and step < self.trainer.cfg.max_steps:
            self.trainer.save()

    def after_train(self) -> None:
        if self.trainer.completed:
            self.trainer.save()


class SignalHandler(Hook):
    """SIGINT/SIGTERM during training: finish the step, write its checkpoint, exit with ``128 + signal``.

    Handlers are installed only in the main thread, for the loop, and the
    previous ones restored afterwards.
    """

    priority = SIGNALS
    SIGNALS = (signal.SIGINT, signal.SIGTERM)

    def __init__(self) -> None:
        self.received: int | None = None
        self._previous: dict[int, Any] = {}

    def _request_stop(self, signum, _frame) -> None:
        self.received = signum

    def before_train(self) -> None:
        if threading.current_thread() is threading.main_thread():
            self._previous = {sig: signal.signal(sig, self._request_stop) for sig in self.SIGNALS}

    def after_step(self) -> None:
        if self.received is None:
            return
        t = self.trainer
        path = t.checkpoint if t.checkpoint_step == t.step else t.save()
        log.info(f"{signal.Signals(self.received).name} at step {t.step}: saved {path}; resume with "
                 "trainer.resume=auto")
        raise Interrupted(128 + self.received)

    def after_train(self) -> None:
        for sig, handler in self._previous.items():
            signal.signal(sig, handler)
        self._previous = {}


def name_hooks(hooks: Sequence[Hook]) -> list[Hook]:
    """Give every hook a unique :attr:`Hook.name`, in order: its own (``model.hooks`` keys) or its class name.

    A name taken by an earlier hook gets ``#2``, ``#3``, ...: the same config names its hooks the
    same way every time, so a resumed run finds each hook's state under its name.

    Returns:
        ``hooks`` (the same objects, named).
    """
    taken: set[str] = set()
    for hook in hooks:
        base = hook.name or type(hook).__name__
        name, k = base, 2
        while name in taken:
            name, k = f"{base}#{k}", k + 1
        hook.name = name
        taken.add(name)
    return list(hooks)


#: Methods of the hook interface before hooks kept their state by name; the trainer no longer calls them.
_RETIRED = {"save_state": "state_dict() -> its plain data (checkpointed under checkpoint['hooks'][name])",
            "load_state": "load_state_dict(state) (restores what state_dict returned)"}


def check_hook_api(hook: Hook) -> None:
    """Refuse a hook written for the old interface, whose ``save_state`` could rewrite the whole checkpoint.

    Raises:
        ConfigError: naming the hook, its class and the methods that replace the old ones.
    """
    old = [m for m in _RETIRED if callable(getattr(hook, m, None))]
    if old:
        cls = f"{type(hook).__module__}.{type(hook).__qualname__}"
        raise ConfigError(f"hook {hook.name or cls} ({cls}) defines {' and '.join(old)}, which the trainer no longer "
                          f"calls: implement {'; '.join(_RETIRED[m] for m in old)} instead")


def default_hooks(cfg: "TrainerConfig") -> list[Hook]:
    """The hooks every run has, from its ``trainer.*`` settings."""
    return [RunFolder(), ResumeOrInit(), NonFinitePolicy(cfg.nonfinite, cfg.max_nonfinite),
            TrainLogger(cfg.log_every, cfg.progress), HParams(), Validation(cfg.val_every),
            ImageSummaries(cfg.images_every), ReplicaCheck(), Checkpointer(cfg.ckpt_every), SignalHandler()]


# -------------------------------------------------------- staged training
class FreezeBackbone(Hook):
    """pysot's staged training of a pretrained backbone: frozen first, then chosen layers train, slower.

    For the first ``steps`` steps the ``layers`` (default: the whole backbone)
    get ``requires_grad = False`` and eval mode (fixed BN statistics); from
    then on the ``train_layers`` among them train, with ``lr_factor`` times the
    optimiser's learning rate, and the others stay frozen for the whole run
    (pysot: ``BACKBONE.TRAIN_EPOCH``, ``TRAIN_LAYERS``, ``LAYERS_LR``). The
    parameters stay in the optimiser (its groups are built while nothing is
    frozen); with no gradient SGD and AdamW leave them and their momentum
    alone. The state is a function of the step, so a resumed run freezes
    exactly as an uninterrupted one.

    Layer names are the backbone's submodule paths: ``conv1``, ``layer2``,
    ``features.7``. BatchNorm in eval mode for the whole run, also while a
    layer trains, is the backbone's own setting (``bn_eval``).

    Args:
        steps: Steps with ``layers`` frozen (0: none frozen at the start).
        layers: Backbone submodules frozen for the first ``steps`` steps; ``None``: the whole backbone.
        train_layers: The submodules of ``layers`` that train after ``steps``
            (``None``: all of them; ``[]``: none, the layers stay frozen).
        lr_factor: Learning-rate factor of ``train_layers`` (pysot: 0.1).
        module: The checkpointed network whose ``backbone`` is frozen.
    """

    def __init__(self, steps: int = 0, layers: Sequence[str] | None = None, train_layers: Sequence[str] | None = None,
                 lr_factor: float = 1.0, module: str = "model"):
        self.steps = check_int(steps, "freeze_backbone.steps", 0)
        self.layers = list(layers) if layers is not None else None
        self.train_layers = list(train_layers) if train_layers is not None else None
        self.lr_factor = check_number(lr_factor, "freeze_backbone.lr_factor", 0.0, low_open=True)
        self.module = module
        self._frozen: list[nn.Module] = []   # frozen until `steps`
        self._kept: list[nn.Module] = []     # frozen for the whole run

    def _parts(self, modules: dict[str, nn.Module]) -> tuple[list[nn.Module], list[nn.Module]]:
        """``(modules frozen first, of those the ones that never train)``, checked against the backbone."""
        backbone = getattr(modules.get(self.module), "backbone", None)
        if not isinstance(backbone, nn.Module):
            raise ConfigError(f"FreezeBackbone: the network {self.module!r} of this task has no .backbone to freeze")
        names = [n for n, _ in backbone.named_modules() if n]
        for key, given in (("layers", self.layers), ("train_layers", self.train_layers)):
            missing = [n for n in given or [] if n not in names]
            if missing:
                raise ConfigError(f"FreezeBackbone {key}={given}: {missing} are not modules of "
                                  f"{type(backbone).__name__} (it has {[n for n, _ in backbone.named_children()]} "
                                  "and their dotted submodules, e.g. features.7)")
        outside = [n for n in self.train_layers or [] if self.layers is not None and
                   not any(n == f or n.startswith(f + ".") for f in self.layers)]
        if outside:
            raise ConfigError(f"FreezeBackbone train_layers {outside} are not inside layers={self.layers}: "
                              "only frozen layers can be thawed")
        frozen = [backbone.get_submodule(n) for n in self.layers] if self.layers is not None else [backbone]
        if self.train_layers is None:
            return frozen, []
        thawed = {id(p) for n in self.train_layers for p in backbone.get_submodule(n).parameters()}
        kept = [m for f in frozen for m in f.modules() if not list(m.children())
                and not any(id(p) in thawed for p in m.parameters(recurse=False))]
        return frozen, kept

    def lr_factors(self, modules: dict[str, nn.Module]) -> dict[nn.Parameter, float]:
        if self.lr_factor == 1.0:
            return {}
        frozen, kept = self._parts(modules)
        never = {id(p) for m in kept for p in m.parameters()}
        return {p: self.lr_factor for m in frozen for p in m.parameters() if id(p) not in never}

    def register(self, trainer: "Trainer") -> None:
        super().register(trainer)
        self._frozen, self._kept = self._parts(trainer.modules)

    def set_frozen(self, frozen: bool) -> None:
        """Freeze (no gradient, eval mode) or thaw the configured layers; the never-trained ones stay frozen."""
        training = self.trainer.modules[self.module].training
        for module in self._frozen:
            module.requires_grad_(not frozen)
            module.train(not frozen and training)
        for module in self._kept:
            module.requires_grad_(False)
            module.train(False)

    def before_step(self) -> None:
        if self.steps or self._kept:
            self.set_frozen(self.trainer.step < self.steps)


class AdversarialStart(Hook):
    """ALTO: the adversarial term enters ``L_G`` from step ``step`` on (D trains from step 0).

    Sets the task's ``adversarial`` switch before every step, so G meets a D
    that already knows something; a function of the step, hence resumable.
    """

    def __init__(self, step: int = 0):
        self.step = check_int(step, "adv_start.step", 0)

    def register(self, trainer: "Trainer") -> None:
        super().register(trainer)
        if not hasattr(trainer.task, "adversarial"):
            raise ConfigError(f"AdversarialStart needs a task with an adversarial term (ALTO); "
                              f"{trainer.task.family}'s task has none")

    def before_step(self) -> None:
        self.trainer.task.adversarial = self.trainer.step >= self.step
