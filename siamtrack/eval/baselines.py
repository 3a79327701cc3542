"""Reference trackers that need no model: the floor every learned tracker must beat.

All follow the tracker protocol of :mod:`siamtrack.runtime`:
``init(frame, box)`` then ``update(frame) -> (box, score)``.

* ``static``: stays at the initial box (the floor);
* ``ncc``: normalised cross-correlation template matching (``cv2.matchTemplate``);
* ``kernel_hog``: a kernelised correlation filter on HOG features with a scale
  pyramid (:class:`siamtrack.runtime.classical.KernelHOGTracker`);
* ``feature_fusion``: HSV segmentation + Hu-moment shape, hue-value histogram
  and Kalman motion features with a tracking state machine
  (:class:`siamtrack.runtime.classical.FeatureFusionDetector`; score 0 = no target);
* OpenCV's built-in trackers that need no downloaded model (MIL, and KCF /
  CSRT / MOSSE / Boosting / MedianFlow / TLD where the installed OpenCV build
  has them, e.g. ``opencv-contrib``): names ``mil``, ``kcf``, ``csrt`` ...;
  :func:`available_opencv_trackers` tells which ones this build offers.
  DaSiamRPN, Vit and GOTURN are left out on purpose: they need model files
  that would have to be downloaded;
* ``nanotrack``: OpenCV's ``TrackerNano`` (NanoTrack v2, trained on real video:
  GOT-10k, LaSOT, COCO, ...) with its two ONNX files from a folder the caller
  names (``siamtrack-eval nanotrack_dir=<folder>``; siamtrack ships and downloads
  neither). A peer to measure against, never a training signal.

Each registers itself where it is defined (:func:`register_baseline`: a decorator,
or a module-level call for the classical trackers the runtime owns), with the
``siamtrack-eval`` settings that fill its arguments and, where it depends on the
OpenCV build, when it is available. A baseline of a plugin (``plugins=[mypkg]``)
registers the same way and is then ``siamtrack-eval baselines=[<name>]``.
"""

from __future__ import annotations

import ctypes
import ctypes.util
import functools
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, TypeVar

import cv2
import numpy as np

from siamtrack.geometry import box_center, validate_box
# Shared with the classical runtime trackers; the underscored names are kept for this module's callers.
from siamtrack.runtime.classical._image import patch as _patch
from siamtrack.runtime.classical._image import subpixel_offset as _subpixel_offset
from siamtrack.runtime.classical._image import to_gray as _to_gray
from siamtrack.runtime.classical.feature_fusion import FeatureFusionDetector
from siamtrack.runtime.classical.kernel_hog import KernelHOGTracker

__all__ = ["StaticTracker", "TemplateMatchingTracker", "OpenCVTracker", "NanoTrackTracker", "OPENCV_TRACKERS",
           "available_opencv_trackers", "available_baselines", "Baseline", "BASELINES", "baseline_settings",
           "make_baseline", "register_baseline"]

F = TypeVar("F", bound=Callable[..., object])


@dataclass(frozen=True)
class Baseline:
    """A registered baseline.

    Attributes:
        name: Its name in ``siamtrack-eval baselines=[...]``.
        factory: ``factory(**kwargs) -> tracker`` (``init(frame, box)``, ``update(frame) -> (box, score)``).
        settings: Factory keyword → the ``siamtrack-eval`` setting that fills it when set
            (``ncc``: ``search_factor`` ← ``ncc_search_factor``).
        available: Whether this install can build it (an OpenCV tracker of this build).
    """

    name: str
    factory: Callable[..., object]
    settings: Mapping[str, str] = field(default_factory=dict)
    available: Callable[[], bool] = field(default=lambda: True, compare=False)


#: Every registered baseline by name (:func:`register_baseline`), in registration order.
_REGISTERED: dict[str, Baseline] = {}
#: Name → factory of every registered baseline (OpenCV ones whether or not this build has them;
#: :func:`available_baselines` filters).
BASELINES: dict[str, Callable[..., object]] = {}


