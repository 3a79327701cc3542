"""The spine's first synthetic pair generator (``data=synthetic_v1``), kept bit-for-bit.

It is the baseline the full generator (:mod:`siamtrack.data.synthetic`) is
compared against (``scripts/compare_generators.py``): a textured target
rendered twice on a cluttered scene, with mild motion, scale, rotation and
brightness changes, and no negatives.

Item ``i`` of a dataset is a pure function of ``(seed, i)``: its random
generator is seeded with the pair ``(seed, i)``, so results do not depend on
DataLoader workers, their order or the number of processes, and two indices
never share a random stream.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import asdict, dataclass

import cv2
import numpy as np
import torch
from torch.utils.data import Dataset

from siamtrack import geometry
from siamtrack.data import render
from siamtrack.data.augment import option_names
from siamtrack.data.synthetic import to_tensor


@dataclass(frozen=True)
class PairConfigV1:
    """How pairs are rendered and cropped (all sizes in pixels).

    Attributes:
        exemplar_size: Side of the exemplar crop.
        search_size: Side of the search crop (SiamFC trains on 239, tracks on 255).
        context: Context factor, ``p = context · (w + h)``.
        frame_size: ``(H, W)`` of each rendered frame.
        target_size: Range of the target's ``sqrt(w · h)`` (log-uniform).
        aspect_range: Range of the target's ``w / h`` (log-uniform).
        clutter: Range of the number of clutter objects in the background.
        distractor_prob: Probability of adding objects with the target's texture family.
        motion: Target translation between frames, in target sizes (std).
        camera_motion: Background translation between frames in pixels (std).
        scale_change: Std of the log scale change between frames.
        aspect_change: Std of the log aspect change between frames.
        rotation: In-plane rotation change between frames, degrees (std).
        brightness: Std of the log gain and of the additive bias/255 in frame 2.
        shift: Maximum random shift of the search crop centre, search-crop pixels.
        stretch: Maximum relative stretch of the search crop side (SiamFC: 0.05).
    """

    exemplar_size: int = 127
    search_size: int = 255
    context: float = 0.5
    frame_size: tuple[int, int] = (320, 320)
    target_size: tuple[float, float] = (20.0, 90.0)
    aspect_range: tuple[float, float] = (0.5, 2.0)
    clutter: tuple[int, int] = (4, 16)
    distractor_prob: float = 0.5
    motion: float = 0.3
    camera_motion: float = 6.0
    scale_change: float = 0.1
    aspect_change: float = 0.08
    rotation: float = 8.0
    brightness: float = 0.12
    shift: float = 8.0
    stretch: float = 0.05


def _log_uniform(rng: np.random.Generator, lo: float, hi: float) -> float:
    return math.exp(rng.uniform(math.log(lo), math.log(hi)))


def render_pair_v1(seed: int, index: int, cfg: PairConfigV1) -> dict[str, np.ndarray]:
    """Render pair ``index`` of stream ``seed``.

    Returns:
        Dict with ``exemplar`` ``[Z, Z, 3]`` uint8 BGR, ``search`` ``[S, S, 3]``
        uint8 BGR and ``box`` ``[4]`` float64, the target's ``(x, y, w, h)`` in
        search-crop pixels.
    """
    rng = np.random.default_rng([seed, index])
    fh, fw = cfg.frame_size
    margin = int(4 * cfg.camera_motion) + 8
    scene = render.background(rng, fh + 2 * margin, fw + 2 * margin, int(rng.integers(*cfg.clutter, endpoint=True)))

    size = _log_uniform(rng, *cfg.target_size)
    aspect = _log_uniform(rng, *cfg.aspect_range)
    w0, h0 = size * math.sqrt(aspect), size / math.sqrt(aspect)
    target = render.random_sprite(rng, w0, h0)
    distractors = []
    if rng.random() < cfg.distractor_prob:
        for _ in range(int(rng.integers(1, 4))):
            d = render.random_sprite(rng, w0 * rng.uniform(0.7, 1.3), h0 * rng.uniform(0.7, 1.3), target.texture_kind)
            distractors.append((d, rng.uniform(0, fw), rng.uniform(0, fh), rng.uniform(0, 360)))

    c1 = np.array([rng.uniform(0.15, 0.85) * fw, rng.uniform(0.15, 0.85) * fh])
    c2 = c1 + rng.normal(0, cfg.motion * size, 2)
    angle1 = rng.uniform(-180, 180) if rng.random() < 0.3 else rng.normal(0, 10)
    angle2 = angle1 + rng.normal(0, cfg.rotation)
    s2 = math.exp(rng.normal(0, cfg.scale_change))
    a2 = math.exp(rng.normal(0, cfg.aspect_change))
    cam = rng.normal(0, cfg.camera_motion, 2)

    frames, boxes = [], []
    for center, scale_xy, angle, offset in (
        (c1, (1.0, 1.0), angle1, np.zeros(2)),
        (c2, (s2 * math.sqrt(a2), s2 / math.sqrt(a2)), angle2, cam),
    ):
        ox, oy = (margin + np.round(offset)).astype(int).clip(0, 2 * margin)
        frame = scene[oy:oy + fh, ox:ox + fw].copy()
        for d, dx, dy, da in distractors:
            render.paste(frame, d, render.sprite_matrix(d, (dx - ox + margin, dy - oy + margin), (1, 1), da))
        box = render.paste(frame, target, render.sprite_matrix(target, tuple(center), scale_xy, angle))
        frames.append(frame)
        boxes.append(box)
    if boxes[0] is None or boxes[1] is None:  # target left the frame: draw another pair
        return render_pair_v1(seed, index + (1 << 40), cfg)

    gain = math.exp(rng.normal(0, cfg.brightness))
    bias = rng.normal(0, cfg.brightness) * 255
    frames[1] = render.photometric(frames[1], gain, bias, rng.uniform(0.9, 1.1, 3))

    box1, box2 = boxes
    s_z, s_x = geometry.context_sizes(box1[2], box1[3], cfg.context, cfg.exemplar_size, cfg.search_size)
    exemplar = geometry.crop_square(frames[0], tuple(geometry.box_center(box1)), s_z, cfg.exemplar_size)
    # The search crop is sized from frame 1's target, as at tracking time, so the
    # scale change between frames is visible to the network; shift and stretch it.
    s_x *= 1.0 + rng.uniform(-cfg.stretch, cfg.stretch)
    shift = rng.uniform(-cfg.shift, cfg.shift, 2) * s_x / cfg.search_size
    search_center = tuple(geometry.box_center(box2) + shift)
    search = geometry.crop_square(frames[1], search_center, s_x, cfg.search_size)
    box = geometry.image_to_crop(box2, search_center, s_x, cfg.search_size)
    return {"exemplar": exemplar, "search": search, "box": box}


class SyntheticPairsV1(Dataset):
    """Map-style dataset of synthetic exemplar/search pairs.

    Args:
        seed: Stream seed; item ``i`` is a pure function of ``(seed, i)``.
        length: Number of items (an epoch).
        config: Rendering options; keyword overrides are applied on top.

    Items are dicts: ``exemplar`` ``[3, Z, Z]`` float32 (0..255, BGR),
    ``search`` ``[3, S, S]`` float32, ``box`` ``[4]`` float32 (target in
    search-crop pixels, ``(x, y, w, h)``).
    """

    #: What ``**overrides`` takes (checked when the training config is composed).
    keyword_options = option_names(PairConfigV1)

    def __init__(self, seed: int = 0, length: int = 100_000, config: PairConfigV1 | None = None, **overrides):
        base = asdict(config or PairConfigV1())
        unknown = set(overrides) - set(base)
        if unknown:
            raise TypeError(f"unknown synthetic data option(s) {sorted(unknown)}; valid: {sorted(base)}")
        base.update({k: tuple(v) if isinstance(v, Sequence) and not isinstance(v, str) else v for k, v in overrides.items()})
        self.config = PairConfigV1(**base)
        self.seed = int(seed)
        self.length = int(length)

    def __len__(self) -> int:
        return self.length

    def __getitem__(self, index: int) -> dict[str, torch.Tensor]:
        if not 0 <= index < self.length:
            raise IndexError(f"index {index} out of range for {self.length} pairs")
        pair = render_pair_v1(self.seed, int(index), self.config)
        return {
            "exemplar": to_tensor(pair["exemplar"]),
            "search": to_tensor(pair["search"]),
            "box": torch.from_numpy(pair["box"]).float(),
            "negative": torch.tensor(False),  # the same keys as the full generator, so sources can mix
        }
