"""Training pairs from real datasets, and a weighted mixture of pair sources.

:class:`TrackingPairs` samples two frames of one track within a frame range,
skipping frames where the target is absent, too small, too large or of
extreme aspect ratio, and crops them through the same path as the synthetic
generator (:func:`siamtrack.data.augment.crop_pair`). :class:`StillPairs`
makes pairs from annotated still images (COCO): exemplar and search are two
augmentations of one image, as DaSiamRPN and SiamRPN++ train on COCO and
ImageNet DET. :class:`MixedPairs` draws each item from one of several
datasets with given weights (``data=mix``). All are pure functions of
``(seed, index)``.
"""

from __future__ import annotations

import logging
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

import cv2
import numpy as np
import torch
from torch.utils.data import Dataset

from siamtrack.data.augment import (Effect, check_search_scale_from, crop_pair, log_uniform, normalise_options,
                                   option_names)
from siamtrack.data.readers import AnnotatedImages, LoadReport
from siamtrack.data.registry import READERS, reader_of
from siamtrack.data.sequence import Sequence
from siamtrack.data.synthetic import PairConfig, pair_to_item

log = logging.getLogger(__name__)

_STREAM = 0x7EA1  # real-data item streams, apart from the synthetic ones with the same seed
_STILL_STREAM = 0x57111
_MIX_STREAM = 0x313


def _fx(prob: float, strength: float) -> Effect:
    return field(default_factory=lambda: Effect(prob, strength))


@dataclass(frozen=True)
class RealPairConfig:
    """Sampling, filtering, cropping and augmentation of real-data pairs (sizes in pixels).

    Attributes:
        exemplar_size: Side of the exemplar crop.
        search_size: Side of the search crop.
        context: Context factor, ``p = context · (w + h)``.
        frame_range: Largest frame distance between exemplar and search frame (SiamFC/pysot: 100).
        min_size: Frames whose target ``sqrt(w · h)`` is below this are skipped.
        max_size: Frames whose target ``sqrt(w · h)`` is above this are skipped.
        max_aspect: Frames whose ``max(w/h, h/w)`` exceeds this are skipped.
        min_cover: GOT-10k: frames with ``cover.label`` below this (0-8) count as absent.
        shift: Translation jitter of the search-crop centre, ``±shift`` crop pixels.
        stretch: Relative stretch jitter of the search crop side.
        search_scale_from: As :class:`~siamtrack.data.synthetic.PairConfig`.
        illumination: As :class:`~siamtrack.data.synthetic.PairConfig`.
        blur: As :class:`~siamtrack.data.synthetic.PairConfig`.
        noise: As :class:`~siamtrack.data.synthetic.PairConfig`.
        jpeg: As :class:`~siamtrack.data.synthetic.PairConfig` (real frames are JPEG already: off).
        grayscale_prob: Chance that both crops are grey.
        exemplar_effects: Factor on the effect probabilities for the exemplar.
        negative_prob: Chance of a negative pair: the search crop comes from another track.
        aspect_jitter: The search frame's width is scaled by a log-uniform factor
            in ``[1/(1+a), 1+a]`` before cropping (0: off), so the target's aspect
            ratio changes between the crops; with ``stretch`` this is pysot's
            independent per-axis scale jitter. Axis-aligned: the box stays exact.
        flip_prob: Chance that both crops are mirrored left-right (the box with
            them): the pair stays consistent, the image is new.
    """

    exemplar_size: int = 127
    search_size: int = 255
    context: float = 0.5
    frame_range: int = 100
    min_size: float = 8.0
    max_size: float = 2000.0
    max_aspect: float = 6.0
    min_cover: int = 1
    shift: float = 8.0
    stretch: float = 0.05
    search_scale_from: str = "exemplar"
    illumination: Effect = _fx(0.3, 0.15)
    blur: Effect = _fx(0.15, 0.6)
    noise: Effect = _fx(0.1, 4.0)
    jpeg: Effect = _fx(0.0, 0.0)
    grayscale_prob: float = 0.05
    exemplar_effects: float = 0.3
    negative_prob: float = 0.0
    aspect_jitter: float = 0.0
    flip_prob: float = 0.0

    def __post_init__(self) -> None:
        check_search_scale_from(self.search_scale_from)
        if not 0.0 <= float(self.flip_prob) <= 1.0:
            raise ValueError(f"flip_prob must be in [0, 1], got {self.flip_prob}")
        if float(self.aspect_jitter) < 0:
            raise ValueError(f"aspect_jitter must be >= 0, got {self.aspect_jitter}")