def register_baseline(name: str, factory: F | None = None, *, settings: Mapping[str, str] | None = None,
                      available: Callable[[], bool] | None = None) -> Any:
    """Make ``name`` a baseline of ``siamtrack-eval`` and :func:`make_baseline`.

    A decorator on the tracker class (``@register_baseline("ncc", settings={...})``), or a
    module-level call with ``factory``.

    Args:
        name: The baseline's name.
        factory: ``factory(**kwargs) -> tracker``; ``None``: return a decorator.
        settings: Factory keyword → ``siamtrack-eval`` setting (see :class:`Baseline`).
        available: ``() -> bool``: whether this install can build it (default: always).

    Returns:
        ``factory``, or the decorator (which returns the class unchanged).
    """
    def register(fn: F) -> F:
        entry = Baseline(name, fn, dict(settings or {}), available or (lambda: True))
        _REGISTERED[name] = entry
        BASELINES[name] = fn
        return fn

    return register if factory is None else register(factory)


@register_baseline("static")
class StaticTracker:
    """Stays at the initial box forever; the score is always 0 (it knows nothing)."""

    def __init__(self) -> None:
        self._box: np.ndarray | None = None

    def init(self, frame: np.ndarray, box) -> None:
        """Remember ``box``.

        Args:
            frame: ``[H, W, 3]`` uint8 BGR (only checked).
            box: ``(x, y, w, h)`` initial target box.
        """
        _to_gray(frame)
        self._box = validate_box(box, "init box")

    def update(self, frame: np.ndarray) -> tuple[np.ndarray, float]:
        """Return the initial box.

        Returns:
            ``([4] float64 xywh, score)``.
        """
        if self._box is None:
            raise RuntimeError("StaticTracker.update called before init")
        return self._box.copy(), 0.0


@register_baseline("ncc", settings={"search_factor": "ncc_search_factor"})
class TemplateMatchingTracker:
    """Normalised cross-correlation of the first-frame template, fixed size.

    Each frame, the initial grey template is matched (``TM_CCOEFF_NORMED``) in a
    window ``search_factor`` times the target size centred on the last position;
    the peak, refined to sub-pixel with a parabola, is the new centre. The box
    size never changes and the template is never updated.

    Args:
        search_factor: Search window side relative to the target side (> 1);
            the target can move at most ``(search_factor - 1) / 2`` target sizes
            per frame.
    """

    def __init__(self, search_factor: float = 2.0) -> None:
        if not search_factor > 1.0:
            raise ValueError(f"search_factor must be > 1, got {search_factor}")
        self.search_factor = float(search_factor)
        self._template: np.ndarray | None = None
        self._box: np.ndarray | None = None

    def init(self, frame: np.ndarray, box) -> None:
        """Cut the template out of ``frame``.

        Args:
            frame: ``[H, W, 3]`` uint8 BGR.
            box: ``(x, y, w, h)`` initial target box.
        """
        gray = _to_gray(frame)
        self._box = validate_box(box, "init box")
        tw, th = (max(1, int(round(s))) for s in self._box[2:])
        self._template = _patch(gray, box_center(self._box), tw, th)

    def update(self, frame: np.ndarray) -> tuple[np.ndarray, float]:
        """Locate the template near its last position.

        Args:
            frame: ``[H, W, 3]`` uint8 BGR.

        Returns:
            ``([4] float64 xywh, score)``; the score is the peak correlation in ``[-1, 1]``.
        """
        if self._template is None or self._box is None:
            raise RuntimeError("TemplateMatchingTracker.update called before init")
        gray = _to_gray(frame)
        th, tw = self._template.shape
        # At least one pixel of slack per side so the response has a neighbourhood to refine in.
        ww = max(tw + 2, int(round(self.search_factor * tw)))
        wh = max(th + 2, int(round(self.search_factor * th)))
        center = box_center(self._box)
        window = _patch(gray, center, ww, wh)
        response = cv2.matchTemplate(window, self._template, cv2.TM_CCOEFF_NORMED)
        # A flat window or template gives 0/0; treat it as "no match" rather than a peak.
        response = np.nan_to_num(response, nan=-1.0, posinf=-1.0, neginf=-1.0)
        py, px = np.unravel_index(int(np.argmax(response)), response.shape)
        score = float(response[py, px])
        dx = _subpixel_offset(*response[py, px - 1: px + 2]) if 0 < px < response.shape[1] - 1 else 0.0
        dy = _subpixel_offset(*response[py - 1: py + 2, px]) if 0 < py < response.shape[0] - 1 else 0.0
        # Window origin in the image is center − (ww, wh) / 2; the template's centre sits
        # (tw, th) / 2 past the match's top-left corner.
        new_center = center + np.array([px + dx + (tw - ww) / 2.0, py + dy + (th - wh) / 2.0])
        self._box = np.concatenate([new_center - self._box[2:] / 2.0, self._box[2:]])
        return self._box.copy(), score


