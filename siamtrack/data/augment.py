"""The cropping and augmentation path shared by synthetic and real training pairs.

Numpy + cv2 only. Both :mod:`siamtrack.data.synthetic` (rendered frames) and
:mod:`siamtrack.data.pairs` (frames read from disk) end in :func:`crop_pair`,
so the network sees the same crop geometry and the same image degradations
whatever the source.

Negative pairs: the search crop does not contain the target. Their ``box`` is
placed wholly outside the search crop (see :func:`negative_box`), so every
label function that only looks at the box (SiamFC score maps, SiamRPN anchor
IoUs) already yields an all-negative target; items also carry an explicit
``negative`` flag.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, fields
from typing import Any, Protocol

import cv2
import numpy as np

from siamtrack import geometry
from siamtrack.data import scene


@dataclass(frozen=True)
class Effect:
    """One augmentation: applied with probability ``prob`` at a given ``strength`` (units per effect)."""

    prob: float = 0.0
    strength: float = 0.0

    def __post_init__(self) -> None:
        if not 0.0 <= float(self.prob) <= 1.0:
            raise ValueError(f"effect probability must be in [0, 1], got {self.prob}")
        if float(self.strength) < 0:
            raise ValueError(f"effect strength must be >= 0, got {self.strength}")

    def fires(self, rng: np.random.Generator, factor: float = 1.0) -> bool:
        """Draw whether the effect applies (probability ``prob · factor``); always consumes one number."""
        return bool(rng.random() < self.prob * factor) and self.strength > 0


def as_effect(value: Any, name: str) -> Effect:
    """Coerce a config value (``Effect``, mapping with ``prob``/``strength``) to an :class:`Effect`.

    Raises:
        TypeError: on unknown keys or a value of the wrong kind, naming the option.
    """
    if isinstance(value, Effect):
        return value
    if isinstance(value, Mapping):
        unknown = set(value) - {"prob", "strength"}
        if unknown:
            raise TypeError(f"option {name}: unknown key(s) {sorted(unknown)}; valid: ['prob', 'strength']")
        return Effect(float(value.get("prob", 0.0)), float(value.get("strength", 0.0)))
    raise TypeError(f"option {name} must be a mapping {{prob, strength}}, got {value!r}")


def option_names(*configs: type) -> frozenset[str]:
    """The field names of option dataclasses: the ``**options`` a pair dataset takes, as its ``keyword_options``.

    A dataset class publishes them so the training config's keys can be checked
    against it when the config is composed, before anything is built
    (:mod:`siamtrack.engine.schema`).
    """
    return frozenset(f.name for cls in configs for f in fields(cls))


def normalise_options(cls: type, config: Any | None, overrides: Mapping[str, Any], what: str) -> Any:
    """Build dataclass ``cls`` from ``config`` (an instance or ``None``) plus keyword ``overrides``.

    Lists (Hydra ``ListConfig`` too) become tuples and ``{prob, strength}``
    mappings become :class:`Effect`, so Hydra configs map 1:1 onto fields.

    Raises:
        TypeError: naming unknown option(s) and listing the valid ones.
    """
    config = config if config is not None else cls()
    base = {f.name: getattr(config, f.name) for f in fields(cls)}
    unknown = set(overrides) - set(base)
    if unknown:
        raise TypeError(f"unknown {what} option(s) {sorted(unknown)}; valid: {sorted(base)}")
    for key, value in overrides.items():
        if isinstance(base[key], Effect):
            value = as_effect(value, key)
        elif isinstance(base[key], tuple) and not isinstance(value, (str, bytes)):
            value = tuple(value)
        base[key] = value
    return cls(**base)


class CropOptions(Protocol):
    """The fields :func:`crop_pair` reads (both ``PairConfig`` and ``RealPairConfig`` have them)."""

    exemplar_size: int
    search_size: int
    context: float
    shift: float
    stretch: float
    search_scale_from: str
    illumination: Effect
    blur: Effect
    noise: Effect
    jpeg: Effect
    grayscale_prob: float
    exemplar_effects: float


SEARCH_SCALE_SOURCES = ("exemplar", "search")


def check_search_scale_from(value: str) -> None:
    """Raise ``ValueError`` unless ``value`` names a box :func:`crop_pair` can size the search crop from."""
    if value not in SEARCH_SCALE_SOURCES:
        raise ValueError(f"search_scale_from must be one of {list(SEARCH_SCALE_SOURCES)}, got {value!r}")


def negative_box(w: float, h: float, search_size: int) -> np.ndarray:
    """The ``box`` of a negative pair: the target's crop size, wholly above-left of the crop.

    Its centre lies more than ``search_size`` pixels outside, so no score-map
    cell and no anchor can match it.

    Returns:
        ``[4]`` float64 ``(x, y, w, h)`` in search-crop pixels.
    """
    return np.array([-search_size - w, -search_size - h, w, h], np.float64)


def degrade(image: np.ndarray, rng: np.random.Generator, cfg: CropOptions, factor: float = 1.0) -> np.ndarray:
    """Illumination change, blur (motion or defocus), sensor noise and JPEG, each by its own draw.

    Args:
        image: ``[H, W, 3]`` uint8 crop.
        rng: Random source (a fixed number of draws per effect keeps streams aligned).
        cfg: Effect settings.
        factor: Multiplies every probability (the exemplar gets fewer effects).

    Returns:
        ``[H, W, 3]`` uint8.
    """
    if cfg.illumination.fires(rng, factor):
        image = scene.illumination(image, rng, cfg.illumination.strength)
    if cfg.blur.fires(rng, factor):
        if rng.random() < 0.5:
            image = scene.motion_blur(image, rng.uniform(2, 12) * cfg.blur.strength, rng.uniform(0, 180))
        else:
            image = scene.defocus_blur(image, rng.uniform(0.5, 2.0) * cfg.blur.strength)
    if cfg.noise.fires(rng, factor):
        image = scene.sensor_noise(image, rng, rng.uniform(0.3, 1.0) * cfg.noise.strength)
    if cfg.jpeg.fires(rng, factor):
        image = scene.jpeg(image, int(round(95 - 80 * min(cfg.jpeg.strength, 1.0) * rng.random())))
    return image


def crop_pair(frame_z: np.ndarray, box_z: np.ndarray, frame_x: np.ndarray, box_x: np.ndarray | None,
              rng: np.random.Generator, cfg: CropOptions, center_x: np.ndarray | None = None) -> dict[str, Any]:
    """Exemplar and search crops with SiamFC context, shift/stretch jitter and degradations.

    ``cfg.search_scale_from`` says which box sizes the search crop:
    ``"exemplar"``, as at tracking time, so a scale change between the frames
    stays visible to the network (a box regressor, SiamRPN, learns to measure
    it); or ``"search"``, the search frame's own box, as SiamFC trains
    (siamfc-pytorch, SiamDW): the target has the same size in both crops up to
    the ``stretch`` jitter, so the score peaks at the matching scale and a
    scale pyramid can tell the scales apart. Negatives always use the exemplar's.

    Args:
        frame_z: ``[H, W, 3]`` uint8 exemplar frame.
        box_z: ``[4]`` target ``(x, y, w, h)`` in ``frame_z``.
        frame_x: ``[H', W', 3]`` uint8 search frame.
        box_x: ``[4]`` target in ``frame_x``, or ``None`` for a negative pair.
        rng: Random source.
        cfg: Crop and effect settings.
        center_x: Search-crop centre before the shift (negatives; default: ``box_x``'s centre).

    Returns:
        Dict with ``exemplar`` ``[Z, Z, 3]`` uint8, ``search`` ``[S, S, 3]``
        uint8, ``box`` ``[4]`` float64 in search-crop pixels (outside the crop
        for negatives) and ``negative`` bool.
    """
    z_size, x_size = cfg.exemplar_size, cfg.search_size
    s_z, s_x = geometry.context_sizes(box_z[2], box_z[3], cfg.context, z_size, x_size)
    exemplar = geometry.crop_square(frame_z, tuple(geometry.box_center(box_z)), s_z, z_size)
    if cfg.search_scale_from == "search" and box_x is not None:
        s_x = geometry.context_sizes(box_x[2], box_x[3], cfg.context, z_size, x_size)[1]
    s_x *= 1.0 + rng.uniform(-cfg.stretch, cfg.stretch)
    shift = rng.uniform(-cfg.shift, cfg.shift, 2) * s_x / x_size
    base = geometry.box_center(box_x) if box_x is not None else np.asarray(center_x, np.float64)
    centre = tuple(base + shift)
    search = geometry.crop_square(frame_x, centre, s_x, x_size)
    if box_x is not None:
        box = geometry.image_to_crop(box_x, centre, s_x, x_size)
    else:
        k = x_size / s_x
        box = negative_box(box_z[2] * k, box_z[3] * k, x_size)
    search = degrade(search, rng, cfg)
    exemplar = degrade(exemplar, rng, cfg, cfg.exemplar_effects)
    if rng.random() < cfg.grayscale_prob:  # grey videos exist (OTB, VOT): both crops lose colour
        exemplar = cv2.cvtColor(cv2.cvtColor(exemplar, cv2.COLOR_BGR2GRAY), cv2.COLOR_GRAY2BGR)
        search = cv2.cvtColor(cv2.cvtColor(search, cv2.COLOR_BGR2GRAY), cv2.COLOR_GRAY2BGR)
    return {"exemplar": exemplar, "search": search, "box": box, "negative": box_x is None}


def log_uniform(rng: np.random.Generator, lo: float, hi: float) -> float:
    """A draw uniform in ``log`` between ``lo`` and ``hi``."""
    return math.exp(rng.uniform(math.log(lo), math.log(hi)))
