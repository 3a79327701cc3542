"""Training pairs from any folder of unlabelled photographs (``data=images``).

The pair program is the synthetic generator's (:func:`siamtrack.data.synthetic.render_frames`):
between the exemplar frame and the search frame the target moves, scales,
changes aspect, turns, tilts (mild perspective) and deforms, the camera
moves, look-alikes move around it, an occluder may cover it, and a share of
pairs are negatives; the crops then pass through the shared augmentation path
(illumination, blur, noise, JPEG, greyscale). Only the *looks* differ: the
target is a photo-textured object cut from one photo, composited onto a
window of another photo (or a procedural scene), with look-alikes and
occluders cut from photos too (:mod:`siamtrack.data.photo_appearance`). The
box is the exact tight box of the pasted object, so labels follow every
transform. No annotation is needed.

Item ``i`` is a pure function of ``(seed, i)`` and the folder's readable
photos (their sorted names and contents), in any DataLoader worker.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass, field
from typing import Any

from siamtrack.data.augment import Effect, normalise_options, option_names
from siamtrack.data.photo_appearance import PhotoSource
from siamtrack.data.photos import PhotoLibrary, split_of
from siamtrack.data.synthetic import PairConfig, SyntheticPairs, render_pair

log = logging.getLogger(__name__)

_STREAM = 0x1A6E5  # photo-pair streams, apart from the synthetic ones with the same seed


@dataclass(frozen=True)
class ImagePairConfig(PairConfig):
    """:class:`~siamtrack.data.synthetic.PairConfig` (same fields, same meaning) plus the photo options.

    Defaults are the synthetic generator's, except ``perspective`` (on here).
    ``simple_style_prob`` and ``bank_seed`` apply to the procedural backgrounds.

    Attributes:
        perspective: As in ``PairConfig``; on by default here.
        max_side: Longest side photos are kept at (downscaled once, at load).
        object_window: Range (log-uniform) of an object's photo window, its
            longest side as a share of the photo's shorter side.
        salient_prob: Chance that the target's outline is its window's salient region (else a random shape).
        copy_prob: Chance that a look-alike is a recoloured copy of the target (else another piece of its photo).
        procedural_background_prob: Chance of a procedural background instead of a window of another photo.
        background_zoom: Range (log-uniform) of frame pixels per photo pixel of a photo background.
        cache_photos: Decoded photos kept per process.
    """

    perspective: Effect = field(default_factory=lambda: Effect(0.3, 0.08))
    max_side: int = 640
    object_window: tuple[float, float] = (0.1, 1.0)
    salient_prob: float = 0.3
    copy_prob: float = 0.5
    procedural_background_prob: float = 0.2
    background_zoom: tuple[float, float] = (0.6, 1.6)
    cache_photos: int = 256



class ImagePairs(SyntheticPairs):
    """Map-style dataset of photo pairs (``data=images``); items as :class:`~siamtrack.data.synthetic.SyntheticPairs`.

    Args:
        root: A folder of photos (searched recursively: jpg/jpeg/png/bmp) or
            ``skimage:train`` / ``skimage:val`` (scikit-image's packaged
            photos, :data:`~siamtrack.data.photos.PHOTO_SPLITS`).
        seed: Stream seed; item ``i`` is a pure function of ``(seed, i)`` and the photos.
        length: Items per epoch.
        verbose: Log the start-up summary (photos used, files skipped).
        config: Options; keyword overrides (any :class:`ImagePairConfig`
            field) are applied on top.

    A file that does not decode is skipped and named in the start-up summary
    (see :mod:`siamtrack.data.photos`).

    Raises:
        ValueError: if ``root`` is unset or names the eval split, or the folder
            holds no readable photo (naming it).
        FileNotFoundError: if the folder is missing.
        TypeError: on an unknown option, naming it.
    """

    #: What ``**overrides`` takes (a subclass's options are its own, not SyntheticPairs').
    keyword_options = option_names(ImagePairConfig)

    def __init__(self, root: str | None = None, seed: int = 0, length: int = 100_000, verbose: bool = True,
                 config: ImagePairConfig | None = None, **overrides: Any):
        self.config = normalise_options(ImagePairConfig, config, overrides, "image data")
        if not root:
            raise ValueError("data=images needs a root: data.root=<folder of photos> or data.root=skimage:train")
        if split_of(str(root)) == "eval":
            raise ValueError("data.root=skimage:eval: the eval photos are held out for the photo benchmark "
                             "(siamtrack-eval benchmark=photos) and never trained on; use skimage:train")
        self.seed, self.length = int(seed), int(length)
        cfg = self.config
        self.library = PhotoLibrary(str(root), max_side=cfg.max_side, cache_size=cfg.cache_photos)
        self.source = PhotoSource(self.library, object_window=cfg.object_window, salient_prob=cfg.salient_prob,
                                  copy_prob=cfg.copy_prob, procedural_background_prob=cfg.procedural_background_prob,
                                  background_zoom=cfg.background_zoom, bank_seed=cfg.bank_seed,
                                  simple_style_prob=cfg.simple_style_prob, label="images")
        if verbose:
            log.info(f"images: {self.library.summary}")

    def render(self, index: int, cfg: PairConfig) -> dict:
        return render_pair(self.seed, index, cfg, self.source, _STREAM)


__all__ = ["ImagePairConfig", "ImagePairs"]