#: OpenCV trackers that need no model file, by CLI name → OpenCV class name.
OPENCV_TRACKERS: dict[str, str] = {
    "mil": "TrackerMIL",
    "kcf": "TrackerKCF",
    "csrt": "TrackerCSRT",
    "mosse": "TrackerMOSSE",
    "boosting": "TrackerBoosting",
    "medianflow": "TrackerMedianFlow",
    "tld": "TrackerTLD",
}


def _opencv_factory(name: str) -> Callable[[], object] | None:
    """The ``cv2`` constructor of tracker ``name``, or ``None`` if this build lacks it.

    Looks in ``cv2`` (4.5.1+ main module, ``TrackerX_create`` or ``TrackerX.create``)
    and then ``cv2.legacy`` (contrib builds keep MOSSE, Boosting, MedianFlow, TLD there).
    """
    cls = OPENCV_TRACKERS[name]
    for module in (cv2, getattr(cv2, "legacy", None)):
        if module is None:
            continue
        create = getattr(module, f"{cls}_create", None)
        if create is None and hasattr(module, cls):
            create = getattr(getattr(module, cls), "create", None)
        if create is not None:
            return create
    return None


def _opencv_available(name: str) -> bool:
    """Whether this OpenCV build can construct tracker ``name`` of :data:`OPENCV_TRACKERS`."""
    create = _opencv_factory(name)
    if create is None:
        return False
    try:  # a constructor may exist but fail at run time (e.g. a stub); probe it once
        create()
    except cv2.error:
        return False
    return True


def available_opencv_trackers() -> list[str]:
    """Names from :data:`OPENCV_TRACKERS` that this OpenCV build can construct."""
    return [name for name in OPENCV_TRACKERS if _opencv_available(name)]


def _c_library_srand() -> Callable[[int], None] | None:
    """The C library's ``srand``, or ``None`` where it cannot be found (then only OpenCV's own RNG is seeded)."""
    name = ctypes.util.find_library("c") or ctypes.util.find_library("msvcrt")
    try:
        return ctypes.CDLL(name).srand if name else ctypes.CDLL(None).srand
    except (OSError, AttributeError, TypeError):
        return None


_SRAND = _c_library_srand()


def seed_opencv_random(seed: int) -> None:
    """Seed both random sources OpenCV's trackers draw from, so a baseline run is reproducible.

    MIL (and Boosting) draw their sample positions from the calling thread's
    ``cv::theRNG()`` and their Haar features from the C library's ``rand()``;
    unseeded, MIL's one-pass AUC on one 50-frame photo clip moves by up to 0.14
    from run to run in the same process (measured on the photo benchmark).
    """
    cv2.setRNGSeed(int(seed))
    if _SRAND is not None:
        _SRAND(int(seed) & 0xFFFFFFFF)


