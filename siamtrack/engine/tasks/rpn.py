"""SiamRPN training task: anchor targets and the RPN loss."""

from __future__ import annotations

import torch
from torch import nn

from siamtrack.engine.tasks.base import Batch, Task, bgr_to_rgb01, draw_boxes
from siamtrack.losses.rpn import POSITIVE_WEIGHTINGS, REG_LOSSES, rpn_loss
from siamtrack.targets.anchors import AssignConfig, anchor_deltas, assign_targets, box_seeds, decode
from siamtrack.torchvision_loader import load_torchvision

# Box ops, NMS and drawing: loaded with the module, so a torchvision that cannot load stops the family's
# configuration with the reason instead of a bare "operator torchvision::nms does not exist".
tv = load_torchvision("the siamrpn family")


class RPNTask(Task):
    """SiamRPN-family training: sampled anchor labels, softmax + smooth-L1 loss.

    Targets are pure functions of each pair's box (:func:`assign_targets`);
    the positive/negative sampling uses a generator per pair seeded from
    ``batch["seed"]`` when the data path provides one, else from the box bytes
    (:func:`box_seeds`), so a resumed run samples exactly as an uninterrupted one.
    ``batch["negative"]`` (optional ``[B]`` bool) marks negative pairs.

    pysot's learning-rate warm-up and frozen-backbone phase are not task code:
    ``schedule.warmup_steps`` (:mod:`siamtrack.engine.schedules`) and the
    :class:`~siamtrack.engine.hooks.FreezeBackbone` hook (``model.hooks.freeze_backbone``).

    Args:
        model: A :class:`~siamtrack.models.siamrpn.SiamRPN`.
        assign: Assignment thresholds and sampling caps.
        reg_weight: λ of ``L_cls + λ · L_reg``.
        reg_loss: ``smooth_l1`` or ``l1``.
        sigma: Smooth-L1 σ.
        positive_weighting: ``batch`` (every positive anchor weighs the same) or
            ``pair`` (every pair's positives weigh the same in total), see
            :data:`siamtrack.losses.rpn.POSITIVE_WEIGHTINGS`.
        family: Family name recorded in checkpoints and bundles.
    """

    family = "siamrpn"
    head_type = "rpn"

    def __init__(self, model: nn.Module, assign: AssignConfig | None = None, reg_weight: float = 1.2,
                 reg_loss: str = "smooth_l1", sigma: float = 3.0, positive_weighting: str = "batch",
                 family: str = "siamrpn"):
        if reg_loss not in REG_LOSSES:
            raise ValueError(f"reg_loss={reg_loss!r}; expected one of {REG_LOSSES}")
        if positive_weighting not in POSITIVE_WEIGHTINGS:
            raise ValueError(f"positive_weighting={positive_weighting!r}; expected one of {POSITIVE_WEIGHTINGS}")
        self.model = model
        # Cached: a DDP wrapper (Task.wrap_modules) hides the model's attributes.
        self.anchor_gen, self.stride = model.anchors, model.total_stride
        self.assign = assign or AssignConfig()
        self.reg_weight, self.reg_loss, self.sigma = float(reg_weight), reg_loss, float(sigma)
        self.positive_weighting = positive_weighting
        self.family = family

    def modules(self) -> dict[str, nn.Module]:
        return {"model": self.model}

    # ---------------------------------------------------------------- targets
    def targets(self, cls: torch.Tensor, batch: Batch) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """Anchors, labels and regression targets for a batch.

        Args:
            cls: ``[B, 2k, R, R]`` head output (only its size is used).
            batch: With ``box`` ``[B, 4]`` and ``search`` ``[B, 3, S, S]``;
                optional ``negative`` ``[B]`` bool and ``seed`` ``[B]`` int.

        Returns:
            ``anchors [A, 4]`` (cx, cy, w, h) in search-crop pixels, ``labels
            [B, A]`` in {1, 0, −1}, ``deltas [B, A, 4]``, on ``cls``' device.
        """
        anchors = self.anchor_gen.grid(cls.shape[-1], batch["search"].shape[-1] / 2.0, cls.device)
        seeds = batch["seed"].tolist() if "seed" in batch else box_seeds(batch["box"])
        labels, deltas = assign_targets(anchors, batch["box"], self.assign, seeds, batch.get("negative"),
                                        self.stride)
        return anchors, labels, deltas

    def _loss(self, cls, loc, labels, deltas) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        return rpn_loss(cls, loc, labels, deltas, self.reg_weight, self.reg_loss, self.sigma,
                        self.positive_weighting)

    def step(self, batch: Batch) -> tuple[torch.Tensor, dict[str, float]]:
        cls, loc = self.model(batch["exemplar"], batch["search"])
        _, labels, deltas = self.targets(cls, batch)
        loss, cls_loss, reg_loss = self._loss(cls, loc, labels, deltas)
        return loss, {"loss": loss.item(), "cls_loss": cls_loss.item(), "reg_loss": reg_loss.item(),
                      "num_pos": float((labels == 1).sum()), "num_neg": float((labels == 0).sum())}

    # ------------------------------------------------------------ evaluation
    @torch.no_grad()
    def validate(self, batch: Batch) -> dict[str, torch.Tensor]:
        """Per pair: the losses, and the IoU / centre error of the top-scoring decoded anchor.

        The top anchor is the raw argmax of the foreground probability (no
        penalty or window), so it measures the network alone.
        """
        cls, loc = self.model(batch["exemplar"], batch["search"])
        anchors, labels, deltas = self.targets(cls, batch)
        parts = [self._loss(cls[i:i + 1], loc[i:i + 1], labels[i:i + 1], deltas[i:i + 1])
                 for i in range(cls.shape[0])]
        best = _top_boxes(cls, loc, anchors, 1)[0][:, 0]  # [B, 4] cxcywh
        target = tv.ops.box_convert(batch["box"].float(), "xywh", "cxcywh")
        iou = tv.ops.box_iou(tv.ops.box_convert(best, "cxcywh", "xyxy"),
                             tv.ops.box_convert(target, "cxcywh", "xyxy")).diagonal()
        return {"loss": torch.stack([p[0] for p in parts]), "cls_loss": torch.stack([p[1] for p in parts]),
                "reg_loss": torch.stack([p[2] for p in parts]), "top1_iou": iou,
                "peak_error_px": (best[:, :2] - target[:, :2]).norm(dim=1)}

    @torch.no_grad()
    def images(self, batch: Batch) -> dict[str, torch.Tensor]:
        """Exemplar | search crop with the ground truth (green) and the top-3 boxes after NMS (red)."""
        n = min(4, batch["search"].shape[0])
        z, x = batch["exemplar"][:n].float(), batch["search"][:n].float()
        cls, loc = self.model(z, x)
        anchors = self.anchor_gen.grid(cls.shape[-1], x.shape[-1] / 2.0, cls.device)
        boxes, scores = _top_boxes(cls.float(), loc.float(), anchors, 3, nms_iou=0.5)
        s = x.shape[-1]
        search = draw_boxes(bgr_to_rgb01(x), batch["box"][:n])
        drawn = []
        for img, b, sc in zip(search, boxes, scores):
            xyxy = tv.ops.box_convert(b[sc >= 0], "cxcywh", "xyxy").clamp(0, s)
            drawn.append(tv.utils.draw_bounding_boxes((img * 255).to(torch.uint8).cpu(), xyxy.cpu(), colors="red",
                                                      width=1).float().div(255))
        exemplar = torch.nn.functional.pad(bgr_to_rgb01(z), [0, s - z.shape[-1], 0, s - z.shape[-2]])
        return {"pairs": torch.cat([exemplar.cpu(), torch.stack(drawn)], 3)}