#: Still-image defaults: pysot's search-crop jitter on COCO/DET (shift 64 crop px, scale 0.18 per axis), and
#: 16 px as the smallest box: a smaller one is magnified more than 4x into the exemplar crop.
STILL_DEFAULTS = RealPairConfig(min_size=16.0, shift=64.0, stretch=0.18, aspect_jitter=0.18, flip_prob=0.5)


#: Options of the synthetic generator that real-data pairs do not have.
SYNTHETIC_ONLY = option_names(PairConfig) - option_names(RealPairConfig)
#: What the real-data pair sources' ``**options`` take: their own, and the synthetic-only ones (ignored with a note).
REAL_OPTIONS = option_names(RealPairConfig, PairConfig)


def split_options(options: dict[str, Any]) -> tuple[dict[str, Any], list[str]]:
    """Drop the synthetic-only options from ``options``; returns the rest and the dropped names.

    Options only the synthetic generator knows (an experiment written for synthetic data, such as
    experiment=tiny's frame_size) are ignored with a note rather than refused, so experiments compose.
    """
    ignored = sorted(set(options) & SYNTHETIC_ONLY)
    return {k: v for k, v in options.items() if k not in ignored}, ignored


def filter_boxes(boxes: np.ndarray, cfg: RealPairConfig) -> tuple[np.ndarray, dict[str, int]]:
    """Which boxes may be a pair's target: present, not too small or too large, not of extreme aspect.

    Args:
        boxes: ``[N, 4]`` ``(x, y, w, h)``; a NaN row is an absent target.
        cfg: ``min_size``, ``max_size`` (on ``sqrt(w · h)``) and ``max_aspect``.

    Returns:
        ``[N]`` bool, and the counts ``too_small``, ``too_large``, ``extreme_aspect``
        (each box counted under the first filter it fails, in that order).
    """
    present = ~np.isnan(boxes).any(1)
    w, h = np.where(present, boxes[:, 2], 1.0), np.where(present, boxes[:, 3], 1.0)
    side = np.sqrt(w * h)
    small = present & (side < cfg.min_size)
    large = present & ~small & (side > cfg.max_size)
    odd = present & ~small & ~large & (np.maximum(w / h, h / w) > cfg.max_aspect)
    counts = dict(too_small=int(small.sum()), too_large=int(large.sum()), extreme_aspect=int(odd.sum()))
    return present & ~small & ~large & ~odd, counts


def _filter_text(counts: dict[str, int], cfg: RealPairConfig) -> str:
    return (f"{counts['too_small']} too small (<{cfg.min_size:g} px), {counts['too_large']} too large "
            f"(>{cfg.max_size:g} px), {counts['extreme_aspect']} extreme aspect (>{cfg.max_aspect:g})")


