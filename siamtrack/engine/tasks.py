"""Tasks: the family-specific part of training (loss, metrics, images).

The trainer owns the loop, optimisers, schedules, precision, checkpoints and
logging; a task says which networks and optimisers exist and what one step
computes. Single-optimiser families implement :meth:`Task.step`; a family
with several optimisers (ALTO) overrides :meth:`Task.train_step`.
"""

from __future__ import annotations

import math
from contextlib import AbstractContextManager
from typing import Callable

import torch
import torch.nn.functional as F
from torch import nn

from siamtrack.losses import balanced_logistic_loss
from siamtrack.targets.score_maps import balanced_weights, score_map_labels

Batch = dict[str, torch.Tensor]


class NonFiniteLossError(RuntimeError):
    """The loss became NaN or infinite; training stops before the optimiser step."""


class Task:
    """Base class for training tasks.

    Attributes:
        family: Model family name, recorded in checkpoints and bundles.
    """

    family: str = ""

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


def response_peaks(logits: torch.Tensor, search_size: int, stride: int, upsample: int = 16) -> torch.Tensor:
    """Search-crop position of each response's peak, located as the tracker does.

    The map is upsampled ``upsample``× bicubically (align_corners=False, like
    cv2.resize); upsampled cell ``i`` maps to ``S/2 + (i − (R·up − 1)/2) · stride / up``.

    Args:
        logits: ``[B, 1, R, R]`` responses.

    Returns:
        ``[B, 2]`` peak ``(x, y)`` in search-crop pixels.
    """
    r = logits.shape[-1]
    up = F.interpolate(logits.float(), size=(r * upsample, r * upsample), mode="bicubic", align_corners=False)
    idx = up.flatten(1).argmax(1)
    n = r * upsample
    iy, ix = idx // n, idx % n
    centre = (n - 1) / 2.0
    return torch.stack([ix, iy], 1).float().sub(centre).mul(stride / upsample).add(search_size / 2.0)


class ScoreMapTask(Task):
    """SiamFC-family training: balanced logistic loss on a score map.

    Args:
        model: Network with ``forward(z, x) -> [B, 1, R, R]`` and ``total_stride``.
        radius: Positive radius in search-crop pixels (SiamFC: 16).
    """

    family = "siamfc"

    def __init__(self, model: nn.Module, radius: float = 16.0, family: str = "siamfc"):
        self.model = model
        self.stride = model.total_stride  # cached: a DDP wrapper hides model attributes
        self.radius = float(radius)
        self.family = family

    def modules(self) -> dict[str, nn.Module]:
        return {"model": self.model}

    def _targets(self, logits: torch.Tensor, batch: Batch) -> tuple[torch.Tensor, torch.Tensor]:
        labels = score_map_labels(batch["box"], logits.shape[-1], batch["search"].shape[-1], self.stride,
                                  self.radius)
        return labels, balanced_weights(labels)

    def step(self, batch: Batch) -> tuple[torch.Tensor, dict[str, float]]:
        logits = self.model(batch["exemplar"], batch["search"])
        labels, weights = self._targets(logits, batch)
        loss = balanced_logistic_loss(logits, labels, weights)
        return loss, {"loss": loss.item()}

    @torch.no_grad()
    def validate(self, batch: Batch) -> dict[str, torch.Tensor]:
        logits = self.model(batch["exemplar"], batch["search"])
        labels, weights = self._targets(logits, batch)
        peaks = response_peaks(logits, batch["search"].shape[-1], self.stride)
        centres = batch["box"][:, :2] + batch["box"][:, 2:] / 2
        err = (peaks - centres).norm(dim=1)
        loss = F.binary_cross_entropy_with_logits(logits.float(), labels, reduction="none")
        return {"peak_error_px": err, "within_radius": (err <= self.radius).float(),
                "loss": (loss * weights).flatten(1).sum(1)}

    @torch.no_grad()
    def images(self, batch: Batch) -> dict[str, torch.Tensor]:
        n = min(4, batch["search"].shape[0])
        z, x, box = batch["exemplar"][:n].float(), batch["search"][:n].float(), batch["box"][:n]
        logits = self.model(z, x).float()
        labels, _ = self._targets(logits, {"box": box, "search": x})
        s = x.shape[-1]
        resp = F.interpolate(torch.sigmoid(logits), size=(s, s), mode="bilinear", align_corners=False)
        lab = F.interpolate(labels, size=(s, s), mode="nearest")
        # Response as grey, positive label region tinted red: a person sees whether the peak is inside.
        heat = torch.cat([torch.maximum(resp, 0.6 * lab), resp, resp], 1)
        search = _bgr_to_rgb01(x)
        search = _draw_boxes(search, box)
        exemplar = F.pad(_bgr_to_rgb01(z), [0, s - z.shape[-1], 0, s - z.shape[-2]])
        return {"pairs": torch.cat([exemplar, search, heat], 3)}


def _bgr_to_rgb01(x: torch.Tensor) -> torch.Tensor:
    return (x.flip(1) / 255.0).clamp(0, 1)


def _draw_boxes(images: torch.Tensor, boxes: torch.Tensor) -> torch.Tensor:
    """Draw one ``(x, y, w, h)`` box per image in green (torchvision's drawing op)."""
    from torchvision.utils import draw_bounding_boxes
    from torchvision.ops import box_convert

    out = []
    for img, b in zip(images, boxes):
        xyxy = box_convert(b[None].float(), "xywh", "xyxy")
        drawn = draw_bounding_boxes((img * 255).to(torch.uint8).cpu(), xyxy.cpu(), colors="lime", width=2)
        out.append(drawn.float().div(255).to(images.device))
    return torch.stack(out)


def exponential_lr(lr: float, lr_end: float, max_steps: int) -> Callable[[int], float]:
    """Multiplier ``(lr_end / lr) ** (t / max_steps)``: SiamFC's log-spaced decay, per step."""
    ratio = math.log(lr_end / lr)
    return lambda t: math.exp(ratio * min(t, max_steps) / max(max_steps, 1))
