"""Build a network from a stored ``_target_`` tree through an explicit allow-list, never by import.

A checkpoint holds the run's resolved config, including ``model.net``: the
``_target_`` tree ``configs/model/*.yaml`` assembled the network from. Handing
that tree to Hydra's ``instantiate`` would let whoever wrote the file name any
callable (``builtins.open`` truncates a file, ``torch.load`` with
``weights_only: false`` runs pickled code), and a prefix check is no defence:
``siamtrack.models.siamfc.torch.load`` resolves to ``torch.load`` through a
module attribute. So loaded trees are rebuilt here instead:

* ``_target_`` must be one of the exact dotted names in :data:`NETWORK_PARTS`,
  each mapped to this package's own callable by a fixed ``(module, attribute)``
  pair of this file (the stored string is only a key: it is never imported or
  walked; the module is imported on first use so a SiamFC export does not pay
  for torchvision);
* ``_partial_: true`` makes a factory (``functools.partial``), as in Hydra;
* every other key of the ``_name_`` form (``_args_``, ``_recursive_``,
  ``_convert_``, ...) is refused, and so is any value that is not plain JSON-like
  data (``None``, bool, int, float, str, lists and string-keyed dicts);
* the whole tree is checked before the first call, so a refused tree builds
  nothing at all;
* a backbone's ``pretrained`` source is not loaded again (``pretrained`` is
  passed as ``None``): the checkpoint's own weights replace the network's, and a
  stored tree must not make siamtrack read a file it names.

The user's own composed config (``siamtrack-train``) still goes through Hydra:
that is the user's code choice, not data read from a file.
"""

from __future__ import annotations

import functools
import importlib
import re
from typing import Any, Callable

from torch import nn

__all__ = ["NETWORK_PARTS", "UnsafeConfigError", "check_network_tree", "build_network", "network_part"]

#: Exact ``_target_`` names a stored network tree may use → ``(module, attribute path)`` of the
#: callable each means. Both halves are this file's constants, never the stored text.
NETWORK_PARTS: dict[str, tuple[str, str]] = {
    "siamtrack.models.siamfc.SiamFC": ("siamtrack.models.siamfc", "SiamFC"),
    "siamtrack.models.backbones.alexnet.AlexNet": ("siamtrack.models.backbones.alexnet", "AlexNet"),
    "siamtrack.models.backbones.resnet22.CIResNet": ("siamtrack.models.backbones.resnet22", "CIResNet"),
    "siamtrack.models.backbones.mobilenet.MobileNetV2": ("siamtrack.models.backbones.mobilenet", "MobileNetV2"),
    "siamtrack.models.backbones.resnet.ResNet": ("siamtrack.models.backbones.resnet", "ResNet"),
    "siamtrack.models.backbones.pysot_nets.PysotMobileNetV2": ("siamtrack.models.backbones.pysot_nets",
                                                              "PysotMobileNetV2"),
    "siamtrack.models.backbones.pysot_nets.PysotResNet50": ("siamtrack.models.backbones.pysot_nets", "PysotResNet50"),
    "siamtrack.models.necks.AdjustNeck": ("siamtrack.models.necks", "AdjustNeck"),
    "siamtrack.models.heads.XCorr": ("siamtrack.models.heads", "XCorr"),
    "siamtrack.models.heads.DepthwiseXCorrHead": ("siamtrack.models.heads", "DepthwiseXCorrHead"),
    "siamtrack.models.ensemble.SiamEnsemble": ("siamtrack.models.ensemble", "SiamEnsemble"),
    "siamtrack.models.ensemble.SiamEnsemble.twins": ("siamtrack.models.ensemble", "SiamEnsemble.twins"),
    "siamtrack.models.fusion.SiamFusion": ("siamtrack.models.fusion", "SiamFusion"),
    "siamtrack.models.siamrpn.SiamRPN": ("siamtrack.models.siamrpn", "SiamRPN"),
    "siamtrack.models.rpn.UpChannelRPN": ("siamtrack.models.rpn", "UpChannelRPN"),
    "siamtrack.models.rpn.DepthwiseRPN": ("siamtrack.models.rpn", "DepthwiseRPN"),
    "siamtrack.models.rpn.MultiRPN": ("siamtrack.models.rpn", "MultiRPN"),
    "siamtrack.targets.anchors.AnchorGenerator": ("siamtrack.targets.anchors", "AnchorGenerator"),
}


