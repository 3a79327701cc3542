"""Score-map tasks: SiamFC's balanced logistic loss on one map, and on several (ensemble, fusion).

:class:`ScoreMapTask` trains a ``forward(z, x) -> [B, 1, R, R]`` network with
SiamFC's labels and loss. The multi-map models return ``(response, map_1,
map_2)`` from ``forward(z, x)``: ``response`` is what the exported search graph
hands the tracker (validation locates its peak the same way), and each further
map is trained with SiamFC's labels and balanced logistic loss at its own
stride. The label, weight and loss code is SiamFC's; only the list of terms differs.
"""

from __future__ import annotations

from contextlib import AbstractContextManager
from dataclasses import dataclass
from typing import Callable, Sequence

import torch
import torch.nn.functional as F
from torch import nn

from siamtrack.engine.tasks.base import Batch, Task, bgr_to_rgb01, check_finite, draw_boxes
from siamtrack.losses import balanced_logistic_loss
from siamtrack.targets.score_maps import balanced_weights, inverted_labels, score_map_labels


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
    head_type = "score_map"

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
        search = bgr_to_rgb01(x)
        search = draw_boxes(search, box)
        exemplar = F.pad(bgr_to_rgb01(z), [0, s - z.shape[-1], 0, s - z.shape[-2]])
        return {"pairs": torch.cat([exemplar, search, heat], 3)}


@dataclass(frozen=True)
class MapTerm:
    """One trained response map of a multi-map model.

    Attributes:
        name: Suffix of its statistics (``loss_<name>``).
        output: Index of the map in the model's ``forward`` outputs.
        stride: Stride of the map in search-crop pixels (its label grid).
        weight: Weight of its balanced loss in the total.
        invert: Train on inverted labels (the ensemble's dissimilarity net).
        optimizer: Name of the optimiser stepped with this loss. Terms of
            different optimisers must depend on disjoint parameters.
    """

    name: str
    output: int
    stride: int
    weight: float = 1.0
    invert: bool = False
    optimizer: str = "model"


class MultiMapTask(Task):
    """Balanced logistic loss on each of a model's trained maps.

    Geometry and parameter groups are read from the model here, once: the
    trainer may later wrap ``self.model`` (DDP), which hides its attributes.

    Args:
        model: Network whose ``forward(z, x)`` returns ``(response, *maps)``,
            each ``[B, 1, R_i, R_i]``, with ``total_stride`` the response's stride.
        terms: The trained maps.
        radius: Positive radius ``R`` in search-crop pixels, the same for every
            map: cell ``u`` of a stride-``k`` map is positive when ``k‖u − c‖ ≤ R``
            (thesis eq. 3.8).
        family: Family name recorded in checkpoints and bundles.
        param_groups: Parameters per optimiser name, when the terms use
            several optimisers (default: one ``model`` optimiser over everything).
    """

    head_type = "score_map"

    def __init__(self, model: nn.Module, terms: Sequence[MapTerm], radius: float = 16.0, family: str = "",
                 param_groups: dict[str, list[nn.Parameter]] | None = None):
        self.model = model
        self.terms = tuple(terms)
        self.stride = model.total_stride
        self.radius = float(radius)
        self.family = family or self.family
        self._param_groups = param_groups
        named = set(param_groups or {"model": None})
        unknown = {t.optimizer for t in self.terms} - named
        if unknown:
            raise ValueError(f"terms use optimiser(s) {sorted(unknown)} but the parameter groups are {sorted(named)}")

    def param_groups(self) -> dict[str, list[nn.Parameter]]:
        return dict(self._param_groups) if self._param_groups is not None else super().param_groups()

    def display_logits(self, response: torch.Tensor) -> torch.Tensor:
        """Map the tracking response to logits whose sigmoid is shown in TensorBoard."""
        return response

    def modules(self) -> dict[str, nn.Module]:
        return {"model": self.model}

    def _term_losses(self, outputs: Sequence[torch.Tensor], batch: Batch,
                     per_sample: bool = False) -> dict[str, torch.Tensor]:
        """Unweighted balanced loss of every term: scalars, or ``[B]`` with ``per_sample``."""
        search_size = batch["search"].shape[-1]
        losses = {}
        for term in self.terms:
            logits = outputs[term.output]
            labels = score_map_labels(batch["box"], logits.shape[-1], search_size, term.stride, self.radius)
            if term.invert:
                labels = inverted_labels(labels)
            weights = balanced_weights(labels)
            if per_sample:  # each map's weights sum to 1, so a one-sample batch gives that sample's loss
                losses[term.name] = torch.stack([balanced_logistic_loss(logits[i:i + 1], labels[i:i + 1],
                                                                        weights[i:i + 1])
                                                 for i in range(logits.shape[0])])
            else:
                losses[term.name] = balanced_logistic_loss(logits, labels, weights)
        return losses

    def _weighted(self, losses: dict[str, torch.Tensor]) -> dict[str, torch.Tensor]:
        """Weighted loss summed per optimiser name."""
        out: dict[str, torch.Tensor] = {}
        for term in self.terms:
            part = term.weight * losses[term.name]
            out[term.optimizer] = out[term.optimizer] + part if term.optimizer in out else part
        return out

    def step(self, batch: Batch) -> tuple[torch.Tensor, dict[str, float]]:
        losses = self._term_losses(self.model(batch["exemplar"], batch["search"]), batch)
        loss = sum(self._weighted(losses).values())
        return loss, {"loss": loss.item(), **{f"loss_{k}": v.item() for k, v in losses.items()}}

    def train_step(self, batch: Batch, optimizers: dict[str, torch.optim.Optimizer],
                   autocast: Callable[[], AbstractContextManager], backward: Callable[[torch.Tensor, str], None],
                   step: int) -> dict[str, float]:
        """One step; with several optimisers, each is stepped on the loss of its own terms."""
        if len(optimizers) == 1:
            return super().train_step(batch, optimizers, autocast, backward, step)
        with autocast():
            losses = self._term_losses(self.model(batch["exemplar"], batch["search"]), batch)
            per_optimizer = self._weighted(losses)
        total = sum(per_optimizer.values())
        check_finite(total, step)  # before any optimiser moves, so no net takes a step on a bad batch
        for opt in optimizers.values():
            opt.zero_grad(set_to_none=True)
        # Disjoint parameters: each backward pass only reaches its own net's graph.
        for name, loss in per_optimizer.items():
            backward(loss, name)
        return {"loss": total.item(), **{f"loss_{k}": v.item() for k, v in losses.items()}}

    @torch.no_grad()
    def validate(self, batch: Batch) -> dict[str, torch.Tensor]:
        outputs = self.model(batch["exemplar"], batch["search"])
        losses = self._term_losses(outputs, batch, per_sample=True)
        peaks = response_peaks(outputs[0], batch["search"].shape[-1], self.stride)
        centres = batch["box"][:, :2] + batch["box"][:, 2:] / 2
        err = (peaks - centres).norm(dim=1)
        total = sum(t.weight * losses[t.name] for t in self.terms)
        return {"peak_error_px": err, "within_radius": (err <= self.radius).float(), "loss": total,
                **{f"loss_{k}": v for k, v in losses.items()}}

    @torch.no_grad()
    def images(self, batch: Batch) -> dict[str, torch.Tensor]:
        # SiamFC's grid (exemplar | search with box | response over the positive region), on the response.
        shown = _DisplayedResponse(self.model, self.stride, self.display_logits)
        return ScoreMapTask(shown, self.radius).images(batch)


