"""``siamtrack-track``: track one or several targets through a video with an exported bundle.

::

    siamtrack-track bundle=exported/<name> input=clip.mp4 box=[x,y,w,h] output=out/
    siamtrack-track bundle=exported/<name> input=clip.mp4 boxes=[[x,y,w,h],[x,y,w,h]] output=out/

With one target (``box=``, or ``boxes=`` holding one box) the bundle's tracker
runs alone and ``output`` gets:

- ``boxes.txt``: one ``x,y,w,h`` line per frame (frame 0 = the given box), OTB style, ``%.4f`` (TraX's precision);
- ``scores.txt``: one score per frame (frame 0: ``nan``, nothing was searched);
- ``tracked.mp4``: the frames with the boxes drawn (codec ``mp4v``).

With several, :class:`~siamtrack.runtime.multi.MultiTargetController` runs
one tracker per target (sharing one onnxruntime session pair) with the
``multi:`` settings, and ``output`` gets, per target ``i`` (0-based, in the
order of ``boxes``): ``boxes_<i>.txt``, ``scores_<i>.txt`` (same formats) and
``tracked_<i>.txt`` (1 tracked / 0 lost per frame; a lost target's box is its
Kalman prediction), plus one ``tracked.mp4`` with one colour per target.

Every image is checked as it is decoded: an unreadable or truncated frame
stops the run naming the file (``on_bad_frame=skip``: it is left out, counted,
and listed in ``skipped_frames.txt``). When tracking stops at a frame for any
reason, the boxes and scores of the frames before it are written (and the video
so far kept) before the command exits with an error.

``backend=<name>`` picks the backend (``configs/backend/<name>.yaml``:
``onnxruntime``, the default; ``torch``; a plugin's); ``threads`` and
``providers`` are the onnxruntime options.

Only the tracking calls (``init``/``update``) are timed for the reported FPS:
decoding, drawing and video writing are left out. This module imports the
torch-free runtime only (a ``torch`` backend imports torch when asked for).
"""

from __future__ import annotations

import logging
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import Callable, Iterable

import numpy as np
from omegaconf import OmegaConf
from tqdm import tqdm

from siamtrack.cli._hydra import run_hydra
from siamtrack.geometry import validate_box
from siamtrack.runtime import BundleError, BundleMeta, load_bundle_meta
from siamtrack.runtime.loop import TrackingAborted, TrackRun, run_tracker
from siamtrack.runtime.multi import MultiTargetConfig, MultiTargetController, TargetState, validate_boxes
from siamtrack.runtime.settings import app_backend, bundle_tracker_factory
from siamtrack.runtime.video import FrameReader, VideoSink, draw_box, target_colour

__all__ = ["MultiTrackResult", "parse_box", "parse_boxes", "track_multi", "write_multi_results", "write_results",
           "main"]

log = logging.getLogger(__name__)

_USAGE = ("usage: siamtrack-track bundle=exported/<name> input=<video|folder> box=[x,y,w,h] output=<dir> "
          "(or boxes=[[x,y,w,h],[x,y,w,h]] for several targets)")


def parse_box(box) -> np.ndarray:
    """``[x, y, w, h]`` from a list/ListConfig or a ``"x,y,w,h"`` string.

    Raises:
        ValueError: if it is not four finite numbers with positive size.
    """
    if isinstance(box, str):
        parts = [v for v in box.replace("[", " ").replace("]", " ").replace(",", " ").split() if v]
        try:
            box = [float(v) for v in parts]
        except ValueError as err:
            raise ValueError(f"box must be x,y,w,h numbers, got {box!r}") from err
    return validate_box(list(box), "box")


def parse_boxes(boxes) -> np.ndarray:
    """``[[x, y, w, h], ...]`` from a nested list/ListConfig or a string.

    Strings may be ``"[[x,y,w,h],[x,y,w,h]]"`` or ``"x,y,w,h;x,y,w,h"``.

    Returns:
        ``[K, 4]`` float64.

    Raises:
        ValueError: for an empty list, an entry that is not four numbers
            (named, e.g. ``boxes[1]``) or a box with non-positive size.
    """
    if isinstance(boxes, str):
        text = boxes.strip()
        if text.startswith("[["):
            parts = [p for p in text[2:].rstrip("]").split("],") if p.strip()]
        else:
            parts = [p for p in text.split(";") if p.strip()]
        if not parts:
            raise ValueError(f"boxes is empty: {boxes!r}; give boxes=[[x,y,w,h],[x,y,w,h]]")
        try:
            boxes = [parse_box(p) for p in parts]
        except ValueError as err:
            raise ValueError(f"boxes must be [[x,y,w,h],[x,y,w,h],...], got {text!r}: {err}") from err
    elif isinstance(boxes, (int, float)):
        raise ValueError(f"boxes must be a list of [x, y, w, h] boxes, got {boxes!r}")
    return validate_boxes(list(boxes) if not isinstance(boxes, np.ndarray) else boxes)


