"""SiamFC online tracking on a score map (Bertinetto et al. 2016), backend-agnostic.

Used for every bundle whose ``head.type`` is ``"score_map"`` (SiamFC,
SiamResNet22, the SN−DN ensemble, ALTO's generator …): the search graph
returns one response map per search crop and the tracker does the rest.

Per frame (:meth:`ScoreMapTracker.update`):

1. crop ``N = scale_num`` search patches of side ``s_x · f_i``,
   ``f_i = scale_step ** (i − (N − 1) / 2)``, around the previous centre and
   run them through the search graph in one batch;
2. upsample each ``[R, R]`` response to ``U = R · response_up`` (bicubic),
   multiply the non-central scales by ``scale_penalty`` and keep the scale
   with the highest peak;
3. normalise that map (``− min``, ``/ sum``), blend it with a sum-1 Hann
   window as ``(1 − wi) · resp + wi · window`` and take its argmax;
4. map the peak to a displacement:
   ``(peak − (U − 1) / 2) · total_stride / response_up`` search-crop pixels,
   times ``s_x · f / search_size`` image pixels. ``(U − 1) / 2`` is the
   geometric centre of the upsampled grid (135.5 for 17 · 16): cv2 maps the
   centre of response cell ``j`` to upsampled index ``(j + 0.5) · up − 0.5``;
5. damp the scale change: ``s ← s · ((1 − scale_lr) + scale_lr · f)``, clamp
   ``s`` to ``[min_scale, max_scale]`` (relative to the initial size) and the
   centre to the frame;
6. with ``tracker.template_rate = r > 0`` (optional, default 0 as
   published), blend the template outputs of the crop at the new box into the
   template: ``T ← (1 − r) · T + r · φ(z_t)``
   (:class:`~siamtrack.runtime.siamese.SiameseTracker`).

Departures, all deliberate: a map that is flat after step 2 (nothing to
normalise, e.g. a blank frame) leaves centre and size unchanged; an optional
``tracker.subpixel`` key (default ``False``, i.e. as published) refines the
integer argmax with a parabola, since with an even ``U`` an integer peak
cannot sit on the geometric centre (a centred symmetric peak ties at 135/136
and resolves a quarter crop pixel up-left).

Beyond ``init``/``update``, the tracker offers the optional steering methods
of :mod:`siamtrack.runtime.steering`: ``set_search_center`` (search elsewhere
next frame) and ``update_template`` (blend a new appearance into the
template), used by the multi-target controller. Those, the template and the
frame checks come from :class:`~siamtrack.runtime.siamese.SiameseTracker`.

Boxes are ``(x, y, w, h)`` in the continuous coordinates of
:mod:`siamtrack.geometry` (0-based, no +1).
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from typing import Any, ClassVar, Mapping

from siamtrack.geometry import context_sizes, crop_square
from siamtrack.runtime.backends import Backend
from siamtrack.runtime.bundle import BundleError, BundleMeta, check_output_shape, get_bool, get_float, get_int, get_str
from siamtrack.runtime.preprocess import mean_colour
from siamtrack.runtime.siamese import SiameseParams, SiameseTracker

__all__ = ["ScoreMapParams", "ScoreMapTracker", "hann_window", "peak_to_displacement", "find_peak"]

# Keeps the response normalisation finite when a map is flat (e.g. a blank frame).
_EPS = 1e-12


@dataclass(frozen=True)
class ScoreMapParams(SiameseParams):
    """Geometry and hyper-parameters of score-map tracking, read from a bundle.

    Attributes mirror ``meta["geometry"]``, ``meta["head"]`` and ``meta["tracker"]``.
    ``min_scale``/``max_scale`` default to 0.2/5 (relative to the initial box),
    ``template_rate`` (:class:`~siamtrack.runtime.siamese.SiameseParams`) to 0;
    ``subpixel`` (default ``False``, i.e. as published) refines the integer
    peak of the upsampled map with a 3-point parabola per axis.
    """

    response_output: str
    scale_num: int
    scale_step: float
    scale_penalty: float
    scale_lr: float
    window_influence: float
    response_up: int
    min_scale: float = 0.2
    max_scale: float = 5.0
    subpixel: bool = False

    TRACKER_KEYS: ClassVar[tuple[str, ...]] = SiameseParams.TRACKER_KEYS + (
        "scale_num", "scale_step", "scale_penalty", "scale_lr", "window_influence", "response_up", "min_scale",
        "max_scale", "subpixel")
    #: Upper bounds, so that a bundle.json cannot make a frame cost gigabytes: at most this many scales
    #: (published: 3 or 5), this upsampling (16) and an upsampled map of this side (17 · 16 = 272).
    MAX_SCALES: ClassVar[int] = 15
    MAX_RESPONSE_UP: ClassVar[int] = 64
    MAX_UPSAMPLED: ClassVar[int] = 2048

    @classmethod
    def from_meta(cls, meta: Mapping[str, Any], where: str = "bundle.json") -> "ScoreMapParams":
        """Read the parameters, strictly typed and range-checked (run once when a bundle is loaded or exported).

        Integers must be JSON integers, floats finite JSON numbers, ``subpixel``
        a JSON boolean; ``scale_num`` odd (the central scale is the unpenalised
        one) and at most :attr:`MAX_SCALES`, ``response_up`` at most
        :attr:`MAX_RESPONSE_UP` with ``R · response_up <= MAX_UPSAMPLED``,
        ``scale_penalty`` in ``(0, 1]``, ``window_influence`` and
        ``scale_lr`` in ``[0, 1]``, ``0 < min_scale <= 1 <= max_scale``, and
        the recorded response output ``[N, 1, R, R]`` for ``R = geometry.response_size``.

        Raises:
            BundleError: naming the key, for a missing key, a wrong type or an out-of-range value.
        """
        shared = cls._shared_fields(meta, where)
        params = cls(
            **shared,
            response_output=get_str(meta, "head.response_output", where),
            scale_num=get_int(meta, "tracker.scale_num", where, minimum=1, maximum=cls.MAX_SCALES),
            scale_step=get_float(meta, "tracker.scale_step", where, low=0.0, low_open=True),
            scale_penalty=get_float(meta, "tracker.scale_penalty", where, low=0.0, high=1.0, low_open=True),
            scale_lr=get_float(meta, "tracker.scale_lr", where, low=0.0, high=1.0),
            window_influence=get_float(meta, "tracker.window_influence", where, low=0.0, high=1.0),
            response_up=get_int(meta, "tracker.response_up", where, minimum=1, maximum=cls.MAX_RESPONSE_UP),
            min_scale=get_float(meta, "tracker.min_scale", where, low=0.0, high=1.0, low_open=True,
                                default=cls.min_scale),
            max_scale=get_float(meta, "tracker.max_scale", where, low=1.0, default=cls.max_scale),
            subpixel=get_bool(meta, "tracker.subpixel", where, default=cls.subpixel),
        )
        upsampled = params.response_size * params.response_up
        if upsampled > cls.MAX_UPSAMPLED:
            raise BundleError(f"{where}: tracker.response_up={params.response_up} with geometry.response_size="
                              f"{params.response_size} gives a {upsampled}x{upsampled} upsampled map; at most "
                              f"{cls.MAX_UPSAMPLED} is read (17x17 upsampled 16 times is published)")
        if params.scale_num % 2 == 0:
            raise BundleError(f"{where}: tracker.scale_num must be an odd integer >= 1 (a central, unpenalised "
                              f"scale), got {params.scale_num}")
        check_output_shape(meta, params.response_output, [1, params.response_size, params.response_size],
                            "geometry.response_size", where)
        return params


def hann_window(size: int) -> np.ndarray:
    """``[size, size]`` float32 outer product of ``np.hanning(size)``, normalised to sum 1."""
    h = np.hanning(size)
    window = np.outer(h, h)
    return (window / window.sum()).astype(np.float32)


def find_peak(score: np.ndarray, subpixel: bool = False) -> np.ndarray:
    """Location of the maximum of a 2-D map.

    Args:
        score: ``[U, U]`` map.
        subpixel: Refine each axis with the vertex of the parabola through the
            maximum and its two neighbours (skipped at the border).

    Returns:
        ``[2]`` float64 ``(row, col)``.
    """
    row, col = np.unravel_index(int(np.argmax(score)), score.shape)
    peak = np.array([row, col], dtype=np.float64)
    if subpixel:
        for axis, line in ((0, score[:, col]), (1, score[row, :])):
            i = int(peak[axis])
            if 0 < i < len(line) - 1:
                left, mid, right = (float(v) for v in line[i - 1:i + 2])
                curvature = left - 2.0 * mid + right
                if curvature < 0:  # a true local maximum; a flat top gives no information
                    peak[axis] += 0.5 * (left - right) / curvature
    return peak


def peak_to_displacement(peak_rc: np.ndarray, upsampled_size: int, total_stride: int,
                         response_up: int) -> np.ndarray:
    """Displacement of the target in search-crop pixels for a peak of the upsampled map.

    ``(peak − (U − 1) / 2) · total_stride / response_up``: the geometric centre
    of the ``U × U`` grid means no motion, and one response cell equals
    ``total_stride`` crop pixels.

    Args:
        peak_rc: ``[2]`` peak ``(row, col)`` on the upsampled map.
        upsampled_size: ``U = R · response_up``.
        total_stride: Network stride in crop pixels per response cell.
        response_up: Upsampling factor.

    Returns:
        ``[2]`` float64 ``(dx, dy)`` in search-crop pixels.
    """
    centre = (upsampled_size - 1) / 2.0
    d_rc = (np.asarray(peak_rc, dtype=np.float64) - centre) * total_stride / response_up
    return d_rc[::-1].copy()


class ScoreMapTracker(SiameseTracker):
    """SiamFC-style tracker for any backend whose search graph returns a score map (module docstring).

    Built as every :class:`~siamtrack.runtime.siamese.SiameseTracker`:
    ``ScoreMapTracker(backend, meta)``, ``meta`` a bundle's
    :class:`~siamtrack.runtime.bundle.BundleMeta` with ``head.type == "score_map"``.
    """

    params_type = ScoreMapParams
    params: ScoreMapParams

    def __init__(self, backend: Backend, meta: BundleMeta | Mapping[str, Any]) -> None:
        super().__init__(backend, meta)
        p = self.params
        n, s = p.scale_num, p.search_size
        self.scale_factors = p.scale_step ** (np.arange(n) - (n - 1) / 2.0)
        # Only the scale(s) with factor 1 escape the penalty (the central one for odd N).
        self._penalties = np.where(np.isclose(self.scale_factors, 1.0), 1.0,
                                   p.scale_penalty).astype(np.float32)[:, None, None]
        self.upsampled_size = p.response_size * p.response_up
        self.window = hann_window(self.upsampled_size)
        self._weighted_window = (p.window_influence * self.window).astype(np.float32)
        # Preallocated per-frame buffers: crops are written in place by cv2.warpAffine.
        self._crops = np.empty((n, s, s, 3), np.uint8)
        self._search = np.empty((n, 3, s, s), np.float32)
        self._upsampled = np.empty((n, self.upsampled_size, self.upsampled_size), np.float32)
        self._base_size = np.ones(2)
        self._base_s_x = 1.0
        self._scale = 1.0

    # ------------------------------------------------------------------ state
    @property
    def box(self) -> np.ndarray:
        """Current ``[4]`` float64 ``(x, y, w, h)``."""
        size = self._base_size * self._scale
        return np.concatenate([self._center - size / 2.0, size])

    @property
    def search_side(self) -> float:
        """Current search-crop side ``s_x`` in image pixels (central scale)."""
        return self._base_s_x * self._scale

    def _start(self, box: np.ndarray) -> None:
        p = self.params
        self._base_size = box[2:].copy()
        self._scale = 1.0
        _, self._base_s_x = context_sizes(box[2], box[3], p.context, p.exemplar_size, p.search_size)

    def _set_search_size(self, size: np.ndarray) -> None:
        # The tracker keeps its initial aspect ratio, so only the scale sqrt(w·h / (w0·h0)) is
        # taken, clamped to [min_scale, max_scale].
        scale = np.sqrt(size[0] * size[1] / float(np.prod(self._base_size)))
        self._scale = float(np.clip(scale, self.params.min_scale, self.params.max_scale))

    # ----------------------------------------------------------------- update
    def update(self, frame: np.ndarray) -> tuple[np.ndarray, float]:
        """Locate the target in the next frame.

        Args:
            frame: ``[H, W, 3]`` uint8 BGR (grey accepted).

        Returns:
            ``(box, score)``: ``[4]`` float64 ``(x, y, w, h)`` and the raw
            maximum of the chosen scale's response as the model produced it
            (before upsampling, scale penalty, normalisation and window). Its
            range is model-specific (SiamFC: an unbounded logit-like value), so
            compare scores within one bundle only; it drops when the target is
            lost or leaves the frame.

        Raises:
            RuntimeError: if called before :meth:`init`.
            ValueError: for a bad frame, or one of another size than init's (both named).
            FloatingPointError: if the backend returns a non-finite response.
        """
        frame = self._next_frame(frame)
        p = self.params
        sides = self.search_side * self.scale_factors
        self._crop_search(frame, sides)
        response = self._response(self.backend.search(self._search, self._template_outputs))
        best, score = self._pick_scale(response)
        score_map = self._upsampled[best]
        # A flat map (e.g. a blank frame) says nothing about position, size or appearance: keep all three.
        located = self._blend(score_map)
        if located:
            peak = find_peak(score_map, p.subpixel)
            shift = peak_to_displacement(peak, self.upsampled_size, p.total_stride, p.response_up)
            self._center += shift * sides[best] / p.search_size
            self._update_scale(self.scale_factors[best])
        self._clamp_center(frame)
        if located:
            self._follow_appearance(frame)
        return self.box, score

    def _crop_search(self, frame: np.ndarray, sides: np.ndarray) -> None:
        pad = mean_colour(frame)
        centre = (float(self._center[0]), float(self._center[1]))
        for i, side in enumerate(sides):
            crop_square(frame, centre, float(side), self.params.search_size, pad, out=self._crops[i])
            self.transform(self._crops[i], out=self._search[i])

    def _response(self, outputs: dict[str, np.ndarray]) -> np.ndarray:
        """The ``[N, R, R]`` float32 maps from the search outputs, shape-checked."""
        name = self.params.response_output
        if name not in outputs:
            raise BundleError(f"search outputs {sorted(outputs)} lack head.response_output {name!r}")
        response = np.asarray(outputs[name], dtype=np.float32)
        n, r = self.params.scale_num, self.params.response_size
        if response.shape != (n, 1, r, r):
            raise BundleError(f"search output {name!r} has shape {response.shape}, expected "
                              f"({n}, 1, {r}, {r}) from geometry.response_size and tracker.scale_num")
        if not np.all(np.isfinite(response)):
            raise FloatingPointError(f"backend returned a non-finite {name!r} map")
        return response[:, 0]

    def _pick_scale(self, response: np.ndarray) -> tuple[int, float]:
        """Upsample every scale into ``self._upsampled``, penalise, return the best one.

        Returns:
            ``(index of the best scale, raw max of its [R, R] response)``.
        """
        size = (self.upsampled_size, self.upsampled_size)
        for i in range(len(response)):
            cv2.resize(response[i], size, dst=self._upsampled[i], interpolation=cv2.INTER_CUBIC)
        self._upsampled *= self._penalties
        best = int(np.argmax(self._upsampled.reshape(len(response), -1).max(axis=1)))
        return best, float(response[best].max())

    def _blend(self, score: np.ndarray) -> bool:
        """Normalise ``score`` in place (− min, / sum) and add the weighted Hann window.

        Returns:
            ``False`` when the map is flat (nothing to normalise).
        """
        score -= score.min()
        total = float(score.sum())
        if total <= _EPS:
            return False
        score *= (1.0 - self.params.window_influence) / total
        score += self._weighted_window
        return True

    def _update_scale(self, factor: float) -> None:
        lr = self.params.scale_lr
        self._scale *= (1.0 - lr) + lr * float(factor)
        self._scale = float(np.clip(self._scale, self.params.min_scale, self.params.max_scale))