def augmented_pair(frame_z: np.ndarray, box_z: np.ndarray, frame_x: np.ndarray, box_x: np.ndarray | None,
                   rng: np.random.Generator, cfg: RealPairConfig, center_x: np.ndarray | None = None
                   ) -> dict[str, Any]:
    """:func:`~siamtrack.data.augment.crop_pair` plus the real-data extras ``aspect_jitter`` and ``flip_prob``.

    Both extras are axis-aligned, so the box follows exactly: the width stretch
    scales x by the same factor as the image (``cv2.resize`` with ``fx`` maps
    continuous coordinate ``x`` to ``fx · x``), and the mirror maps a crop
    coordinate ``u`` to ``S − u``. An extra that is off draws no random number,
    so turning one on changes no other draw of an item (and the items of a
    config without them are what they were before they existed).

    The width stretch resamples the search frame before the crop resamples it
    again; an object's edges in the search crop then sit within about 0.25
    crop pixel (rms, no bias) of the box, against 0.01 without it (measured in
    ``tests/test_coco_lasot.py``). A single warp would need an aspect argument
    in :func:`~siamtrack.geometry.crop_square` and ``crop_pair``.

    Args:
        frame_z: ``[H, W, 3]`` uint8 exemplar frame.
        box_z: ``[4]`` target in ``frame_z``.
        frame_x: ``[H', W', 3]`` uint8 search frame (may be ``frame_z``).
        box_x: ``[4]`` target in ``frame_x``, or ``None`` for a negative pair.
        rng: Random source.
        cfg: Crop, effect and extra settings.
        center_x: Search-crop centre of a negative pair (see ``crop_pair``).

    Returns:
        As ``crop_pair``.
    """
    if cfg.aspect_jitter > 0:
        a = log_uniform(rng, 1.0 / (1.0 + cfg.aspect_jitter), 1.0 + cfg.aspect_jitter)
        frame_x = cv2.resize(frame_x, None, fx=a, fy=1.0, interpolation=cv2.INTER_LINEAR)
        if box_x is not None:
            box_x = np.asarray(box_x, np.float64) * (a, 1.0, a, 1.0)
        if center_x is not None:
            center_x = np.asarray(center_x, np.float64) * (a, 1.0)
    pair = crop_pair(frame_z, box_z, frame_x, box_x, rng, cfg, center_x=center_x)
    if cfg.flip_prob > 0 and rng.random() < cfg.flip_prob:
        pair["exemplar"] = np.ascontiguousarray(pair["exemplar"][:, ::-1])
        pair["search"] = np.ascontiguousarray(pair["search"][:, ::-1])
        if not pair["negative"]:  # a negative's box stays wholly outside the crop, where negative_box put it
            box = pair["box"].copy()
            box[0] = cfg.search_size - box[0] - box[2]
            pair["box"] = box
    return pair


