"""The task interface: the family-specific part of training (loss, metrics, images).

The trainer owns the loop, optimisers, schedules, precision, checkpoints and
logging (its hooks, :mod:`siamtrack.engine.hooks`); a task says which
networks and optimisers exist and what one step computes. Single-optimiser
families implement :meth:`Task.step`; a family with several optimisers (ALTO)
overrides :meth:`Task.train_step`.
"""

from __future__ import annotations

from contextlib import AbstractContextManager
from typing import Callable

import torch
from torch import nn

from siamtrack.torchvision_loader import load_torchvision

Batch = dict[str, torch.Tensor]


class NonFiniteLossError(RuntimeError):
    """The loss became NaN or infinite; training stops before the optimiser step."""


class Task:
    """Base class for training tasks.

    Attributes:
        family: Model family name, recorded in checkpoints and bundles.
        head_type: The runtime ``head.type`` its exported bundles have (``"score_map"``, ``"rpn"``), which
            says which ``model.tracker`` keys the config may hold; ``""``: not known here, not checked.
    """

    family: str = ""
    head_type: str = ""

    def modules(self) -> dict[str, nn.Module]:
        """The networks to checkpoint, by name."""
        raise NotImplementedError

    def wrap_modules(self, wrap: Callable[[nn.Module], nn.Module]) -> None:
        """Replace each module attribute named in :meth:`modules` by ``wrap(module)`` (e.g. DDP).

        Tasks must therefore name their ``modules()`` keys like their attributes
        and read geometry (stride, sizes) from values cached in ``__init__``,
        since wrappers do not forward attributes.
        """
        for name, module in self.modules().items():
            setattr(self, name, wrap(module))

    def param_groups(self) -> dict[str, list[nn.Parameter]]:
        """Parameters per optimiser name; one optimiser is built per entry."""
        return {"model": [p for p in self.modules()["model"].parameters() if p.requires_grad]}

    def step(self, batch: Batch) -> tuple[torch.Tensor, dict[str, float]]:
        """Forward pass and loss for one batch: ``(loss, stats)``."""
        raise NotImplementedError

    def train_step(self, batch: Batch, optimizers: dict[str, torch.optim.Optimizer],
                   autocast: Callable[[], AbstractContextManager], backward: Callable[[torch.Tensor, str], None],
                   step: int) -> dict[str, float]:
        """One optimisation step; the default serves single-optimiser tasks.

        Args:
            batch: Inputs on the training device.
            optimizers: As built from :meth:`param_groups`.
            autocast: Factory of the precision context for forward passes.
            backward: ``backward(loss, optimizer_name)``: scales, back-propagates,
                clips and steps that optimiser (the trainer owns precision
                and clipping).
            step: Global step, for tasks that alternate.

        Returns:
            Scalar statistics for logging.
        """
        (name,) = optimizers
        with autocast():
            loss, stats = self.step(batch)
        check_finite(loss, step)
        optimizers[name].zero_grad(set_to_none=True)
        backward(loss, name)
        return stats

    @torch.no_grad()
    def validate(self, batch: Batch) -> dict[str, torch.Tensor]:
        """Per-sample validation values ``{name: [B]}``, averaged by the trainer."""
        raise NotImplementedError

    @torch.no_grad()
    def images(self, batch: Batch) -> dict[str, torch.Tensor]:
        """Images for TensorBoard, ``{tag: [N, 3, H, W]}`` float in ``[0, 1]``."""
        return {}


def check_finite(loss: torch.Tensor, step: int) -> None:
    """Raise :class:`NonFiniteLossError` naming the step when ``loss`` is NaN or infinite."""
    if not torch.isfinite(loss).all():
        raise NonFiniteLossError(
            f"non-finite loss ({loss.item()}) at step {step}; stopping before the optimiser step, so the "
            "last checkpoint is intact. Lower optim.lr, enable trainer.grad_clip, or check the data.")


def bgr_to_rgb01(x: torch.Tensor) -> torch.Tensor:
    """Raw 0..255 BGR images ``[N, 3, H, W]`` as RGB in ``[0, 1]`` (for TensorBoard)."""
    return (x.flip(1) / 255.0).clamp(0, 1)


def draw_boxes(images: torch.Tensor, boxes: torch.Tensor) -> torch.Tensor:
    """Draw one ``(x, y, w, h)`` box per image in green (torchvision's drawing op)."""
    torchvision = load_torchvision("drawing boxes into TensorBoard images (trainer.images_every)")
    out = []
    for img, b in zip(images, boxes):
        xyxy = torchvision.ops.box_convert(b[None].float(), "xywh", "xyxy")
        drawn = torchvision.utils.draw_bounding_boxes((img * 255).to(torch.uint8).cpu(), xyxy.cpu(), colors="lime",
                                                      width=2)
        out.append(drawn.float().div(255).to(images.device))
    return torch.stack(out)
