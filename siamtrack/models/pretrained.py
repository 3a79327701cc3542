"""Pretrained weights for a backbone: where they come from, how their keys map, what was loaded.

``pretrained=<source>`` on a backbone (``model.net.backbone.pretrained=...``)
is one of:

* ``torchvision:<Enum>.<MEMBER>``, e.g. ``torchvision:MobileNet_V2_Weights.IMAGENET1K_V1``:
  torchvision's own weights API, which downloads once into the torch hub
  cache (``torch.hub.get_dir()/checkpoints``) and checks the file's hash;
* the name of a weights asset of :mod:`siamtrack.assets`, e.g. ``mobilenet_v2``
  (``siamtrack-weights fetch mobilenet_v2``, the offline source);
* a local file: a state dict (or ``{"state_dict": ...}``; ``module.`` prefixes
  dropped) in any key layout the backbone declares (torchvision's, pysot's
  ``pretrained_models/``, tonylins' MobileNetV2).

Files are read with ``torch.load(weights_only=True)``. A :class:`Layout` maps
the file's keys onto the backbone's explicitly: every tensor in the file is
either loaded or dropped by a stated rule (layers the backbone cuts off, a
classifier), every tensor of the backbone is either loaded or initialised by
a stated rule, and anything else is an error listing the missing and
unexpected keys; a shape mismatch names the key. What was loaded (source,
file, sha256, layout, counts) is a :class:`PretrainedWeights` record that the
trainer stores in every checkpoint and export copies into ``bundle.json``.
"""

from __future__ import annotations

import os
import re
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any, Callable, Mapping, Sequence
from urllib.parse import urlparse

import torch
from torch import nn

from siamtrack.stored_tensors import expanded_tensors

__all__ = ["Layout", "PretrainedError", "PretrainedWeights", "load_pretrained", "read_state_dict",
           "resolve_source"]

_SHOW = 6


class PretrainedError(ValueError):
    """Pretrained weights that cannot be found, read or mapped; the message names the file or key."""


@dataclass(frozen=True)
class PretrainedWeights:
    """What :func:`load_pretrained` loaded (plain data: stored in checkpoints and bundles).

    Attributes:
        source: The ``pretrained=`` value as given.
        file: The file read (its name only for cache files, which differ per machine).
        sha256: Hex digest of the file.
        layout: The key layout it was read in.
        loaded: Tensors copied into the backbone.
        dropped: Tensors of the file not used, by rule (e.g. cut-off layers).
        initialised: Tensors of the backbone set by the layout's rule instead of from the file.
    """

    source: str
    file: str
    sha256: str
    layout: str
    loaded: int
    dropped: int
    initialised: int = 0

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)


@dataclass(frozen=True)
class Layout:
    """How one file key layout maps onto a backbone's state dict.

    Attributes:
        name: Layout name (``torchvision``, ``tonylins``, ``pysot``, ...).
        rename: File key → backbone key, or ``None`` for a key this layout does
            not know (an unexpected key, unless ``drop`` says otherwise).
        drop: File keys this backbone does not use by design (cut-off layers, a
            classifier); they are counted, not loaded.
        initialise: Backbone keys the file cannot have (a layer the source
            architecture lacks), set by ``init`` instead.
        init: ``init(backbone)`` sets the ``initialise`` tensors (e.g. an identity conv).
    """

    name: str
    rename: Callable[[str], str | None]
    drop: Callable[[str], bool] = lambda key: False
    initialise: Callable[[str], bool] = lambda key: False
    init: Callable[[nn.Module], None] | None = None