class _DisplayedResponse:
    """Looks like a SiamFC model to :meth:`ScoreMapTask.images`: ``(z, x) -> display logits``."""

    def __init__(self, model: nn.Module, stride: int, to_logits: Callable[[torch.Tensor], torch.Tensor]):
        self.model, self.total_stride, self.to_logits = model, stride, to_logits

    def __call__(self, z: torch.Tensor, x: torch.Tensor) -> torch.Tensor:
        return self.to_logits(self.model(z, x)[0])


class EnsembleTask(MultiMapTask):
    """Similarity net on SiamFC's labels, dissimilarity net on the inverted labels (thesis §3.2.1).

    Args:
        model: :class:`~siamtrack.models.ensemble.SiamEnsemble`.
        radius: Positive radius in search-crop pixels.
        separate_optimizers: ``True`` (default): one optimiser per net (``sn``,
            ``dn``), each stepped on its own loss after its own backward pass,
            so the nets train as two independent runs would (gradient clipping
            per net included). ``False``: one optimiser on the summed loss —
            the same SGD updates while clipping is off, since the nets share no
            parameter — and a single backward pass, which is what DDP needs
            (it expects every parameter's gradient from each backward pass).
        family: Family name.
    """

    family = "ensemble"

    def __init__(self, model: nn.Module, radius: float = 16.0, separate_optimizers: bool = True,
                 family: str = "ensemble"):
        stride = model.total_stride
        groups = None
        sn = dn = "model"
        if separate_optimizers:
            trainable = lambda m: [p for p in m.parameters() if p.requires_grad]  # noqa: E731
            groups = {"sn": trainable(model.similarity), "dn": trainable(model.dissimilarity)}
            sn, dn = "sn", "dn"
        terms = [MapTerm("sn", 1, stride, optimizer=sn), MapTerm("dn", 2, stride, invert=True, optimizer=dn)]
        super().__init__(model, terms, radius, family, groups)

    def display_logits(self, response: torch.Tensor) -> torch.Tensor:
        # r ∈ [−2, 2] → (r + 2) / 4 ∈ [0, 1], shown as that probability.
        return torch.logit((response.float() + 2.0) / 4.0, eps=1e-4)


class FusionTask(MultiMapTask):
    """Shallow (stride 4) and deep (stride 8) maps, each with labels at its own stride (eq. 3.8).

    Args:
        model: :class:`~siamtrack.models.fusion.SiamFusion`.
        radius: Positive radius ``R`` in search-crop pixels: ``4‖u − c‖ ≤ R`` on
            the shallow map, ``8‖u − c‖ ≤ R`` on the deep one.
        loss_weights: ``(shallow, deep)`` weights of the two balanced losses.
        family: Family name.
    """

    family = "fusion"

    def __init__(self, model: nn.Module, radius: float = 16.0, loss_weights: Sequence[float] = (1.0, 1.0),
                 family: str = "fusion"):
        if len(loss_weights) != 2:
            raise ValueError(f"loss_weights must be (shallow, deep), got {list(loss_weights)}")
        w_shallow, w_deep = (float(w) for w in loss_weights)
        super().__init__(model, [MapTerm("shallow", 1, model.shallow_stride, w_shallow),
                                 MapTerm("deep", 2, model.deep_stride, w_deep)], radius, family)
