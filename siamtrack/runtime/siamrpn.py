"""SiamRPN online tracking on an anchor-based head (Li et al. 2018; pysot's tracker), backend-agnostic.

Used for every bundle whose ``head.type`` is ``"rpn"``: the search graph
returns ``cls`` ``[N, 2k, R, R]`` and ``loc`` ``[N, 4k, R, R]``, and the
bundle's ``anchors.boxes`` lists the ``A = k · R²`` anchors as
``(cx, cy, w, h)`` relative to the search-crop centre, in the order of
``anchors.order``: row ``a · R² + y · R + x``, ``cls`` channel ``c · k + a``
(c = 0 background, 1 foreground), ``loc`` channel ``j · k + a`` (j over
dx, dy, dw, dh). So ``cls[0].reshape(2, A)`` and ``loc[0].reshape(4, A)``
line up with the anchor rows.

Per frame (:meth:`SiamRPNTracker.track`):

1. crop one search patch of side ``s_x`` (from the current size, as at
   init) around the previous centre; crop pixels per image pixel
   ``scale_z = S / s_x``;
2. foreground probability ``softmax(bg, fg)`` per anchor, and decoded boxes
   ``cx = ax + dx · aw``, ``cy = ay + dy · ah``, ``w = aw · e^dw``,
   ``h = ah · e^dh`` (eqs. 21–24; ``dw``, ``dh`` clamped to ``±ln(1000/16)``);
3. penalty ``exp(−k · (r_c · s_c − 1))`` with ``s_c = change(sz(w, h) / sz(w_t, h_t))``,
   ``r_c = change((w_t / h_t) / (w / h))``, ``change(r) = max(r, 1/r)``,
   ``sz(w, h) = sqrt((w + p)(h + p))``, ``p = context · (w + h)`` (0.5: pysot's
   ``(w + h) / 2``) and ``(w_t, h_t)`` the current size in crop pixels;
4. ``pscore = (1 − wi) · penalty · score + wi · window``, the window a Hann
   window over the ``R × R`` map (peak 1, pysot's) tiled over the ``k`` anchors;
5. best anchor ``i*``: centre moves by its offset / ``scale_z``; the size is
   blended with rate ``penalty[i*] · score[i*] · lr``; centre clamped to the
   frame, sides to ``[min_size, frame side]``.

Optionally the same call returns the ``top_k`` best boxes by raw foreground
probability after greedy NMS (``nms_iou``), for re-detection or alternatives.
The optional steering methods of :mod:`siamtrack.runtime.steering`
(``set_search_center``, ``update_template``, from
:class:`~siamtrack.runtime.siamese.SiameseTracker` like the template itself)
let the multi-target controller place the search and refresh the template.

Boxes are ``(x, y, w, h)`` in the continuous coordinates of
:mod:`siamtrack.geometry` (0-based, no +1).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any, ClassVar, Mapping

import numpy as np

from siamtrack.geometry import context_sizes, crop_square, iou_xywh
from siamtrack.runtime.backends import Backend
from siamtrack.runtime.bundle import BundleError, BundleMeta, check_output_shape, get_float, get_int, get_str, require
from siamtrack.runtime.preprocess import mean_colour
from siamtrack.runtime.siamese import SiameseParams, SiameseTracker

__all__ = ["RPNParams", "RPNResult", "SiamRPNTracker", "cosine_window", "decode_deltas", "fg_probability",
           "nms_xywh", "size_penalty"]

# Same bound as siamtrack.targets.anchors.DELTA_CLIP (tests check the two decoders agree):
# an untrained or confused head must not produce infinite boxes.
DELTA_CLIP = math.log(1000.0 / 16)


@dataclass(frozen=True)
class RPNParams(SiameseParams):
    """Geometry, anchors and hyper-parameters of SiamRPN tracking, read from a bundle.

    Attributes mirror ``meta["geometry"]``, ``meta["head"]``, ``meta["anchors"]``
    and ``meta["tracker"]``; ``anchors`` is ``anchors.boxes`` as a
    ``[k · R², 4]`` float64 array ``(cx, cy, w, h)``; ``min_size`` (10 px),
    ``top_k`` (0), ``nms_iou`` (0.5) and ``template_rate`` (0, see
    :class:`~siamtrack.runtime.siamese.SiameseParams`) are optional tracker keys.
    """

    cls_output: str
    loc_output: str
    num_anchors: int
    anchors: np.ndarray = field(compare=False, repr=False)
    penalty_k: float
    window_influence: float
    lr: float
    min_size: float = 10.0
    top_k: int = 0
    nms_iou: float = 0.5

    TRACKER_KEYS: ClassVar[tuple[str, ...]] = SiameseParams.TRACKER_KEYS + (
        "penalty_k", "window_influence", "lr", "min_size", "top_k", "nms_iou")

    @classmethod
    def from_meta(cls, meta: Mapping[str, Any], where: str = "bundle.json") -> "RPNParams":
        """Read the parameters, strictly typed and range-checked (run once when a bundle is loaded or exported).

        Integers must be JSON integers and floats finite JSON numbers;
        ``window_influence``, ``lr`` and ``nms_iou`` lie in ``[0, 1]``,
        ``penalty_k >= 0``, ``min_size > 0``, ``top_k >= 0``; the recorded
        ``cls``/``loc`` outputs are ``[N, 2k, R, R]`` / ``[N, 4k, R, R]``;
        ``anchors.boxes`` holds ``k · R²`` finite boxes of positive size.

        Raises:
            BundleError: naming the key, for a missing key, a wrong type or an out-of-range value.
        """
        shared = cls._shared_fields(meta, where)
        num_anchors = get_int(meta, "anchors.num_anchors", where, minimum=1)
        params = cls(
            **shared,
            cls_output=get_str(meta, "head.cls_output", where),
            loc_output=get_str(meta, "head.loc_output", where),
            num_anchors=num_anchors,
            anchors=_anchor_boxes(meta, num_anchors * shared["response_size"] ** 2, where),
            penalty_k=get_float(meta, "tracker.penalty_k", where, low=0.0),
            window_influence=get_float(meta, "tracker.window_influence", where, low=0.0, high=1.0),
            lr=get_float(meta, "tracker.lr", where, low=0.0, high=1.0),
            min_size=get_float(meta, "tracker.min_size", where, low=0.0, low_open=True, default=cls.min_size),
            top_k=get_int(meta, "tracker.top_k", where, minimum=0, default=cls.top_k),
            nms_iou=get_float(meta, "tracker.nms_iou", where, low=0.0, high=1.0, default=cls.nms_iou),
        )
        r, k = params.response_size, params.num_anchors
        check_output_shape(meta, params.cls_output, [2 * k, r, r], "anchors.num_anchors and geometry.response_size",
                           where)
        check_output_shape(meta, params.loc_output, [4 * k, r, r], "anchors.num_anchors and geometry.response_size",
                           where)
        return params


def _anchor_boxes(meta: Mapping[str, Any], count: int, where: str) -> np.ndarray:
    """``anchors.boxes`` as ``[count, 4]`` float64, finite with positive sizes (else BundleError)."""
    try:
        anchors = np.asarray(require(meta, "anchors.boxes", where), dtype=np.float64).reshape(count, 4)
    except ValueError as err:
        raise BundleError(f"{where}: anchors.boxes must hold num_anchors * response_size^2 = {count} boxes of "
                          f"4 numbers") from err
    if not np.all(np.isfinite(anchors)) or np.any(anchors[:, 2:] <= 0):
        raise BundleError(f"{where}: anchors.boxes must be finite with positive sizes")
    anchors.flags.writeable = False  # shared by every tracker built from one bundle
    return anchors


@dataclass
class RPNResult:
    """What one :meth:`SiamRPNTracker.track` call found.

    Attributes:
        box: ``[4]`` float64 ``(x, y, w, h)``, the tracked target.
        score: Foreground probability of the chosen anchor, in ``[0, 1]``.
        candidates: ``[K, 4]`` float64 image boxes ``(x, y, w, h)``, the
            ``top_k`` most confident decoded anchors after NMS (``K ≤ top_k``).
        candidate_scores: ``[K]`` their foreground probabilities, descending.
    """

    box: np.ndarray
    score: float
    candidates: np.ndarray
    candidate_scores: np.ndarray


def fg_probability(cls: np.ndarray) -> np.ndarray:
    """Foreground softmax probability per anchor.

    Args:
        cls: ``[2k, R, R]`` logits of one crop (channel ``c · k + a``).

    Returns:
        ``[k · R²]`` float64 in anchor row order.
    """
    logits = cls.reshape(2, -1).astype(np.float64)
    # softmax over two classes = sigmoid of the difference, written with tanh so it never overflows
    return 0.5 * (1.0 + np.tanh(0.5 * (logits[1] - logits[0])))


def decode_deltas(loc: np.ndarray, anchors: np.ndarray, clip: float = DELTA_CLIP) -> np.ndarray:
    """Decoded boxes of one crop (eqs. 21–24).

    Args:
        loc: ``[4k, R, R]`` regressions (channel ``j · k + a``).
        anchors: ``[A, 4]`` ``(cx, cy, w, h)``.
        clip: Bound on ``|dw|``, ``|dh|`` before ``exp``.

    Returns:
        ``[A, 4]`` float64 ``(cx, cy, w, h)`` in the anchors' frame.
    """
    d = loc.reshape(4, -1).astype(np.float64)
    out = np.empty((d.shape[1], 4))
    out[:, 0] = anchors[:, 0] + d[0] * anchors[:, 2]
    out[:, 1] = anchors[:, 1] + d[1] * anchors[:, 3]
    out[:, 2] = anchors[:, 2] * np.exp(np.clip(d[2], -clip, clip))
    out[:, 3] = anchors[:, 3] * np.exp(np.clip(d[3], -clip, clip))
    return out


def _change(r: np.ndarray) -> np.ndarray:
    return np.maximum(r, 1.0 / r)


def _sz(w, h, context: float):
    p = context * (w + h)
    return np.sqrt((w + p) * (h + p))


def size_penalty(boxes: np.ndarray, target_wh: np.ndarray, penalty_k: float, context: float = 0.5) -> np.ndarray:
    """SiamRPN's scale- and aspect-change penalty ``exp(−k · (r_c · s_c − 1))``.

    Args:
        boxes: ``[A, 4]`` ``(cx, cy, w, h)`` proposals, crop pixels.
        target_wh: ``[2]`` current target size in the same pixels.
        penalty_k: ``k``.
        context: ``p = context · (w + h)`` in ``sz``.

    Returns:
        ``[A]`` in ``(0, 1]``; 1 for a proposal of the current size and aspect.
    """
    w, h = boxes[:, 2], boxes[:, 3]
    s_c = _change(_sz(w, h, context) / _sz(target_wh[0], target_wh[1], context))
    r_c = _change((target_wh[0] / target_wh[1]) / (w / h))
    return np.exp(-(r_c * s_c - 1.0) * penalty_k)


def cosine_window(score_size: int, num_anchors: int) -> np.ndarray:
    """``[k · R²]`` Hann window over the ``R × R`` map (peak 1), tiled over anchors in row order."""
    h = np.hanning(score_size)
    return np.tile(np.outer(h, h).ravel(), num_anchors)


def nms_xywh(boxes: np.ndarray, scores: np.ndarray, iou_threshold: float, top_k: int) -> np.ndarray:
    """Greedy non-maximum suppression (as ``torchvision.ops.nms``: suppress IoU ``>`` threshold).

    Args:
        boxes: ``[A, 4]`` ``(x, y, w, h)``.
        scores: ``[A]``.
        iou_threshold: Overlap above which the lower-scored box is dropped.
        top_k: Stop after this many kept boxes.

    Returns:
        ``[K]`` int64 indices of the kept boxes, by descending score.
    """
    remaining = np.argsort(-scores, kind="stable")
    keep: list[int] = []
    while remaining.size and len(keep) < top_k:
        best, remaining = remaining[0], remaining[1:]
        keep.append(int(best))
        remaining = remaining[iou_xywh(boxes[best], boxes[remaining]) <= iou_threshold]
    return np.asarray(keep, dtype=np.int64)


class SiamRPNTracker(SiameseTracker):
    """SiamRPN tracker for any backend whose search graph returns ``cls`` and ``loc`` (module docstring).

    Built as every :class:`~siamtrack.runtime.siamese.SiameseTracker`:
    ``SiamRPNTracker(backend, meta)``, ``meta`` a bundle's
    :class:`~siamtrack.runtime.bundle.BundleMeta` with ``head.type == "rpn"``.
    """

    params_type = RPNParams
    params: RPNParams

    def __init__(self, backend: Backend, meta: BundleMeta | Mapping[str, Any]) -> None:
        super().__init__(backend, meta)
        p = self.params
        self.anchors = p.anchors
        self.window = cosine_window(p.response_size, p.num_anchors)
        s = p.search_size
        self._crop = np.empty((s, s, 3), np.uint8)
        self._search = np.empty((1, 3, s, s), np.float32)
        self._size = np.ones(2)

    @property
    def box(self) -> np.ndarray:
        """Current ``[4]`` float64 ``(x, y, w, h)``."""
        return np.concatenate([self._center - self._size / 2.0, self._size])

    def _start(self, box: np.ndarray) -> None:
        self._size = box[2:].copy()

    def _set_search_size(self, size: np.ndarray) -> None:
        # The size the size penalty compares proposals with; the search crop side follows from it as at init.
        self._size = size

    def update(self, frame: np.ndarray) -> tuple[np.ndarray, float]:
        """Locate the target in the next frame: ``([4] float64 (x, y, w, h), fg probability)``.

        See :meth:`track` (which also returns NMS candidates) for the errors raised.
        """
        result = self.track(frame, top_k=0)
        return result.box, result.score

    def track(self, frame: np.ndarray, top_k: int | None = None) -> RPNResult:
        """Locate the target and, optionally, the best alternative proposals.

        Args:
            frame: ``[H, W, 3]`` uint8 BGR (grey accepted).
            top_k: Candidates to return after NMS (``None``: the bundle's ``tracker.top_k``).

        Returns:
            An :class:`RPNResult`.

        Raises:
            RuntimeError: if called before :meth:`init`.
            ValueError: for a bad frame, or one of another size than init's (both named).
            BundleError: if the search outputs are missing or mis-shaped.
            FloatingPointError: if the backend returns non-finite values.
        """
        frame = self._next_frame(frame)
        p = self.params
        _, s_x = context_sizes(self._size[0], self._size[1], p.context, p.exemplar_size, p.search_size)
        scale_z = p.search_size / s_x  # crop pixels per image pixel
        crop_square(frame, (float(self._center[0]), float(self._center[1])), s_x, p.search_size,
                    mean_colour(frame), out=self._crop)
        self.transform(self._crop, out=self._search[0])
        cls, loc = self._outputs(self.backend.search(self._search, self._template_outputs))

        score = fg_probability(cls)
        boxes = decode_deltas(loc, self.anchors)  # crop pixels, relative to the crop centre
        penalty = size_penalty(boxes, self._size * scale_z, p.penalty_k, p.context)
        pscore = (1.0 - p.window_influence) * penalty * score + p.window_influence * self.window
        best = int(np.argmax(pscore))
        top_k = p.top_k if top_k is None else int(top_k)
        candidates, cand_scores = self._candidates(boxes, score, scale_z, top_k)

        rate = penalty[best] * score[best] * p.lr
        self._center = self._center + boxes[best, :2] / scale_z
        self._size = self._size * (1.0 - rate) + boxes[best, 2:] / scale_z * rate
        self._clamp_center(frame)
        height, width = frame.shape[:2]
        limit = np.array([width, height], dtype=np.float64)
        self._size = np.clip(self._size, np.minimum(p.min_size, limit), limit)
        self._follow_appearance(frame)
        return RPNResult(self.box, float(score[best]), candidates, cand_scores)

    def _outputs(self, outputs: dict[str, np.ndarray]) -> tuple[np.ndarray, np.ndarray]:
        """``cls [2k, R, R]`` and ``loc [4k, R, R]`` of the single crop, shape- and finiteness-checked."""
        p = self.params
        r, k = p.response_size, p.num_anchors
        maps = []
        for name, channels in ((p.cls_output, 2 * k), (p.loc_output, 4 * k)):
            if name not in outputs:
                raise BundleError(f"search outputs {sorted(outputs)} lack {name!r} named in the bundle's head")
            arr = np.asarray(outputs[name], dtype=np.float32)
            if arr.shape != (1, channels, r, r):
                raise BundleError(f"search output {name!r} has shape {arr.shape}, expected (1, {channels}, {r}, {r}) "
                                  "from anchors.num_anchors and geometry.response_size")
            if not np.all(np.isfinite(arr)):
                raise FloatingPointError(f"backend returned a non-finite {name!r} map")
            maps.append(arr[0])
        return maps[0], maps[1]

    def _candidates(self, boxes: np.ndarray, score: np.ndarray, scale_z: float,
                    top_k: int) -> tuple[np.ndarray, np.ndarray]:
        """The ``top_k`` NMS survivors by foreground probability, as image ``(x, y, w, h)``."""
        if top_k <= 0:
            return np.empty((0, 4)), np.empty(0)
        image = np.empty_like(boxes)
        image[:, 2:] = boxes[:, 2:] / scale_z
        image[:, :2] = self._center + boxes[:, :2] / scale_z - image[:, 2:] / 2.0
        keep = nms_xywh(image, score, self.params.nms_iou, top_k)
        return image[keep], score[keep]