class TrackingPairs(Dataset):
    """Exemplar/search pairs from the tracks of a real dataset.

    Args:
        layout: A sequence reader's name in :data:`~siamtrack.data.registry.READERS`: ``got10k``,
            ``otb``, ``vot``, ``vid``, ``lasot`` (see :mod:`siamtrack.data.readers`) or any registered one.
        root: Dataset folder.
        split: One of the reader's splits: ``train`` or ``val`` (GOT-10k, VID); ``train`` or ``test`` (LaSOT);
            ignored by a reader without splits. Reader options that are :class:`RealPairConfig` fields
            (GOT-10k: ``min_cover``) come from this sampler's options.
        seed: Stream seed; item ``i`` is a pure function of ``(seed, i)`` and the dataset.
        length: Items per epoch.
        sequences: Already-read tracks instead of ``layout``/``root`` (tests, custom readers).
        name: Label for the start-up summary.
        verbose: Log the start-up summary (what was read and skipped).
        **options: :class:`RealPairConfig` fields.

    Items are the synthetic generator's dicts: ``exemplar``, ``search``,
    ``box`` and ``negative``. Tracks are drawn uniformly (as pysot does), then
    an exemplar frame among the track's usable frames, then a search frame
    among the usable frames within ``frame_range`` of it.

    Raises:
        ValueError: if no track has two usable frames.
        TypeError: on an unknown option, naming it.
    """

    keyword_options = REAL_OPTIONS

    def __init__(self, layout: str | None = None, root: str | None = None, split: str = "train", seed: int = 0,
                 length: int = 100_000, sequences: list[Sequence] | None = None, name: str | None = None,
                 verbose: bool = True, **options: Any):
        options, ignored = split_options(options)
        self.config = normalise_options(RealPairConfig, None, options, "real data")
        cfg = self.config
        report = LoadReport()
        if sequences is None:
            reader = reader_of(layout, "sequences", training=True)
            sequences = reader(root, split=split, report=report, **{k: getattr(cfg, k) for k in reader.options
                                                                   if hasattr(cfg, k)})
        else:
            report.sequences, report.frames = len(sequences), sum(len(s) for s in sequences)
            report.absent = sum(int(np.isnan(s.boxes[:, 0]).sum()) for s in sequences)
        splits = READERS[layout].splits if layout in READERS else ()
        self.name = name or (f"{layout}:{root}" + (f" ({split})" if splits else ""))
        self.seed, self.length = int(seed), int(length)
        self.tracks: list[Sequence] = []
        self.usable: list[np.ndarray] = []  # per track: indices of usable frames, ascending
        counts = dict(too_small=0, too_large=0, extreme_aspect=0, dropped_tracks=0)
        for seq in sequences:
            keep, track_counts = filter_boxes(seq.boxes, cfg)
            for key, n in track_counts.items():
                counts[key] += n
            ok = np.flatnonzero(keep)
            if len(ok) < 2:
                counts["dropped_tracks"] += 1
                continue
            self.tracks.append(seq)
            self.usable.append(ok)
        usable = sum(len(u) for u in self.usable)
        hidden = f" ({report.hidden} of them occluded or out of view)" if report.hidden else ""
        self.summary = (f"{self.name}: {report.sequences} tracks, {report.frames} frames; using {len(self.tracks)} "
                        f"tracks, {usable} frames; skipped frames: {report.absent} absent{hidden}, "
                        f"{report.low_cover} low cover, {_filter_text(counts, cfg)}; {counts['dropped_tracks']} "
                        "tracks with < 2 usable frames dropped")
        self.skipped = {"absent": report.absent, "hidden": report.hidden, "low_cover": report.low_cover, **counts}
        if ignored:
            report.notes.append(f"synthetic-only option(s) {ignored} ignored")
        if verbose:
            report.log(log, self.summary)
        if not self.tracks:
            raise ValueError(f"{self.name}: no track has two usable frames (see the counts above)")

    def __len__(self) -> int:
        return self.length

    def sample_frames(self, rng: np.random.Generator) -> tuple[int, int, int]:
        """Draw ``(track, exemplar frame, search frame)`` within ``frame_range`` among usable frames."""
        t = int(rng.integers(len(self.tracks)))
        ok = self.usable[t]
        i = int(rng.integers(len(ok)))
        fz = int(ok[i])
        lo = np.searchsorted(ok, fz - self.config.frame_range, side="left")
        hi = np.searchsorted(ok, fz + self.config.frame_range, side="right")
        fx = int(ok[rng.integers(lo, hi)])
        return t, fz, fx

    def pair(self, index: int) -> dict[str, Any]:
        """Pair ``index`` as uint8 crops (see :func:`~siamtrack.data.augment.crop_pair`)."""
        rng = np.random.default_rng([self.seed, index, _STREAM])
        t, fz, fx = self.sample_frames(rng)
        track = self.tracks[t]
        frame_z, box_z = track.frame(fz), track.boxes[fz]
        if rng.random() < self.config.negative_prob and len(self.tracks) > 1:
            # Another track's frame: the target is not in the search crop.
            other = (t + 1 + int(rng.integers(len(self.tracks) - 1))) % len(self.tracks)
            ok = self.usable[other]
            f = int(ok[rng.integers(len(ok))])
            seq = self.tracks[other]
            return augmented_pair(frame_z, box_z, seq.frame(f), None, rng, self.config,
                                  center_x=seq.boxes[f, :2] + seq.boxes[f, 2:] / 2)
        return augmented_pair(frame_z, box_z, track.frame(fx), track.boxes[fx], rng, self.config)

    def __getitem__(self, index: int) -> dict[str, torch.Tensor]:
        if not 0 <= index < self.length:
            raise IndexError(f"index {index} out of range for {self.length} pairs")
        return pair_to_item(self.pair(int(index)), f"{self.name} pair {index}")