class OpenCVTracker:
    """An OpenCV built-in tracker behind the siamtrack protocol.

    OpenCV trackers work on integer ``cv::Rect`` boxes: the initial box is
    rounded to whole pixels (which, with siamtrack's "pixel ``i`` covers
    ``[i, i + 1)``" convention, is the same rectangle up to rounding), and
    they give no confidence, so the score is 1 while OpenCV reports success
    and 0 when it reports a loss -- in which case the last box is kept.

    Every ``init`` seeds OpenCV's random sources with ``seed``
    (:func:`seed_opencv_random`), so the same frames give the same boxes in
    any process; a different ``seed`` is another draw of the same tracker.

    Args:
        name: A key of :data:`OPENCV_TRACKERS` available in this build.
        seed: Seed of OpenCV's random sources at every ``init``.

    Raises:
        ValueError: if the tracker is unknown or not in this OpenCV build.
    """

    def __init__(self, name: str = "mil", seed: int = 0) -> None:
        if name not in OPENCV_TRACKERS:
            raise ValueError(f"unknown OpenCV tracker {name!r}; known: {sorted(OPENCV_TRACKERS)}")
        self._create = _opencv_factory(name)
        if self._create is None:
            raise ValueError(f"OpenCV {cv2.__version__} has no {OPENCV_TRACKERS[name]} (needs opencv-contrib?); "
                             f"available here: {available_opencv_trackers()}")
        self.name = name
        self.seed = int(seed)
        self._tracker = None
        self._box: np.ndarray | None = None

    def init(self, frame: np.ndarray, box) -> None:
        """Start a new OpenCV tracker on ``frame`` (``[H, W, 3]`` uint8 BGR) at ``box`` ``(x, y, w, h)``."""
        _to_gray(frame)  # same input checks as the other baselines
        self._box = validate_box(box, "init box")
        x, y = int(round(self._box[0])), int(round(self._box[1]))
        w, h = max(1, int(round(self._box[2]))), max(1, int(round(self._box[3])))
        # MIL samples its positives at shifted copies of the box that lie inside the frame: a box as tall
        # or as wide as the frame (a close-up cut by both edges, real footage) leaves none and init asserts.
        w, h = min(w, frame.shape[1] - 1), min(h, frame.shape[0] - 1)
        seed_opencv_random(self.seed)  # before construction: MIL copies the RNG state when it is built
        self._tracker = self._create()  # a fresh object: OpenCV trackers cannot be re-initialised reliably
        self._tracker.init(np.ascontiguousarray(frame), (x, y, w, h))

    def update(self, frame: np.ndarray) -> tuple[np.ndarray, float]:
        """Track into ``frame``.

        Returns:
            ``([4] float64 xywh, score)`` with score 1.0 (found) or 0.0 (lost; last box kept).
        """
        if self._tracker is None or self._box is None:
            raise RuntimeError("OpenCVTracker.update called before init")
        _to_gray(frame)
        ok, rect = self._tracker.update(np.ascontiguousarray(frame))
        if ok and rect[2] > 0 and rect[3] > 0:
            self._box = np.asarray(rect, dtype=np.float64)
            return self._box.copy(), 1.0
        return self._box.copy(), 0.0


@register_baseline("nanotrack", settings={"model_dir": "nanotrack_dir"},
                   available=lambda: hasattr(cv2, "TrackerNano_create"))
