"""siamfc-pytorch (huanglianghua/siamfc-pytorch) → a siamtrack SiamFC.

Its tracker network is ``Net(backbone=AlexNetV1(), head=SiamFC(out_scale=0.001))``,
saved as ``torch.save(net.state_dict(), ...)``. The pieces, and how siamtrack
expresses them exactly:

* ``AlexNetV1``: conv1 11×11/96 s2 → BN → ReLU → maxpool 3/2; conv2 5×5/256
  groups 2 → BN → ReLU → maxpool 3/2; conv3 3×3/384 → BN → ReLU; conv4 3×3/384
  groups 2 → BN → ReLU; conv5 3×3/256 groups 2 (bias, no BN, no ReLU). Its
  BatchNorm uses ``eps = 1e-6`` (momentum 0.05, irrelevant at inference). This
  is siamtrack's :class:`~siamtrack.models.backbones.alexnet.AlexNet` with
  ``bn_eps=1e-6``; the pools sit inside siamfc-pytorch's ``conv1``/``conv2``
  Sequentials (index 3), so only the conv/BN indices are renamed.
* ``SiamFC`` head: ``out_scale · (z ⋆ x)``, no learned bias, no parameters:
  :class:`~siamtrack.models.heads.XCorr` with ``learn_bias=False``.
* Tracker (``TrackerSiamFC.parse_args`` defaults): exemplar 127, instance 255,
  context 0.5, 3 scales of step 1.0375, scale penalty 0.9745, scale lr 0.59,
  window influence 0.176, response upsampled 16×, total stride 8.
* Input: frames read with ``cv2.imread`` then converted BGR → RGB
  (``ops.read_image``), crops fed as raw 0–255 floats: the bundle says
  ``colour_order: RGB`` and the runtime flips the BGR frames it is given.

The channel widths are read from the checkpoint's conv weights (the published
ones are 96/256/384/384/256), so a narrower net under the same key names
imports too; the grouping and kernel sizes are then checked key by key.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from siamtrack.export.bounded_build import build_checked, file_values
from siamtrack.export.importers.base import ImportedModel
from siamtrack.export.importers.state_dict import (WeightImportError, check_renamed, finite_positive, load_renamed,
                                                   read_state_dict, require_tensor)
from siamtrack.export.onnx_export import ExportSpec
from siamtrack.models.backbones.alexnet import AlexNet
from siamtrack.models.heads import XCorr
from siamtrack.models.siamfc import SiamFC

__all__ = ["NAME", "TRACKER", "INPUT", "KEY_MODULES", "load"]

NAME = "siamfc-pytorch"

#: ``TrackerSiamFC.parse_args`` inference defaults, under the runtime's names; ``min_scale`` /
#: ``max_scale`` are siamtrack's guard rails (siamfc-pytorch has none), as in native SiamFC bundles.
TRACKER: dict[str, Any] = {"scale_num": 3, "scale_step": 1.0375, "scale_penalty": 0.9745, "scale_lr": 0.59,
                           "window_influence": 0.176, "response_up": 16, "min_scale": 0.2, "max_scale": 5.0}

#: Raw RGB pixels 0–255 (``ops.read_image`` converts cv2's BGR to RGB).
INPUT: dict[str, Any] = {"layout": "NCHW", "colour_order": "RGB", "range": [0, 255],
                         "mean": [0.0, 0.0, 0.0], "std": [1.0, 1.0, 1.0]}

EXEMPLAR_SIZE, INSTANCE_SIZE, CONTEXT, OUT_SCALE, BN_EPS = 127, 255, 0.5, 0.001, 1e-6

#: siamtrack module → siamfc-pytorch module (``Net.backbone`` = ``AlexNetV1``; the head has no tensors).
KEY_MODULES = (
    ("backbone.conv1.0", "backbone.conv1.0"), ("backbone.conv1.1", "backbone.conv1.1"),
    ("backbone.conv2.0", "backbone.conv2.0"), ("backbone.conv2.1", "backbone.conv2.1"),
    ("backbone.conv3.0", "backbone.conv3.0"), ("backbone.conv3.1", "backbone.conv3.1"),
    ("backbone.conv4.0", "backbone.conv4.0"), ("backbone.conv4.1", "backbone.conv4.1"),
    ("backbone.conv5", "backbone.conv5.0"),
)


def load(checkpoint: str | Path, config: str | Path | None = None, search_size: int | None = None,
         out_scale: float | None = None) -> ImportedModel:
    """Rebuild siamfc-pytorch's ``Net`` as a siamtrack :class:`SiamFC` and describe its bundle.

    Args:
        checkpoint: ``net.state_dict()`` of siamfc-pytorch's ``Net(AlexNetV1(), SiamFC(...))``.
        config: Must be ``None``: siamfc-pytorch has no config file (its settings
            are ``TrackerSiamFC``'s defaults; change them with tracker overrides).
        search_size: Search crop side at tracking time (default 255, ``instance_sz``).
        out_scale: The head's factor (default 0.001, ``TrackerSiamFC(out_scale=...)``).

    Raises:
        WeightImportError: for a config file, a bad option, or a checkpoint
            that is not this network (the key is named).
    """
    if config is not None:
        raise WeightImportError(f"source {NAME} takes no config file (got {config}); its tracker settings are "
                                "TrackerSiamFC's defaults, override them with +tracker.<name>=<value>")
    where = str(checkpoint)
    out_scale = finite_positive(OUT_SCALE if out_scale is None else out_scale, "out_scale", NAME)
    state = read_state_dict(checkpoint)
    channels = [int(require_tensor(state, f"backbone.conv{i}.0.weight", f"checkpoint {where}", 4).shape[0])
                for i in range(1, 6)]

    def build() -> SiamFC:
        try:
            backbone = AlexNet(channels=channels, groups=2, bn_eps=BN_EPS)
        except ValueError as exc:
            raise WeightImportError(f"checkpoint {where}: conv widths {channels} do not fit AlexNetV1 "
                                    f"(grouped convs need even widths): {exc}") from exc
        return SiamFC(backbone, XCorr(out_scale=out_scale, learn_bias=False))

    # The widths come from the file: measure the network they describe before allocating it.
    architecture = "siamfc-pytorch's Net(AlexNetV1(), SiamFC())"
    model = build_checked(build, f"checkpoint {where}", file_values(state.values()), error=WeightImportError,
                          check=lambda net: check_renamed(net, state, KEY_MODULES, where, architecture))
    load_renamed(model, state, KEY_MODULES, where, architecture)
    spec = ExportSpec(family="siamfc", head_type="score_map", exemplar_size=EXEMPLAR_SIZE,
                      search_size=int(search_size or INSTANCE_SIZE), context=CONTEXT,
                      input=dict(INPUT), tracker=dict(TRACKER))
    architecture = {"net": "Net(AlexNetV1, SiamFC)", "channels": channels, "groups": 2, "bn_eps": BN_EPS,
                    "out_scale": out_scale}
    return ImportedModel(model.eval(), spec, architecture, options={"out_scale": out_scale})