class StillPairs(Dataset):
    """Exemplar/search pairs from annotated still images (COCO instances), one object per item.

    Exemplar and search are two augmentations of the same image, as DaSiamRPN
    and SiamRPN++ train on COCO and ImageNet DET: the :func:`augmented_pair`
    path with the same frame for both, the search crop with a larger shift and
    stretch, a width stretch (``aspect_jitter``), an optional mirror of the pair
    and the appearance effects drawn separately for each crop. All of them are
    axis-aligned, so the box in the search crop is exact.

    Args:
        root: Image folder (COCO ``file_name`` is relative to it).
        annotations: COCO instances JSON file.
        source: An image reader's name in :data:`~siamtrack.data.registry.READERS` (``coco``);
            ``annotations`` is passed to it when given.
        seed: Stream seed; item ``i`` is a pure function of ``(seed, i)`` and the dataset.
        length: Items per epoch.
        images: Already-read boxes instead of ``root``/``annotations`` (tests, custom readers).
        name: Label for the start-up summary.
        verbose: Log the start-up summary (what was kept and skipped).
        **options: :class:`RealPairConfig` fields, on top of :data:`STILL_DEFAULTS`
            (``frame_range`` and ``min_cover`` have no effect on still images).

    Items are the synthetic generator's dicts (``exemplar``, ``search``, ``box``,
    ``negative``). The object is drawn uniformly among the boxes kept; a
    negative pair (``negative_prob``) takes its search crop from another image,
    centred on one of that image's boxes, with the box outside the crop.

    Raises:
        ValueError: if ``root`` or ``annotations`` is unset, or no box is usable.
        TypeError: on an unknown option, naming it.
    """

    keyword_options = REAL_OPTIONS

    def __init__(self, root: str | None = None, annotations: str | None = None, seed: int = 0,
                 length: int = 100_000, images: AnnotatedImages | None = None, name: str | None = None,
                 verbose: bool = True, source: str = "coco", **options: Any):
        options, ignored = split_options(options)
        self.config = normalise_options(RealPairConfig, STILL_DEFAULTS, options, "still-image data")
        cfg = self.config
        report = LoadReport()
        if images is None:
            reader = reader_of(source, "images", training=True)
            images = reader(root, report=report, **({"annotations": annotations} if annotations else {}))
        else:
            report.sequences, report.frames = len(images), len(images.image_paths)
        self.images = images
        self.name = name or (f"{source}:{root} ({images.name})" if root else images.name)
        self.seed, self.length = int(seed), int(length)
        keep, counts = filter_boxes(images.boxes, cfg)
        self.objects = np.flatnonzero(keep)  # usable box indices
        # The same boxes grouped by image, for negatives: image_list[j]'s boxes are by_image[starts[j]:starts[j+1]].
        self.by_image = self.objects[np.argsort(images.image_index[self.objects], kind="stable")]
        self.image_list, first = np.unique(images.image_index[self.by_image], return_index=True)
        self.starts = np.append(first, len(self.by_image))
        self.summary = (f"{self.name}: {report.frames} images, {report.sequences} boxes; using {len(self.objects)} "
                        f"boxes in {len(self.image_list)} images; skipped boxes: {report.crowd} crowd, "
                        f"{report.absent} empty, {_filter_text(counts, cfg)}")
        self.skipped = {"crowd": report.crowd, "empty": report.absent, **counts}
        if ignored:
            report.notes.append(f"synthetic-only option(s) {ignored} ignored")
        if verbose:
            report.log(log, self.summary)
        if not len(self.objects):
            raise ValueError(f"{self.name}: no usable box (see the counts above)")

    def __len__(self) -> int:
        return self.length

    def sample_object(self, rng: np.random.Generator) -> int:
        """Draw a usable box (an index into ``images.boxes``)."""
        return int(self.objects[rng.integers(len(self.objects))])

    def pair(self, index: int) -> dict[str, Any]:
        """Pair ``index`` as uint8 crops (see :func:`augmented_pair`)."""
        rng = np.random.default_rng([self.seed, index, _STILL_STREAM])
        k = self.sample_object(rng)
        image = int(self.images.image_index[k])
        frame, box = self.images.frame(image), self.images.boxes[k]
        if rng.random() < self.config.negative_prob and len(self.image_list) > 1:
            # A box of another image: the object is not in the search crop.
            j = int(np.searchsorted(self.image_list, image))
            other = (j + 1 + int(rng.integers(len(self.image_list) - 1))) % len(self.image_list)
            b = self.images.boxes[self.by_image[rng.integers(self.starts[other], self.starts[other + 1])]]
            return augmented_pair(frame, box, self.images.frame(int(self.image_list[other])), None, rng, self.config,
                                  center_x=b[:2] + b[2:] / 2)
        return augmented_pair(frame, box, frame, box, rng, self.config)

    def __getitem__(self, index: int) -> dict[str, torch.Tensor]:
        if not 0 <= index < self.length:
            raise IndexError(f"index {index} out of range for {self.length} pairs")
        return pair_to_item(self.pair(int(index)), f"{self.name} pair {index}")