#: Box files: 4 decimals, as TraX sends boxes (the GOT-10k toolkit writes 3), so files compare to 5e-5.
BOX_FORMAT = "%.4f"


def write_results(result: TrackRun, output: Path) -> None:
    """Write ``boxes.txt`` (:data:`BOX_FORMAT`, comma-separated) and ``scores.txt`` into ``output``."""
    np.savetxt(output / "boxes.txt", result.boxes, fmt=BOX_FORMAT, delimiter=",")
    np.savetxt(output / "scores.txt", result.scores, fmt="%.6f")


@dataclass
class MultiTrackResult(TrackRun):
    """Output of :func:`track_multi`: a :class:`~siamtrack.runtime.loop.TrackRun` of ``K`` targets.

    Attributes:
        boxes: ``[T, K, 4]`` float64 ``(x, y, w, h)`` per frame and target; row 0 the initial boxes.
        scores: ``[T, K]`` raw scores; ``nan`` for frame 0.
        frame_seconds: ``[T]`` time inside the controller's ``init``/``update`` per frame (``fps``:
            all targets together, init included).
        tracked: ``[T, K]`` bool, tracked (``True``) or lost.
    """

    tracked: np.ndarray


class _Targets:
    """A :class:`MultiTargetController` behind :func:`~siamtrack.runtime.loop.run_tracker`'s tracker interface.

    Boxes are ``[K, 4]`` and scores ``[K]`` per frame; the tracked/lost flags
    and the states (for drawing) are kept here, frame by frame.
    """

    def __init__(self, controller: MultiTargetController) -> None:
        self.controller = controller
        self.states: list[TargetState] = []
        self.tracked: list[list[bool]] = []

    def _keep(self, states: list[TargetState]) -> None:
        self.states = states
        self.tracked.append([s.tracked for s in states])

    def init(self, frame: np.ndarray, boxes: np.ndarray) -> None:
        self._keep(self.controller.init(frame, boxes))

    def update(self, frame: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        self._keep(self.controller.update(frame))
        return np.stack([s.box for s in self.states]), np.array([s.score for s in self.states])


def track_multi(controller: MultiTargetController, frames: Iterable[np.ndarray], boxes,
                on_frame=None) -> MultiTrackResult:
    """Run ``controller`` over ``frames``, starting from ``boxes`` on the first frame.

    Args:
        controller: A :class:`~siamtrack.runtime.multi.MultiTargetController`.
        frames: Iterable of ``[H, W, 3]`` uint8 BGR frames.
        boxes: ``K`` initial ``(x, y, w, h)``.
        on_frame: Optional ``callback(index, frame, states)`` after each frame,
            ``states`` the controller's :class:`~siamtrack.runtime.multi.TargetState` list.

    Returns:
        :class:`MultiTrackResult`.

    Raises:
        ValueError: if ``frames`` is empty.
        TrackingAborted: when a frame after the first one fails; it carries the frames tracked before.
    """
    targets = _Targets(controller)

    def result(run: TrackRun) -> MultiTrackResult:
        tracked = np.asarray(targets.tracked[:len(run.boxes)], dtype=bool)
        return MultiTrackResult(run.boxes, run.scores, run.frame_seconds, tracked)

    def callback(index: int, frame: np.ndarray, _boxes: np.ndarray, _scores: np.ndarray) -> None:
        on_frame(index, frame, targets.states)

    try:
        return result(run_tracker(targets, frames, validate_boxes(boxes), callback if on_frame else None))
    except TrackingAborted as exc:
        raise TrackingAborted(exc.index, result(exc.partial), exc.cause) from exc.cause


def write_multi_results(result: MultiTrackResult, output: Path) -> None:
    """Write ``boxes_<i>.txt``, ``scores_<i>.txt`` and ``tracked_<i>.txt`` per target into ``output``."""
    for i in range(result.boxes.shape[1]):
        np.savetxt(output / f"boxes_{i}.txt", result.boxes[:, i], fmt=BOX_FORMAT, delimiter=",")
        np.savetxt(output / f"scores_{i}.txt", result.scores[:, i], fmt="%.6f")
        np.savetxt(output / f"tracked_{i}.txt", result.tracked[:, i].astype(int), fmt="%d")


def _initial_boxes(cfg) -> np.ndarray:
    """``[K, 4]`` from exactly one of ``box=`` / ``boxes=``."""
    box, boxes = cfg.get("box"), cfg.get("boxes")
    if box is not None and boxes is not None:
        raise ValueError("give either box=[x,y,w,h] (one target) or boxes=[[x,y,w,h],...] (several), not both")
    if box is None and boxes is None:
        raise ValueError(f"missing required setting box (or boxes); {_USAGE}")
    return parse_box(box)[None] if box is not None else parse_boxes(boxes)


def _multi_config(cfg, meta: BundleMeta) -> MultiTargetConfig:
    """``cfg.multi`` as a :class:`MultiTargetConfig`; ``confidence: auto`` picks by head type."""
    values = OmegaConf.to_container(cfg.multi, resolve=True) if cfg.get("multi") is not None else {}
    if values.get("confidence", "auto") == "auto":
        # SiamRPN scores are probabilities; score maps are unbounded, so compare them with the start.
        values["confidence"] = "raw" if meta.head.type == "rpn" else "relative"
    return MultiTargetConfig.from_mapping(values)


def _keeping_partial(run: Callable[[], TrackRun], write: Callable[[TrackRun, Path], None], output: Path,
                     progress: tqdm) -> TrackRun:
    """``run()``; when it stops at a frame, the results of the frames before it are written into ``output`` first."""
    try:
        return run()
    except TrackingAborted as exc:
        write(exc.partial, output)
        raise
    finally:
        progress.close()


def _track_many(cfg, boxes: np.ndarray, reader: FrameReader, output: Path) -> MultiTrackResult:
    """Several targets: one tracker each on a shared backend, driven by the controller."""
    meta = load_bundle_meta(cfg.bundle)
    config = _multi_config(cfg, meta)  # settings errors before the sessions load
    make_tracker = bundle_tracker_factory(cfg.bundle, meta=meta, **app_backend(cfg))
    controller = MultiTargetController(make_tracker, config)
    progress = tqdm(total=len(reader) or None, unit="frame", disable=not cfg.show_progress)
    with VideoSink(output / "tracked.mp4", fps=reader.fps) as sink:
        def on_frame(index: int, frame: np.ndarray, states) -> None:
            canvas = frame.copy()
            for state in states:
                if index == 0:
                    label = f"{state.index}: init"
                else:
                    label = f"{state.index}: {state.score:.3f}" + ("" if state.tracked else " lost")
                # Lost targets get a thin box at their prediction, so one can see where they are expected.
                draw_box(canvas, state.box, colour=target_colour(state.index), thickness=2 if state.tracked else 1,
                         label=label)
            sink.write(canvas)
            progress.update(1)

        result = _keeping_partial(lambda: track_multi(controller, reader, boxes, on_frame), write_multi_results,
                                  output, progress)
    write_multi_results(result, output)
    return result


def _report_skipped(reader: FrameReader, output: Path) -> None:
    """Log how many bad frames ``on_bad_frame=skip`` left out and list them in ``skipped_frames.txt``."""
    if reader.skipped:
        (output / "skipped_frames.txt").write_text("".join(f"{p.name}\n" for p in reader.skipped))
        log.warning(f"skipped {len(reader.skipped)} unreadable frame(s) (listed in {output / 'skipped_frames.txt'}); "
                    "boxes.txt has one line per frame that was tracked")
    if not reader.is_folder and len(reader) and reader.decoded < len(reader):
        log.warning(f"the video reports {len(reader)} frames, {reader.decoded} decoded")


def _track(cfg) -> None:
    """Hydra task: see the module docstring; failures end as one ``error:`` line and exit code 1."""
    try:
        _run_track(cfg)
    except TrackingAborted as exc:
        where = f"; the {exc.index} frames tracked before it are in {cfg.output}"
        code = 130 if isinstance(exc.cause, KeyboardInterrupt) else 1
        print(f"error: {exc}{where}", file=sys.stderr)
        sys.exit(code)
    except (ValueError, FileNotFoundError, BundleError, RuntimeError, FloatingPointError) as exc:
        sys.exit(f"error: {exc}")


def _run_track(cfg) -> None:
    missing = sorted(OmegaConf.missing_keys(cfg))
    if missing:
        raise ValueError(f"missing required setting(s) {', '.join(missing)}; {_USAGE}")
    boxes = _initial_boxes(cfg)
    reader = FrameReader(cfg.input, on_bad_frame=cfg.get("on_bad_frame", "error"))
    output = Path(cfg.output)
    output.mkdir(parents=True, exist_ok=True)
    if len(boxes) > 1:
        result = _track_many(cfg, boxes, reader, output)
        _report_skipped(reader, output)
        log.info(f"tracked {len(boxes)} targets over {len(result.boxes)} frames at {result.fps:.1f} FPS "
                 f"(tracking time only); results in {output}")
        return
    tracker = bundle_tracker_factory(cfg.bundle, **app_backend(cfg))()

    progress = tqdm(total=len(reader) or None, unit="frame", disable=not cfg.show_progress)
    with VideoSink(output / "tracked.mp4", fps=reader.fps) as sink:
        def on_frame(index: int, frame: np.ndarray, result: np.ndarray, score: float) -> None:
            label = "init" if index == 0 else f"{score:.3f}"
            sink.write(draw_box(frame.copy(), result, label=label))
            progress.update(1)

        result = _keeping_partial(lambda: run_tracker(tracker, reader, boxes[0], on_frame), write_results, output,
                                  progress)
    write_results(result, output)
    _report_skipped(reader, output)
    log.info(f"tracked {len(result.boxes)} frames at {result.fps:.1f} FPS (tracking time only); results in {output}")


def main() -> None:
    """Console-script entry point (``siamtrack-track``)."""
    run_hydra(_track, "track")


if __name__ == "__main__":
    main()
