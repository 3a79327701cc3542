"""Synthetic training pairs: the full procedural generator (``data=synthetic``).

A textured target from :mod:`siamtrack.data.scene` is rendered into two
frames of one cluttered scene. Between the exemplar frame and the search frame
the target moves, changes scale, aspect and in-plane rotation, deforms
non-rigidly and may be partly occluded, while the camera moves; look-alike
distractors (the target's texture family) move around it. The crops then pass
through the shared augmentation path (:func:`siamtrack.data.augment.crop_pair`:
shift/stretch jitter, illumination, blur, sensor noise, JPEG, greyscale). A
fraction of pairs are *negatives*: the target is absent from the search frame
and the crop is centred on a distractor or on background. Optionally a share
of scenes (``simple_style_prob``) is drawn in the first generator's plainer
style (:mod:`siamtrack.data.render`), with the same effects.

:func:`render_frames` is the pair *program*; what things look like comes from
an appearance source (:mod:`siamtrack.data.appearance`), so ``data=images``
(:mod:`siamtrack.data.image_pairs`) runs this very program with looks cut
from photos.

Item ``i`` of a dataset is a pure function of ``(seed, i)``: its random
generator is seeded with ``(seed, i)`` and the texture bank is a pure function
of ``bank_seed``, so results do not depend on DataLoader workers, their order
or the number of processes, and two indices never share a random stream.

The spine's first generator lives on, unchanged, in
:mod:`siamtrack.data.synthetic_v1` (``data=synthetic_v1``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace

import cv2
import numpy as np
import torch
from torch.utils.data import Dataset

from siamtrack.data import render, scene
from siamtrack.data.appearance import AppearanceSource, ProceduralSource
from siamtrack.data.augment import (Effect, check_search_scale_from, crop_pair, log_uniform, normalise_options,
                                   option_names)
from siamtrack.data.render import paste, sprite_matrix

_STREAM = 2  # the full generator's stream tag, distinct from the first generator's (seed, i)


def _fx(prob: float, strength: float) -> Effect:
    return field(default_factory=lambda: Effect(prob, strength))


@dataclass(frozen=True)
class PairConfig:
    """How pairs are rendered, changed between frames, cropped and degraded (sizes in pixels).

    Every :class:`~siamtrack.data.augment.Effect` has a ``prob`` (chance per
    pair) and a ``strength`` whose unit is given below.

    Attributes:
        exemplar_size: Side of the exemplar crop.
        search_size: Side of the search crop (SiamFC trains on 239, tracks on 255).
        context: Context factor, ``p = context · (w + h)``.
        frame_size: ``(H, W)`` of each rendered frame.
        target_size: Range of the target's ``sqrt(w · h)`` (log-uniform).
        aspect_range: Range of the target's ``w / h`` (log-uniform).
        clutter: Range of the number of clutter objects in the background.
        shift: Translation of the target from the search-crop centre: uniform in
            ``±shift`` crop pixels per axis (SiamFC: 4-8; SiamRPN-style: 64).
        stretch: Maximum relative stretch of the search crop side (SiamFC: 0.05).
        search_scale_from: Which box sizes the search crop: ``"exemplar"``
            (the scale change between the frames stays visible, as at
            tracking time: what a box regressor learns from) or ``"search"``
            (the target has the same size in both crops, as siamfc-pytorch
            trains); see :func:`~siamtrack.data.augment.crop_pair`. The
            default keeps the change visible: SiamFC trained with ``"search"``
            tracked worse at the demo budget (``scripts/compare_generators.py``,
            3 seeds: AUC 0.639 → 0.618 on the v1 benchmark, 0.538 → 0.528 on v2).
        motion: Target motion in the scene between frames; strength: std in target sizes.
        camera: Camera (background) motion; strength: std in pixels.
        scale: Scale change; strength: std of the log scale.
        aspect: Aspect-ratio change; strength: std of the log aspect.
        rotation: In-plane rotation change; strength: std in degrees.
        deformation: Non-rigid deformation; strength: displacement std as a fraction of the target's side.
        perspective: A mild perspective tilt of the target in the search frame
            (a random homography of its canvas, :func:`~siamtrack.data.scene.perspective`);
            strength: largest corner shift as a fraction of the target's side. Drawn only
            when its probability is above 0, so the off default keeps the streams made
            before it existed; on in ``data=images``.
        occlusion: An occluder over the target in the search frame; strength: largest covered fraction.
        distractors: Look-alikes with the target's texture family; strength: the most of them.
        illumination: Brightness/contrast/colour cast/shadow; strength: std of the log gain.
        blur: Motion or defocus blur; strength: 1 = motion up to 12 px or defocus sigma up to 2 px.
        noise: Sensor noise; strength: largest std in grey levels.
        jpeg: JPEG artefacts; strength in [0, 1]: 1 = quality down to 15.
        grayscale_prob: Chance that both crops are grey.
        simple_style_prob: Chance that a pair's scene is drawn in the first
            generator's plainer style (:mod:`siamtrack.data.render`: smoother
            backgrounds, fewer texture families, no shading) instead of the
            rich one (:mod:`siamtrack.data.scene`); every between-frame effect
            and image degradation still applies. Mixing both widens the
            appearance distribution the network sees. Off by default: at the
            demo budget it did not help (``scripts/compare_generators.py``).
        swap_prob: Chance that a positive pair's two target poses (shape,
            size, aspect, angle) trade frames. The changes are drawn from the
            exemplar frame to the search frame, and some grow the box on average
            (a rotation or deformation of the second frame only widens its
            axis-aligned box: mean log size +0.02 with ``experiment=siamrpn``);
            swapping half the poses makes them symmetric, so the size a box
            regressor is taught to expect has no drift (a tracker compounds it
            every frame). The occluder stays in the search frame: at tracking
            time the exemplar is the clean first frame. On in the SiamRPN
            recipe (``experiment=siamrpn``); off by default, as SiamFC (which
            takes its size from a scale pyramid) did not gain from it
            (``scripts/compare_generators.py``, 3 seeds: AUC 0.639 → 0.624 on
            the v1 benchmark, 0.538 → 0.538 on v2).
        exemplar_effects: Factor on the image-effect probabilities for the exemplar crop.
        negative_prob: Chance of a negative pair (target absent from the search crop).
        negative_distractor_prob: Chance that a negative's crop is centred on a distractor.
        bank_seed: Seed of the texture bank.
        curriculum: Share of training over which the pairs get harder: the
            probabilities of :data:`CURRICULUM_EFFECTS` and ``negative_prob``
            ramp linearly from 0 at the first step to their set values at
            this fraction of ``max_steps`` (target and camera motion stay on
            throughout). ``0``: off, every item at full difficulty. Needs
            the training progress with each index (:class:`SyntheticPairs`
            asks the trainer for it through ``wants_progress``); items fetched
            by a bare index (validation, previews) are at full difficulty. Off
            by default: SiamFC did not gain from it at the demo budget
            (``scripts/compare_generators.py``, 3 seeds, ``curriculum=0.5``:
            AUC 0.639 → 0.619 on the v1 benchmark, 0.538 → 0.545 on v2).
    """

    exemplar_size: int = 127
    search_size: int = 255
    context: float = 0.5
    frame_size: tuple[int, int] = (320, 320)
    target_size: tuple[float, float] = (20.0, 90.0)
    aspect_range: tuple[float, float] = (0.4, 2.5)
    clutter: tuple[int, int] = (4, 14)
    shift: float = 8.0
    stretch: float = 0.05
    search_scale_from: str = "exemplar"
    motion: Effect = _fx(1.0, 0.3)
    camera: Effect = _fx(1.0, 6.0)
    scale: Effect = _fx(0.8, 0.12)
    aspect: Effect = _fx(0.5, 0.1)
    rotation: Effect = _fx(0.5, 12.0)
    deformation: Effect = _fx(0.4, 0.06)
    perspective: Effect = _fx(0.0, 0.08)
    occlusion: Effect = _fx(0.25, 0.45)
    distractors: Effect = _fx(0.6, 3.0)
    illumination: Effect = _fx(0.6, 0.2)
    blur: Effect = _fx(0.3, 1.0)
    noise: Effect = _fx(0.4, 8.0)
    jpeg: Effect = _fx(0.3, 0.6)
    grayscale_prob: float = 0.05
    simple_style_prob: float = 0.0
    swap_prob: float = 0.0
    exemplar_effects: float = 0.5
    negative_prob: float = 0.1
    negative_distractor_prob: float = 0.6
    bank_seed: int = 0
    curriculum: float = 0.0

    def __post_init__(self) -> None:
        check_search_scale_from(self.search_scale_from)
        if not 0.0 <= float(self.curriculum) <= 1.0:
            raise ValueError(f"curriculum is a share of training in [0, 1], got {self.curriculum}")


#: The effects a curriculum fades in (every :class:`Effect` but the target's and the camera's motion).
CURRICULUM_EFFECTS = ("scale", "aspect", "rotation", "deformation", "perspective", "occlusion", "distractors",
                      "illumination", "blur", "noise", "jpeg")


def at_progress(cfg: PairConfig, progress: float) -> PairConfig:
    """``cfg`` as its curriculum has it at ``progress`` (share of training done; ``1``: the end, full difficulty).

    The probabilities of :data:`CURRICULUM_EFFECTS` and ``negative_prob`` are
    scaled by ``min(1, progress / cfg.curriculum)``; strengths stay. The
    scene and the target are drawn before any effect, so item ``i`` keeps
    them whatever the progress.
    """
    if cfg.curriculum <= 0 or progress >= cfg.curriculum:
        return cfg
    factor = max(0.0, progress) / cfg.curriculum
    faded = {name: Effect(getattr(cfg, name).prob * factor, getattr(cfg, name).strength) for name in CURRICULUM_EFFECTS}
    return replace(cfg, negative_prob=cfg.negative_prob * factor, **faded)


def _inside_frame(center: np.ndarray, frame_size: tuple[int, int]) -> bool:
    return 0 <= center[0] < frame_size[1] and 0 <= center[1] < frame_size[0]


def render_frames(rng: np.random.Generator, cfg: PairConfig, source: AppearanceSource | None = None) -> dict:
    """Render the exemplar frame and the search frame of one pair.

    This is the pair *program* (what moves and changes between the frames);
    ``source`` gives what things look like (:mod:`siamtrack.data.appearance`).

    Args:
        rng: Random source of the pair.
        cfg: What changes between the frames, and how much.
        source: The appearance of backgrounds, targets, look-alikes and
            occluders; default: the procedural renderers (``cfg.bank_seed``,
            ``cfg.simple_style_prob``).

    Returns:
        Dict with ``frames`` (two ``[H, W, 3]`` uint8), ``box_z`` (``[4]``),
        ``box_x`` (``[4]``, or ``None`` for a negative), ``center_x`` (``[2]``:
        where the target, or the decoy of a negative, is in the search frame),
        ``negative`` and ``photos`` (the photos the pair was cut from, in order
        of first use; empty for procedural looks); or ``None`` when the target
        left a frame.
    """
    fh, fw = cfg.frame_size
    look = (source or ProceduralSource(cfg.bank_seed, cfg.simple_style_prob)).start(rng)
    cam_std = cfg.camera.strength if cfg.camera.fires(rng) else 0.0
    margin = int(4 * cfg.camera.strength) + 8
    clutter = int(rng.integers(cfg.clutter[0], cfg.clutter[1], endpoint=True))
    scene_img = look.background(rng, fh + 2 * margin, fw + 2 * margin, clutter)
    size = log_uniform(rng, *cfg.target_size)
    aspect = log_uniform(rng, *cfg.aspect_range)
    w0, h0 = size * math.sqrt(aspect), size / math.sqrt(aspect)
    target = look.target(rng, w0, h0)
    c1 = np.array([rng.uniform(0.2, 0.8) * fw, rng.uniform(0.2, 0.8) * fh])

    def look_alike() -> render.Sprite:
        w, h = w0 * rng.uniform(0.75, 1.3), h0 * rng.uniform(0.75, 1.3)
        return look.look_alike(rng, w, h)

    distractors = []  # (sprite, position in frame 1, motion to frame 2, angle)
    if cfg.distractors.fires(rng):
        for _ in range(int(rng.integers(1, max(int(cfg.distractors.strength), 1), endpoint=True))):
            d = look_alike()
            if rng.random() < 0.6:  # near the target, where it competes inside the search crop
                ang = rng.uniform(0, 2 * math.pi)
                pos = c1 + rng.uniform(1.1, 2.5) * size * np.array([math.cos(ang), math.sin(ang)])
            else:
                pos = rng.uniform([0, 0], [fw, fh])
            distractors.append((d, pos, rng.normal(0, 0.2 * size, 2), rng.uniform(0, 360)))

    c2 = c1 + (rng.normal(0, cfg.motion.strength * size, 2) if cfg.motion.fires(rng) else 0.0)
    angle1 = rng.uniform(-180, 180) if rng.random() < 0.3 else rng.normal(0, 10)
    angle2 = angle1 + (rng.normal(0, cfg.rotation.strength) if cfg.rotation.fires(rng) else 0.0)
    s2 = math.exp(rng.normal(0, cfg.scale.strength)) if cfg.scale.fires(rng) else 1.0
    a2 = math.exp(rng.normal(0, cfg.aspect.strength)) if cfg.aspect.fires(rng) else 1.0
    cam = rng.normal(0, cam_std, 2)
    target2 = scene.deform(target, rng, cfg.deformation.strength) if cfg.deformation.fires(rng) else target
    if cfg.perspective.prob > 0 and cfg.perspective.fires(rng):  # drawn only when on: older streams stay
        target2 = scene.perspective(target2, rng, cfg.perspective.strength)
    negative = bool(rng.random() < cfg.negative_prob)
    decoy = look_alike() if negative and rng.random() < cfg.negative_distractor_prob else None
    occluder = None
    if not negative and cfg.occlusion.fires(rng):
        occluder = look.occluder(rng, size, bool(rng.random() < 0.3), (0.5, 1.2))  # up to 1.2 target sizes
        # Place it so it covers up to `strength` of the target: centre at (1 − cover) target radii away.
        cover = rng.uniform(0.1, 1.0) * cfg.occlusion.strength
        ang = rng.uniform(0, 2 * math.pi)
        occ_offset = (1.0 - cover) * size * np.array([math.cos(ang), math.sin(ang)])
        occ_angle = rng.uniform(0, 360)

    # The target's pose (shape, size, aspect, angle) in each frame; the occluder stays in the search frame.
    pose_z = (target, (1.0, 1.0), angle1)
    pose_x = (target2, (s2 * math.sqrt(a2), s2 / math.sqrt(a2)), angle2)
    # Drawn only when enabled, so swap_prob=0 keeps the stream of earlier versions bit for bit.
    if not negative and cfg.swap_prob > 0 and rng.random() < cfg.swap_prob:
        pose_z, pose_x = pose_x, pose_z

    frames, boxes = [], []
    for k, offset in enumerate((np.zeros(2), cam)):
        ox, oy = (margin + np.round(offset)).astype(int).clip(0, 2 * margin)
        frame = scene_img[oy:oy + fh, ox:ox + fw].copy()
        shift = np.array([margin - ox, margin - oy], np.float64)  # scene -> this frame
        for d, pos, move, angle in distractors:
            p = pos + (move if k else 0.0) + shift
            paste(frame, d, sprite_matrix(d, tuple(p), (1.0, 1.0), angle + (8.0 * k)))
        if k == 0:
            sprite, stretch, angle = pose_z
            box = paste(frame, sprite, sprite_matrix(sprite, tuple(c1), stretch, angle))
        elif not negative:
            sprite, stretch, angle = pose_x
            box = paste(frame, sprite, sprite_matrix(sprite, tuple(c2), stretch, angle))
            if occluder is not None:
                paste(frame, occluder, sprite_matrix(occluder, tuple(c2 + occ_offset), (1.0, 1.0), occ_angle))
        else:
            box = None
            if decoy is not None:  # a look-alike where the target would be: the hardest negative
                paste(frame, decoy, sprite_matrix(decoy, tuple(c2), (1.0, 1.0), rng.uniform(0, 360)))
        frames.append(frame)
        boxes.append(box)
    if boxes[0] is None or (not negative and boxes[1] is None) or not _inside_frame(c2, cfg.frame_size):
        return None
    return {"frames": frames, "box_z": boxes[0], "box_x": boxes[1], "center_x": c2, "negative": negative,
            "photos": list(getattr(look, "used", ()))}


def draw_frames(seed: int, index: int, cfg: PairConfig, source: AppearanceSource | None = None,
                stream: int = _STREAM) -> tuple[dict, np.random.Generator]:
    """The two frames of pair ``index`` of stream ``seed`` (:func:`render_frames`'s dict) and the RNG that drew them.

    Args:
        seed: Stream seed.
        index: Pair index.
        cfg: Pair options.
        source: Appearance source (default: procedural, see :func:`render_frames`).
        stream: Stream tag; each pair source has its own, so two sources with one seed never share a stream.

    Raises:
        RuntimeError: if the target left a frame in all 16 derived streams.
    """
    for attempt in range(16):  # the target may leave a frame: draw again from a derived stream
        rng = np.random.default_rng([seed, index, stream, attempt])
        drawn = render_frames(rng, cfg, source)
        if drawn is not None:
            return drawn, rng
    raise RuntimeError(f"pair {index} of seed {seed}: the target left the frame 16 times; "
                       f"check frame_size {cfg.frame_size} against target_size {cfg.target_size}")


def render_pair(seed: int, index: int, cfg: PairConfig, source: AppearanceSource | None = None,
                stream: int = _STREAM) -> dict[str, np.ndarray]:
    """Render pair ``index`` of stream ``seed`` (``source`` and ``stream`` as in :func:`draw_frames`).

    Returns:
        Dict with ``exemplar`` ``[Z, Z, 3]`` uint8 BGR, ``search`` ``[S, S, 3]``
        uint8 BGR, ``box`` ``[4]`` float64, the target's ``(x, y, w, h)`` in
        search-crop pixels (wholly outside the crop for a negative pair), and
        ``negative`` (bool).
    """
    drawn, rng = draw_frames(seed, index, cfg, source, stream)  # the crop and its effects continue the stream
    frame_z, frame_x = drawn["frames"]
    return crop_pair(frame_z, drawn["box_z"], frame_x, drawn["box_x"], rng, cfg, center_x=drawn["center_x"])


def to_tensor(image: np.ndarray) -> torch.Tensor:
    """``[H, W, 3]`` uint8 → ``[3, H, W]`` float32 with raw 0..255 values (SiamFC convention)."""
    return torch.from_numpy(np.ascontiguousarray(image.transpose(2, 0, 1))).float()


def check_pixels(image: np.ndarray, where: str) -> None:
    """Refuse crop pixels that are not raw 0..255 values: NaN, inf, or beyond the range.

    Frames read from files are uint8 and always pass; a reader or dataset of its
    own that yields float frames could carry NaN/inf (a NaN loss) or values
    such as 3e38 (a finite loss, but BatchNorm's running variance overflows).

    Args:
        image: ``[H, W, 3]`` crop.
        where: The source and item, named in the error.

    Raises:
        ValueError: naming ``where``, how many values are bad and the first one.
    """
    if image.dtype == np.uint8:
        return
    values = np.asarray(image, np.float64)
    bad = ~np.isfinite(values) | (values < 0) | (values > 255)
    if bad.any():
        first = float(values[bad].flat[0])
        raise ValueError(f"{where} holds {int(bad.sum())} pixel value(s) that are not raw 0..255 values (first: "
                         f"{first!r}); the frames of this source are broken (non-finite or out of range)")


def pair_to_item(pair: dict, where: str = "a training pair") -> dict[str, torch.Tensor]:
    """A rendered or read pair as a training item (the dict every task consumes).

    Args:
        pair: ``exemplar`` / ``search`` crops ``[H, W, 3]`` (uint8, or float with raw 0..255 values), ``box``
            and optionally ``negative``.
        where: The source and index of the pair, named when a crop holds a bad pixel (:func:`check_pixels`).

    Raises:
        ValueError: for a crop pixel that is NaN, inf or outside 0..255.
    """
    for key in ("exemplar", "search"):
        check_pixels(pair[key], f"{where}: the {key} crop")
    return {
        "exemplar": to_tensor(pair["exemplar"]),
        "search": to_tensor(pair["search"]),
        "box": torch.from_numpy(np.asarray(pair["box"], np.float64)).float(),
        "negative": torch.tensor(bool(pair.get("negative", False))),
    }


class SyntheticPairs(Dataset):
    """Map-style dataset of synthetic exemplar/search pairs.

    Args:
        seed: Stream seed; item ``i`` is a pure function of ``(seed, i)``.
        length: Number of items (an epoch).
        config: Rendering options; keyword overrides (any :class:`PairConfig`
            field; effects as ``{prob, strength}`` mappings) are applied on top.

    Items are dicts: ``exemplar`` ``[3, Z, Z]`` float32 (0..255, BGR),
    ``search`` ``[3, S, S]`` float32, ``box`` ``[4]`` float32 (target in
    search-crop pixels, ``(x, y, w, h)``; outside the crop for negatives) and
    ``negative`` (bool scalar tensor).

    Raises:
        TypeError: on an unknown option, naming it.
    """

    #: What ``**overrides`` takes (checked when the training config is composed).
    keyword_options = option_names(PairConfig)

    def __init__(self, seed: int = 0, length: int = 100_000, config: PairConfig | None = None, **overrides):
        self.config = normalise_options(PairConfig, config, overrides, "synthetic data")
        self.seed = int(seed)
        self.length = int(length)

    @property
    def wants_progress(self) -> bool:
        """Whether items depend on training progress (a curriculum): the trainer then passes ``(index, progress)``."""
        return self.config.curriculum > 0

    def __len__(self) -> int:
        return self.length

    def __getitem__(self, key: int | tuple[int, float]) -> dict[str, torch.Tensor]:
        """Pair ``key``: an index, or ``(index, progress)`` with the share of training done (see ``curriculum``)."""
        index, progress = key if isinstance(key, tuple) else (key, 1.0)
        if not 0 <= index < self.length:
            raise IndexError(f"index {index} out of range for {self.length} pairs")
        return pair_to_item(self.render(int(index), at_progress(self.config, float(progress))),
                            f"synthetic data (seed {self.seed}) pair {index}")

    def render(self, index: int, cfg: PairConfig) -> dict:
        """Pair ``index`` rendered with ``cfg`` (:func:`render_pair`'s dict); sources with other looks override it."""
        return render_pair(self.seed, index, cfg)


def worker_init(_worker_id: int) -> None:
    """DataLoader worker hook: one cv2 thread per worker so workers don't oversubscribe cores."""
    cv2.setNumThreads(1)