class MixedPairs(Dataset):
    """A weighted mixture of pair datasets (``data=mix``).

    Args:
        sources: Name → ``{weight, dataset}``; ``dataset`` is a ``Dataset`` or
            a Hydra node with ``_target_`` (instantiated here, only when its
            weight is positive and, if it has a ``root`` key, the root is set;
            a source left out is named in a logged line).
        seed: Item ``i`` draws its source from ``(seed, i)``, then an index
            into that source from the same stream.
        length: Items per epoch.
        verbose: Log which sources are used and left out.
        readers: Reader name → ``{weight (1), root, split, annotations, <pair option>: ...}``: more
            sources, after ``sources``, each any registered reader (``data=mix
            +data.sources.<name>.root=DIR``): :class:`TrackingPairs` for a sequence reader,
            :class:`StillPairs` for an image reader (:func:`reader_source`).
        reader_pairs: What every reader source starts from (``configs/data/mix.yaml``: the seed, crop
            sizes, context and frame range of ``data``); its own keys win.
        **shared: Pair options (synthetic or real) merged into every source node
            not yet instantiated, e.g. an experiment's ``frame_size`` or ``search_size``.

    Raises:
        ValueError: if no source remains, a weight is negative, or a reader is unknown (listing the
            registered ones) or already one of ``sources``.
        TypeError: on an unknown key or shared option, naming it.
    """

    keyword_options = REAL_OPTIONS

    def __init__(self, sources: Mapping[str, Any], seed: int = 0, length: int = 100_000, verbose: bool = True,
                 readers: Mapping[str, Any] | None = None, reader_pairs: Mapping[str, Any] | None = None,
                 **shared: Any):
        from hydra.utils import instantiate
        from omegaconf import DictConfig, OmegaConf

        unknown = set(shared) - self.keyword_options
        if unknown:
            raise TypeError(f"unknown mix option(s) {sorted(unknown)}; valid: sources, seed, length, verbose and "
                            f"the pair options {sorted(self.keyword_options)}")
        def plain(node: Any) -> Any:
            return OmegaConf.to_container(node, resolve=True) if isinstance(node, DictConfig) else node

        sources = dict(plain(sources))
        for name, spec in (plain(readers) or {}).items():
            if name in sources:
                raise ValueError(f"mix: data.sources.{name}: {name!r} is a source of this mix already "
                                 f"(data.train.sources.{name}); set its root there")
            sources[name] = reader_source(name, plain(spec) or {}, plain(reader_pairs) or {})

        self.names: list[str] = []
        self.datasets: list[Dataset] = []
        weights = []
        for name, spec in sources.items():
            unknown = set(spec) - {"weight", "dataset"}
            if unknown:
                raise TypeError(f"mix source {name!r}: unknown key(s) {sorted(unknown)}; valid: ['dataset', 'weight']")
            weight, ds = float(spec.get("weight", 1.0)), spec["dataset"]
            if weight < 0:
                raise ValueError(f"mix source {name!r}: negative weight {weight}")
            if weight == 0:
                if verbose:
                    log.info(f"mix: source {name!r} has weight 0, left out")
                continue
            if isinstance(ds, Mapping) and "_target_" in ds:
                if "root" in ds and not ds["root"]:
                    if verbose:
                        log.info(f"mix: source {name!r} has no root set, left out")
                    continue
                ds = instantiate({**ds, **shared})
            self.names.append(name)
            self.datasets.append(ds)
            weights.append(weight)
        if not self.datasets:
            raise ValueError("mix: no source left (all weights 0 or roots unset)")
        self.weights = np.asarray(weights) / sum(weights)
        self.seed, self.length = int(seed), int(length)
        if verbose:
            log.info("mix: " + ", ".join(f"{n} {w:.0%}" for n, w in zip(self.names, self.weights)))

    @property
    def wants_progress(self) -> bool:
        """Whether a source has a curriculum: the trainer then passes ``(index, progress)``, forwarded to it."""
        return any(getattr(ds, "wants_progress", False) for ds in self.datasets)

    def __len__(self) -> int:
        return self.length

    def source_of(self, index: int) -> tuple[int, int]:
        """``(source number, index within it)`` of item ``index``."""
        rng = np.random.default_rng([self.seed, index, _MIX_STREAM])
        k = int(rng.choice(len(self.datasets), p=self.weights))
        return k, int(rng.integers(len(self.datasets[k])))

    def __getitem__(self, key: int | tuple[int, float]) -> dict[str, torch.Tensor]:
        """Pair ``key``: an index, or ``(index, progress)`` (the progress goes to sources with a curriculum)."""
        index, progress = key if isinstance(key, tuple) else (key, None)
        if not 0 <= index < self.length:
            raise IndexError(f"index {index} out of range for {self.length} pairs")
        k, j = self.source_of(int(index))
        source = self.datasets[k]
        item = source[(j, progress)] if progress is not None and getattr(source, "wants_progress", False) else source[j]
        item.setdefault("negative", torch.tensor(False))
        return item