def _top_boxes(cls: torch.Tensor, loc: torch.Tensor, anchors: torch.Tensor, top: int,
               nms_iou: float | None = None) -> tuple[torch.Tensor, torch.Tensor]:
    """The ``top`` highest foreground-probability decoded boxes per pair.

    Args:
        cls: ``[B, 2k, R, R]`` logits; ``loc``: ``[B, 4k, R, R]``; ``anchors``: ``[A, 4]`` (cx, cy, w, h).
        top: Boxes kept per pair.
        nms_iou: If given, greedy NMS at this IoU before keeping the top ones.

    Returns:
        ``boxes [B, top, 4]`` (cx, cy, w, h) and ``scores [B, top]``; rows past
        the available boxes hold score −1.
    """
    b = cls.shape[0]
    fg = torch.softmax(cls.float().reshape(b, 2, -1), dim=1)[:, 1]  # [B, A]
    boxes = decode(anchor_deltas(loc), anchors[None])  # [B, A, 4]
    out_boxes = boxes.new_zeros(b, top, 4)
    out_scores = fg.new_full((b, top), -1.0)
    for i in range(b):
        keep = fg[i].argsort(descending=True)
        if nms_iou is not None:
            keep = tv.ops.nms(tv.ops.box_convert(boxes[i], "cxcywh", "xyxy"), fg[i], nms_iou)
        keep = keep[:top]
        out_boxes[i, :len(keep)] = boxes[i, keep]
        out_scores[i, :len(keep)] = fg[i, keep]
    return out_boxes, out_scores
