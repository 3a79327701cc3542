"""Training pairs from real datasets, and a weighted mixture of pair sources.

:class:`TrackingPairs` samples two frames of one track within a frame range,
skipping frames where the target is absent, too small, too large or of
extreme aspect ratio, and crops them through the same path as the synthetic
generator (:func:`siamtrack.data.augment.crop_pair`). :class:`MixedPairs`
draws each item from one of several datasets with given weights
(``data=mix``). Both are pure functions of ``(seed, index)``.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field, fields
from typing import Any

import numpy as np
import torch
from torch.utils.data import Dataset

from siamtrack.data.augment import Effect, check_search_scale_from, crop_pair, normalise_options
from siamtrack.data.readers import LoadReport, load_dataset
from siamtrack.data.sequence import Sequence
from siamtrack.data.synthetic import PairConfig, pair_to_item

_STREAM = 0x7EA1  # real-data item streams, apart from the synthetic ones with the same seed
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

    def __post_init__(self) -> None:
        check_search_scale_from(self.search_scale_from)


#: Options of the synthetic generator that real-data pairs do not have.
SYNTHETIC_ONLY = frozenset(f.name for f in fields(PairConfig)) - frozenset(f.name for f in fields(RealPairConfig))


class TrackingPairs(Dataset):
    """Exemplar/search pairs from the tracks of a real dataset.

    Args:
        layout: ``got10k``, ``otb``, ``vot`` or ``vid`` (see :mod:`siamtrack.data.readers`).
        root: Dataset folder.
        split: ``train`` or ``val`` (GOT-10k, VID).
        seed: Stream seed; item ``i`` is a pure function of ``(seed, i)`` and the dataset.
        length: Items per epoch.
        sequences: Already-read tracks instead of ``layout``/``root`` (tests, custom readers).
        name: Label for the start-up summary.
        verbose: Print the start-up summary (what was read and skipped).
        **options: :class:`RealPairConfig` fields.

    Items are the synthetic generator's dicts: ``exemplar``, ``search``,
    ``box`` and ``negative``. Tracks are drawn uniformly (as pysot does), then
    an exemplar frame among the track's usable frames, then a search frame
    among the usable frames within ``frame_range`` of it.

    Raises:
        ValueError: if no track has two usable frames.
        TypeError: on an unknown option, naming it.
    """

    def __init__(self, layout: str | None = None, root: str | None = None, split: str = "train", seed: int = 0,
                 length: int = 100_000, sequences: list[Sequence] | None = None, name: str | None = None,
                 verbose: bool = True, **options: Any):
        # Options only the synthetic generator knows (an experiment written for synthetic data, such as
        # experiment=tiny's frame_size) are ignored with a note rather than refused, so experiments compose.
        ignored = sorted(set(options) & SYNTHETIC_ONLY)
        options = {k: v for k, v in options.items() if k not in ignored}
        self.config = normalise_options(RealPairConfig, None, options, "real data")
        cfg = self.config
        report = LoadReport()
        if sequences is None:
            sequences = load_dataset(layout, root, split, cfg.min_cover, report)
        else:
            report.sequences, report.frames = len(sequences), sum(len(s) for s in sequences)
            report.absent = sum(int(np.isnan(s.boxes[:, 0]).sum()) for s in sequences)
        self.name = name or (f"{layout}:{root}" + (f" ({split})" if layout in ("got10k", "vid") else ""))
        self.seed, self.length = int(seed), int(length)
        self.tracks: list[Sequence] = []
        self.usable: list[np.ndarray] = []  # per track: indices of usable frames, ascending
        counts = dict(too_small=0, too_large=0, extreme_aspect=0, dropped_tracks=0)
        for seq in sequences:
            boxes = seq.boxes
            present = ~np.isnan(boxes).any(1)
            w, h = np.where(present, boxes[:, 2], 1.0), np.where(present, boxes[:, 3], 1.0)
            side = np.sqrt(w * h)
            small = present & (side < cfg.min_size)
            large = present & ~small & (side > cfg.max_size)
            odd = present & ~small & ~large & (np.maximum(w / h, h / w) > cfg.max_aspect)
            counts["too_small"] += int(small.sum())
            counts["too_large"] += int(large.sum())
            counts["extreme_aspect"] += int(odd.sum())
            ok = np.flatnonzero(present & ~small & ~large & ~odd)
            if len(ok) < 2:
                counts["dropped_tracks"] += 1
                continue
            self.tracks.append(seq)
            self.usable.append(ok)
        usable = sum(len(u) for u in self.usable)
        self.summary = (f"{self.name}: {report.sequences} tracks, {report.frames} frames; using {len(self.tracks)} "
                        f"tracks, {usable} frames; skipped frames: {report.absent} absent, {report.low_cover} "
                        f"low cover, {counts['too_small']} too small (<{cfg.min_size:g} px), {counts['too_large']} "
                        f"too large (>{cfg.max_size:g} px), {counts['extreme_aspect']} extreme aspect "
                        f"(>{cfg.max_aspect:g}); {counts['dropped_tracks']} tracks with < 2 usable frames dropped")
        self.skipped = {"absent": report.absent, "low_cover": report.low_cover, **counts}
        if ignored:
            report.notes.append(f"synthetic-only option(s) {ignored} ignored")
        if verbose:
            print(self.summary + "".join(f"\n  note: {n}" for n in report.notes), flush=True)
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
            return crop_pair(frame_z, box_z, seq.frame(f), None, rng, self.config,
                             center_x=seq.boxes[f, :2] + seq.boxes[f, 2:] / 2)
        return crop_pair(frame_z, box_z, track.frame(fx), track.boxes[fx], rng, self.config)

    def __getitem__(self, index: int) -> dict[str, torch.Tensor]:
        if not 0 <= index < self.length:
            raise IndexError(f"index {index} out of range for {self.length} pairs")
        return pair_to_item(self.pair(int(index)))


class MixedPairs(Dataset):
    """A weighted mixture of pair datasets (``data=mix``).

    Args:
        sources: Name → ``{weight, dataset}``; ``dataset`` is a ``Dataset`` or
            a Hydra node with ``_target_`` (instantiated here, only when its
            weight is positive and, if it has a ``root`` key, the root is set;
            a source left out is named in a printed line).
        seed: Item ``i`` draws its source from ``(seed, i)``, then an index
            into that source from the same stream.
        length: Items per epoch.
        verbose: Print which sources are used and left out.
        **shared: Pair options (synthetic or real) merged into every source node
            not yet instantiated, e.g. an experiment's ``frame_size`` or ``search_size``.

    Raises:
        ValueError: if no source remains, or a weight is negative.
        TypeError: on an unknown key or shared option, naming it.
    """

    def __init__(self, sources: Mapping[str, Any], seed: int = 0, length: int = 100_000, verbose: bool = True,
                 **shared: Any):
        from hydra.utils import instantiate
        from omegaconf import DictConfig, OmegaConf

        valid = {f.name for f in fields(PairConfig)} | {f.name for f in fields(RealPairConfig)}
        unknown = set(shared) - valid
        if unknown:
            raise TypeError(f"unknown mix option(s) {sorted(unknown)}; valid: sources, seed, length, verbose and "
                            f"the pair options {sorted(valid)}")
        if isinstance(sources, DictConfig):
            sources = OmegaConf.to_container(sources, resolve=True)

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
                    print(f"mix: source {name!r} has weight 0, left out")
                continue
            if isinstance(ds, Mapping) and "_target_" in ds:
                if "root" in ds and not ds["root"]:
                    if verbose:
                        print(f"mix: source {name!r} has no root set, left out")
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
            print("mix: " + ", ".join(f"{n} {w:.0%}" for n, w in zip(self.names, self.weights)), flush=True)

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


__all__ = ["RealPairConfig", "TrackingPairs", "MixedPairs"]