class NanoTrackTracker(OpenCVTracker):
    """OpenCV's ``TrackerNano`` (NanoTrack v2) behind the siamtrack protocol.

    Boxes are rounded as for :class:`OpenCVTracker`; the score is NanoTrack's own
    tracking score (``getTrackingScore``), 0 when OpenCV reports a loss (the last
    box is kept then).

    Args:
        model_dir: Folder holding ``backbone.onnx`` and ``head.onnx`` (NanoTrack v2's
            ``nanotrack_backbone_sim.onnx`` and ``nanotrack_head_sim.onnx``, renamed).
        seed: Seed of OpenCV's random sources at every ``init`` (NanoTrack draws none; kept for symmetry).

    Raises:
        ValueError: if ``model_dir`` is unset or lacks a file (naming the option and the file), or this
            OpenCV build has no ``TrackerNano``.
    """

    #: The model files ``model_dir`` must hold: TrackerNano parameter -> file name.
    FILES = {"backbone": "backbone.onnx", "neckhead": "head.onnx"}

    def __init__(self, model_dir: str | Path | None = None, seed: int = 0) -> None:
        if not model_dir:
            raise ValueError("baseline nanotrack needs NanoTrack v2's ONNX files: give nanotrack_dir=<folder holding "
                             "backbone.onnx and head.onnx> (siamtrack-eval option nanotrack_dir)")
        folder = Path(model_dir).expanduser()
        missing = [name for name in self.FILES.values() if not (folder / name).is_file()]
        if missing:
            raise ValueError(f"nanotrack_dir={folder}: no {', '.join(missing)} there (the folder must hold "
                             f"NanoTrack v2's {' and '.join(self.FILES.values())})")
        if not hasattr(cv2, "TrackerNano_create"):
            raise ValueError(f"OpenCV {cv2.__version__} has no TrackerNano (it needs OpenCV >= 4.7)")
        params = cv2.TrackerNano_Params()
        for key, name in self.FILES.items():
            setattr(params, key, str(folder / name))
        self._create = functools.partial(cv2.TrackerNano_create, params)
        self.name, self.seed = "nanotrack", int(seed)
        self.model_dir = folder
        self._tracker = None
        self._box = None

    def update(self, frame: np.ndarray) -> tuple[np.ndarray, float]:
        """Track into ``frame``.

        Returns:
            ``([4] float64 xywh, score)``: NanoTrack's score, or 0.0 when lost (last box kept).
        """
        box, found = super().update(frame)
        return box, float(self._tracker.getTrackingScore()) if found else 0.0


# The classical trackers live in the torch-free runtime (siamtrack.runtime.classical), which knows nothing of
# evaluation: they are registered here, as the OpenCV ones whose names depend on the build.
register_baseline("kernel_hog", KernelHOGTracker)
register_baseline("feature_fusion", FeatureFusionDetector)
for _name in OPENCV_TRACKERS:
    register_baseline(_name, functools.partial(OpenCVTracker, _name),
                      available=functools.partial(_opencv_available, _name))


def baseline_settings(name: str) -> Mapping[str, str]:
    """Factory keyword → ``siamtrack-eval`` setting for baseline ``name`` (see :class:`Baseline`).

    Raises:
        ValueError: for an unknown name (as :func:`make_baseline`).
    """
    _check_known(name)
    return _REGISTERED[name].settings


def available_baselines() -> list[str]:
    """Baseline names usable with this install: ours (``ncc``, ``static``, ``kernel_hog``, ...), the available
    model-free OpenCV ones, ``nanotrack`` where OpenCV has TrackerNano (it also needs its model folder), and
    those of loaded plugins, in registration order."""
    return [name for name, entry in _REGISTERED.items() if entry.available()]


def _check_known(name: str) -> None:
    if name not in _REGISTERED:
        raise ValueError(f"unknown baseline {name!r}; choose from {sorted(_REGISTERED)} "
                         f"(available in this install: {available_baselines()}; a new one: @register_baseline, "
                         "in a module of plugins=[...])")


def make_baseline(name: str, **kwargs) -> object:
    """Build a baseline tracker by name (``"ncc"``, ``"static"``, ``"mil"``, ...).

    Raises:
        ValueError: for an unknown name or an OpenCV tracker missing from this build.
    """
    _check_known(name)
    return _REGISTERED[name].factory(**kwargs)