def network_part(name: str) -> Callable[..., Any]:
    """The callable registered as ``name`` (a key of :data:`NETWORK_PARTS`; KeyError otherwise)."""
    module, attribute = NETWORK_PARTS[name]
    target: Any = importlib.import_module(module)
    for part in attribute.split("."):
        target = getattr(target, part)
    return target

_SPECIAL_KEY = re.compile(r"^_.*_$")
_ALLOWED_SPECIAL = ("_target_", "_partial_")
# Exact types: weights_only loading yields only these, and a subclass could carry behaviour.
_SCALARS = (type(None), bool, int, float, str)


class UnsafeConfigError(ValueError):
    """A stored network tree names something outside :data:`NETWORK_PARTS` or holds non-plain data."""


def _refuse(where: str, path: str, problem: str) -> UnsafeConfigError:
    return UnsafeConfigError(f"{where}: {path} {problem}; refusing to build anything from it. Networks are "
                             f"rebuilt only from siamtrack's own parts ({', '.join(sorted(NETWORK_PARTS))}); "
                             "re-export from a checkpoint written by siamtrack-train, or register a new part "
                             "in siamtrack/models/registry.py")


def check_network_tree(tree: Any, where: str, path: str = "model.net") -> None:
    """Check a stored tree completely; call nothing.

    Args:
        tree: The stored ``model.net`` node (plain dicts/lists from a checkpoint).
        where: What the tree came from, for errors (e.g. ``"checkpoint runs/a/step_4.pt"``).
        path: Dotted key path of ``tree`` in the stored config.

    Raises:
        UnsafeConfigError: naming ``where`` and the key path of the first problem.
    """
    if type(tree) in _SCALARS:
        return
    if type(tree) in (list, tuple):
        for i, item in enumerate(tree):
            check_network_tree(item, where, f"{path}[{i}]")
        return
    if type(tree) is not dict:
        raise _refuse(where, path, f"holds a {type(tree).__module__}.{type(tree).__qualname__}, not plain data")
    for key, value in tree.items():
        if type(key) is not str:
            raise _refuse(where, f"{path}[{key!r}]", "has a key that is not a string")
        sub = f"{path}.{key}"
        if _SPECIAL_KEY.match(key) and key not in _ALLOWED_SPECIAL:
            raise _refuse(where, sub, f"is a Hydra instantiation key other than {list(_ALLOWED_SPECIAL)}")
        if key == "_target_" and (type(value) is not str or value not in NETWORK_PARTS):
            raise _refuse(where, sub, f"= {value!r} is not a siamtrack network part")
        if key == "_partial_" and type(value) is not bool:
            raise _refuse(where, sub, f"= {value!r} must be true or false")
        check_network_tree(value, where, sub)
    if "_partial_" in tree and "_target_" not in tree:
        raise _refuse(where, f"{path}._partial_", "has no _target_ beside it")


def _build(node: Any) -> Any:
    if type(node) in (list, tuple):
        return [_build(item) for item in node]
    if type(node) is not dict:
        return node
    kwargs = {k: _build(v) for k, v in node.items() if k not in _ALLOWED_SPECIAL}
    if "_target_" not in node:
        return kwargs
    if kwargs.get("pretrained") is not None:
        kwargs["pretrained"] = None  # the checkpoint's weights follow; never read a file the tree names
    target = network_part(node["_target_"])
    if node.get("_partial_", False):
        return functools.partial(target, **kwargs)
    return target(**kwargs)


def build_network(tree: Any, where: str, path: str = "model.net") -> nn.Module:
    """Rebuild a network from a stored ``_target_`` tree, children first (as Hydra does).

    Args:
        tree: Plain-data ``model.net`` node, e.g. ``checkpoint["config"]["model"]["net"]``.
        where: Its source, named in errors.
        path: Its key path, named in errors.

    Returns:
        The freshly initialised network (weights are the caller's business).

    Raises:
        UnsafeConfigError: before any call, if the tree is not made of
            registered parts and plain values only; or if it does not build a
            ``torch.nn.Module``.
    """
    check_network_tree(tree, where, path)
    if type(tree) is not dict or "_target_" not in tree or tree.get("_partial_", False):
        raise _refuse(where, path, "is not a network node (a mapping with a _target_, not _partial_)")
    net = _build(tree)
    if not isinstance(net, nn.Module):
        raise _refuse(where, f"{path}._target_", f"builds a {type(net).__name__}, not a network")
    return net