def reader_source(name: str, spec: Mapping[str, Any], defaults: Mapping[str, Any]) -> dict[str, Any]:
    """A mix source ``{weight, dataset}`` reading dataset ``name`` (any registered reader) as ``spec`` says.

    Args:
        name: A name in :data:`~siamtrack.data.registry.READERS`.
        spec: ``{weight (default 1), root, split, annotations, <pair option>: ...}`` (``data.sources.<name>``).
        defaults: Pair settings the dataset node starts from (``reader_pairs``).

    Returns:
        The source, its dataset a :class:`TrackingPairs` (sequence reader) or :class:`StillPairs`
        (image reader) node, built by :class:`MixedPairs` like the sources of ``configs/data/mix.yaml``.

    Raises:
        ValueError: for an unknown reader (listing the registered ones) or an evaluation-only one.
    """
    reader = reader_of(name, READERS[name].kind, training=True)
    options = dict(spec)
    weight = options.pop("weight", 1.0)
    target, key = ("TrackingPairs", "layout") if reader.kind == "sequences" else ("StillPairs", "source")
    dataset = {"_target_": f"{__name__}.{target}", key: name, "root": None, **defaults, **options}
    if reader.root == "none":
        dataset.pop("root")  # generated data: nothing to leave it out for
    return {"weight": weight, "dataset": dataset}


__all__ = ["RealPairConfig", "STILL_DEFAULTS", "TrackingPairs", "StillPairs", "MixedPairs", "augmented_pair",
           "filter_boxes", "reader_source"]
