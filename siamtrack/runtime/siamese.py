"""What every Siamese tracker of the runtime shares: parameters from a bundle, the template, steering.

A Siamese tracker crops an exemplar around the initial box, runs the template
graph on it once (:meth:`SiameseTracker.init`) and then, every frame, crops
the search region around its current centre and runs the search graph with
those template outputs. :class:`SiameseTracker` owns everything but the
per-frame step and the size state: the exemplar crop (context ``p = context ·
(w + h)`` in total, side ``s_z = sqrt((w + p)(h + p))``, padded with the
frame's mean colour) and its template outputs, the online template update
(:meth:`~SiameseTracker.update_template`), moving the search region
(:meth:`~SiameseTracker.set_search_center`, the steering protocol of
:mod:`siamtrack.runtime.steering`) and the frame checks of every ``update``.
With ``tracker.template_rate > 0`` (optional, default 0: the template of the
first frame, as published) every update that located the target also blends
the appearance at its new box into the template,
``T ← (1 − r) · T + r · φ(crop at the new box)`` (the linear template update
of CFNet / DSiam-style trackers): a slow update follows targets that turn,
deform or change illumination; too fast a one drifts onto the background.
A subclass sets :attr:`~SiameseTracker.params_type` and implements
``_start(box)`` (its size state at init), ``_set_search_size(size)``, the ``box`` property and
``update``.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, ClassVar, Mapping

import numpy as np

from siamtrack.geometry import box_center, context_sizes, crop_square
from siamtrack.runtime.backends import Backend
from siamtrack.runtime.bundle import BundleMeta, geometry_values, get_float, require_mapping
from siamtrack.runtime.frames import check_same_size, validate_frame, validate_init
from siamtrack.runtime.preprocess import InputTransform, mean_colour
from siamtrack.runtime.steering import as_pair, blend_template_outputs, check_rate

__all__ = ["SiameseParams", "SiameseTracker"]


@dataclass(frozen=True)
class SiameseParams:
    """What every Siamese tracker reads: the geometry (``meta["geometry"]``, see
    :func:`~siamtrack.runtime.bundle.geometry_values`) and the optional
    ``tracker.template_rate`` in ``[0, 1]`` (default 0: no online template
    update); head types add their own fields."""

    exemplar_size: int
    search_size: int
    total_stride: int
    response_size: int
    context: float
    # Keyword-only so that head types can add required fields after it.
    template_rate: float = field(default=0.0, kw_only=True)

    #: The ``tracker`` keys :meth:`from_meta` reads (head types extend it); the training config's
    #: ``model.tracker`` may hold no other (``siamtrack.engine.schema``).
    TRACKER_KEYS: ClassVar[tuple[str, ...]] = ("template_rate",)

    @staticmethod
    def _shared_fields(meta: Mapping[str, Any], where: str) -> dict[str, Any]:
        """The fields above, strictly checked, once the ``tracker`` block is known to be a mapping
        (where a head type's ``from_meta`` starts)."""
        require_mapping(meta, "tracker", where)
        return {**geometry_values(meta, where),
                "template_rate": get_float(meta, "tracker.template_rate", where, low=0.0, high=1.0,
                                           default=SiameseParams.template_rate)}


class SiameseTracker:
    """Template handling, steering and frame checks shared by the score-map and SiamRPN trackers.

    Args:
        backend: Any object with the :class:`~siamtrack.runtime.backends.Backend`
            interface (onnxruntime, the torch adapter, a test double).
        meta: A :class:`~siamtrack.runtime.bundle.BundleMeta` (its parameters were
            validated when it was loaded), or, for tests and adapters without a
            bundle, a mapping with the ``input``, ``geometry``, ``head`` and
            ``tracker`` blocks (and ``anchors`` for SiamRPN), checked here by
            the same parsers.

    Raises:
        BundleError: if the metadata lacks a needed key or holds a bad value.
    """

    #: The parameter class of the head type; its ``from_meta(meta, where)`` is the one parser.
    params_type: type = SiameseParams

    def __init__(self, backend: Backend, meta: BundleMeta | Mapping[str, Any]) -> None:
        self.backend = backend
        if isinstance(meta, BundleMeta):
            params = meta.params if isinstance(meta.params, self.params_type) else \
                self.params_type.from_meta(meta.to_dict())  # another head type: fails naming the missing key
            spec = meta.input
        else:
            params, spec = self.params_type.from_meta(meta), require_mapping(meta, "input")
        self.params = params
        #: The online template update rate in use (``tracker.template_rate``); a controller that refreshes
        #: templates itself (:class:`~siamtrack.runtime.multi.MultiTargetController`) sets it to 0.
        self.template_rate: float = params.template_rate
        self.transform = InputTransform(spec)
        z = params.exemplar_size
        # Preallocated: the exemplar crop is written in place by cv2.warpAffine.
        self._exemplar_crop = np.empty((z, z, 3), np.uint8)
        self._exemplar = np.empty((1, 3, z, z), np.float32)
        self._template_outputs: dict[str, np.ndarray] | None = None
        self._frame_size: tuple[int, int] | None = None  # (H, W) of the init frame
        self._center = np.zeros(2)

    # ------------------------------------------------------------------- init
    def init(self, frame: np.ndarray, box) -> None:
        """Start tracking the target in ``box`` of ``frame``.

        Args:
            frame: ``[H, W, 3]`` uint8 BGR (grey accepted, see
                :func:`~siamtrack.runtime.frames.validate_frame`).
            box: ``(x, y, w, h)`` in image pixels; may extend past the border
                but must overlap the frame.

        Raises:
            ValueError: for a bad frame, a box with non-positive size or
                non-finite values, or a box wholly outside the frame.
        """
        frame, box = validate_init(frame, box)
        self._center = box_center(box)
        self._start(box)
        self._template_outputs = self._template(frame, box)
        self._frame_size = frame.shape[:2]

    def _start(self, box: np.ndarray) -> None:
        """Set the size state for the validated initial ``box`` ``[4]``."""
        raise NotImplementedError

    def _template(self, frame: np.ndarray, box: np.ndarray) -> dict[str, np.ndarray]:
        """Template-graph outputs for the exemplar crop around ``box`` of a validated frame."""
        p = self.params
        s_z, _ = context_sizes(box[2], box[3], p.context, p.exemplar_size, p.search_size)
        crop_square(frame, tuple(box_center(box)), s_z, p.exemplar_size, mean_colour(frame), out=self._exemplar_crop)
        self.transform(self._exemplar_crop, out=self._exemplar[0])
        # Keep our own copies: the exemplar buffer is reused at the next call, and a
        # backend may hand back views of its own buffers.
        return {name: np.array(value) for name, value in self.backend.template(self._exemplar).items()}

    # ------------------------------------------------------ steering (optional protocol)
    def update_template(self, frame: np.ndarray, box, rate: float = 1.0) -> None:
        """Blend the template outputs with those of ``box`` in ``frame``: ``(1 − rate) · old + rate · new``.

        The kernels come out of non-linear layers, so a blend is not the
        kernel of an averaged image, but it is the usual linear online update
        of template-updating Siamese trackers; ``rate = 1`` replaces the
        template. The search state (centre, size) is untouched. This is the
        :class:`~siamtrack.runtime.steering.TemplateUpdatable` protocol.

        Args:
            frame: ``[H, W, 3]`` uint8 BGR (grey accepted).
            box: ``(x, y, w, h)`` of the target in ``frame``.
            rate: Blend weight of the new appearance, in ``[0, 1]``.

        Raises:
            RuntimeError: if called before ``init``.
            ValueError: for a bad frame or box, or ``rate`` outside ``[0, 1]``.
        """
        if self._template_outputs is None:
            raise RuntimeError("call init(frame, box) before update_template")
        rate = check_rate(rate)
        frame, box = validate_init(frame, box)
        self._blend_template(frame, box, rate)

    def _blend_template(self, frame: np.ndarray, box: np.ndarray, rate: float) -> None:
        """``T ← (1 − rate) · T + rate · φ(crop at box)`` for a validated frame and box."""
        self._template_outputs = blend_template_outputs(self._template_outputs, self._template(frame, box), rate)

    def _follow_appearance(self, frame: np.ndarray) -> None:
        """The online update at :attr:`template_rate` at the current box (nothing at rate 0).

        Called by ``update`` once the target was located; the centre is inside
        ``frame`` by then (:meth:`_clamp_center`), so the crop overlaps it.
        """
        if self.template_rate > 0.0:
            self._blend_template(frame, self.box, self.template_rate)

    def set_search_center(self, center, size=None) -> None:
        """Make the next update search around ``center`` (and, optionally, at ``size``).

        Part of the optional steering protocol of
        :class:`~siamtrack.runtime.multi.MultiTargetController`: it moves the
        search region to a motion model's prediction, or probes several
        places while the target is lost. Only the search state changes, not
        the template; what ``size`` sets is the subclass's
        (``_set_search_size``).

        Args:
            center: ``(cx, cy)`` image pixels.
            size: Optional ``(w, h)`` image pixels (> 0).

        Raises:
            RuntimeError: if called before :meth:`init`.
            ValueError: for a non-finite centre or a non-positive size.
        """
        if self._template_outputs is None:
            raise RuntimeError("call init(frame, box) before set_search_center")
        self._center = as_pair(center, "search centre")
        if size is not None:
            self._set_search_size(as_pair(size, "search size", positive=True))

    def _set_search_size(self, size: np.ndarray) -> None:
        """Take the ``[2]`` positive ``(w, h)`` given to :meth:`set_search_center`."""
        raise NotImplementedError

    # ----------------------------------------------------------------- update
    def _next_frame(self, frame) -> np.ndarray:
        """The validated ``[H, W, 3]`` frame of an update.

        Raises:
            RuntimeError: if called before :meth:`init`.
            ValueError: for a bad frame, or one of another size than init's (both named).
        """
        if self._template_outputs is None:
            raise RuntimeError("call init(frame, box) before update(frame)")
        frame = validate_frame(frame)
        check_same_size(frame, self._frame_size)
        return frame

    def _clamp_center(self, frame: np.ndarray) -> None:
        """Keep the centre inside ``frame`` (a target leaving it is searched for at the border)."""
        height, width = frame.shape[:2]
        np.clip(self._center, 0.0, (width, height), out=self._center)