def read_state_dict(path: str | Path, what: str = "weights file") -> dict[str, torch.Tensor]:
    """A weights file as ``{name: tensor}``, read without running any pickled code.

    Args:
        path: A ``.pth``/``.pt`` holding a state dict, or a dict with a
            ``"state_dict"`` entry (pysot's training snapshots); ``module.``
            prefixes (``nn.DataParallel``) are dropped.
        what: How messages name the file (``"checkpoint"`` for the importers).

    Raises:
        PretrainedError: naming the file when it is missing, unreadable, holds
            pickled objects, is not a mapping of names to tensors, or holds a
            tensor claiming more values than the file stores (a stride-0 view).
    """
    path = Path(path)
    if not path.is_file():
        raise PretrainedError(f"{what} {path} does not exist")
    try:
        data = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as exc:  # torch raises several types for corrupt, foreign or unsafe files
        found = re.search(r"Unsupported global: GLOBAL (\S+)", str(exc))
        if found:
            raise PretrainedError(
                f"{what} {path} carries pickled code or objects ({found.group(1)}), which siamtrack never "
                "loads; save the network's weights instead: torch.save(net.state_dict(), path)") from exc
        first = str(exc).splitlines()[0][:200] if str(exc) else ""
        raise PretrainedError(f"{what} {path} cannot be read with torch.load(weights_only=True) "
                              f"({type(exc).__name__}: {first}); it is truncated, corrupt or not a PyTorch file") \
            from exc
    if isinstance(data, dict) and isinstance(data.get("state_dict"), dict):
        data = data["state_dict"]  # pysot's snapshot {"epoch", "state_dict", "optimizer"}
    if not isinstance(data, dict) or not data:
        raise PretrainedError(f"{what} {path} holds a {type(data).__name__}, not a state_dict "
                              "(a non-empty mapping of parameter names to tensors)")
    out: dict[str, torch.Tensor] = {}
    for key, value in data.items():
        if not isinstance(key, str) or not isinstance(value, torch.Tensor):
            raise PretrainedError(f"{what} {path}: entry {key!r} is a {type(value).__name__}, not a tensor; "
                                  "expected a state_dict (or {'state_dict': ...})")
        name = key[len("module."):] if key.startswith("module.") else key
        if expanded_tensors(value):  # before any use of its values, which would allocate its claimed size
            raise PretrainedError(f"{what} {path}: key {key!r} claims shape {list(value.shape)} but the file "
                                  f"stores {value.untyped_storage().nbytes()} bytes for it (a stride-0 or "
                                  "expanded view); a saved state_dict holds each tensor's own values")
        if name in out:
            raise PretrainedError(f"{what} {path}: key {name!r} appears with and without 'module.'")
        out[name] = value
    return out


def _torchvision_file(name: str) -> Path:
    """The torch hub cache file of torchvision weights ``name``, downloaded by torchvision's API if absent."""
    from siamtrack.torchvision_loader import load_torchvision

    get_weight = load_torchvision(f"pretrained=torchvision:{name}").models.get_weight
    try:
        weights = get_weight(name)
    except (ValueError, KeyError, AttributeError) as exc:
        raise PretrainedError(f"pretrained=torchvision:{name} is not a torchvision weights name ({exc}); e.g. "
                              "torchvision:MobileNet_V2_Weights.IMAGENET1K_V1 or "
                              "torchvision:ResNet50_Weights.IMAGENET1K_V1") from None
    path = Path(torch.hub.get_dir()) / "checkpoints" / os.path.basename(urlparse(weights.url).path)
    if not path.is_file():
        try:
            weights.get_state_dict(progress=False, check_hash=True)
        except Exception as exc:  # URLError, HTTPError, a hash mismatch: all mean "not available here"
            raise PretrainedError(
                f"pretrained=torchvision:{name}: cannot download {weights.url} into the torch hub cache ({path}): "
                f"{type(exc).__name__}: {exc}. Offline, copy the file to that path, give a local file "
                "(pretrained=/path/to/weights.pth), or use the offline ImageNet MobileNetV2: "
                "`siamtrack-weights fetch mobilenet_v2` then pretrained=mobilenet_v2") from exc
    return path


def resolve_source(source: str) -> tuple[Path, bool]:
    """``(file to read, whether it is a cache file whose folder is machine-specific)`` for a ``pretrained=`` value.

    Raises:
        PretrainedError: for an unknown torchvision name, a failed download, an
            asset not fetched yet (naming the command), or a missing file.
    """
    from siamtrack.assets import ASSETS, AssetError, asset_path

    if source.startswith("torchvision:"):
        return _torchvision_file(source[len("torchvision:"):]), True
    if source in ASSETS:
        try:
            return asset_path(source), True
        except AssetError as exc:
            raise PretrainedError(f"pretrained={source}: {exc}") from None
    path = Path(source).expanduser()
    if not path.is_file():
        known = ", ".join(sorted(n for n, a in ASSETS.items() if a.kind == "weights"))
        raise PretrainedError(f"pretrained={source!r} is neither a file nor a known source (a weights name of "
                              f"`siamtrack-weights list`: {known}; or torchvision:<Enum>.<MEMBER>)")
    return path, False


def _names(keys: Sequence[str]) -> str:
    keys = list(keys)
    shown = ", ".join(repr(k) for k in keys[:_SHOW])
    return shown + (f" and {len(keys) - _SHOW} more" if len(keys) > _SHOW else "")


@dataclass
class _Match:
    layout: Layout
    mapped: dict[str, str] = field(default_factory=dict)  # backbone key -> file key
    dropped: list[str] = field(default_factory=list)
    unexpected: list[str] = field(default_factory=list)
    missing: list[str] = field(default_factory=list)
    initialised: list[str] = field(default_factory=list)

    @property
    def problems(self) -> int:
        return len(self.unexpected) + len(self.missing)


def _match(layout: Layout, state: Mapping[str, torch.Tensor], target: Mapping[str, torch.Tensor]) -> _Match:
    match = _Match(layout)
    for key in state:
        if layout.drop(key):
            match.dropped.append(key)
            continue
        ours = layout.rename(key)
        if ours is None or ours not in target or ours in match.mapped:
            match.unexpected.append(key)
        else:
            match.mapped[ours] = key
    for key in target:
        if key in match.mapped:
            continue
        if layout.initialise(key):
            match.initialised.append(key)
        elif not key.endswith("num_batches_tracked"):  # older PyTorch wrote none; inference never reads it
            match.missing.append(key)
    return match


def load_pretrained(backbone: nn.Module, source: str, layouts: Sequence[Layout], strip: Sequence[str] = ()
                    ) -> PretrainedWeights:
    """Copy the weights of ``source`` into ``backbone`` through the one layout that fits them.

    Args:
        backbone: The module to fill (changed in place).
        source: A ``pretrained=`` value (see the module docstring).
        layouts: The key layouts this backbone reads; the one with no missing and
            no unexpected key is used.
        strip: Key prefixes dropped from the file's keys first (e.g. ``"backbone."``
            for a whole tracker's checkpoint).

    Returns:
        What was loaded.

    Raises:
        PretrainedError: when no layout fits (listing, for the closest one, the
            missing and the unexpected keys), for a shape mismatch (naming the
            key), non-finite values, or an unreadable file.
    """
    path, cached = resolve_source(source)
    state = read_state_dict(path)
    for prefix in strip:
        if all(k.startswith(prefix) for k in state):
            state = {k[len(prefix):]: v for k, v in state.items()}
    target = backbone.state_dict()
    matches = sorted((_match(layout, state, target) for layout in layouts), key=lambda m: m.problems)
    best = matches[0]
    if best.problems:
        tried = "; ".join(f"{m.layout.name}: {len(m.missing)} missing, {len(m.unexpected)} unexpected"
                          for m in matches)
        detail = []
        if best.missing:
            detail.append(f"missing key(s) {_names(best.missing)}")
        if best.unexpected:
            detail.append(f"unexpected key(s) {_names(best.unexpected)}")
        raise PretrainedError(f"weights file {path} does not fit {type(backbone).__name__} in any key layout it "
                              f"reads ({tried}); closest, {best.layout.name}: {'; '.join(detail)}")
    loaded: dict[str, torch.Tensor] = {}
    for ours, theirs in best.mapped.items():
        value = state[theirs]
        if value.shape != target[ours].shape:
            raise PretrainedError(f"weights file {path}: key {theirs!r} has shape {list(value.shape)}, but "
                                  f"{type(backbone).__name__}.{ours} needs {list(target[ours].shape)} (another "
                                  "width or architecture?)")
        if value.is_floating_point() and not bool(torch.isfinite(value).all()):
            raise PretrainedError(f"weights file {path}: key {theirs!r} holds non-finite values")
        loaded[ours] = value.detach().to(target[ours].dtype)
    if best.layout.init is not None:
        best.layout.init(backbone)
    backbone.load_state_dict(loaded, strict=False)
    from siamtrack.assets import sha256_of

    return PretrainedWeights(source=source, file=path.name if cached else str(path), sha256=sha256_of(path),
                             layout=best.layout.name, loaded=len(loaded), dropped=len(best.dropped),
                             initialised=len(best.initialised))
