"""Run trackers over sequences and score them: one pass, GOT-10k, VOT supervised, detection, per attribute.

Trackers are judged only through the protocol below, so the same runner serves
ONNX bundles (:func:`siamtrack.runtime.load_tracker`) and the baselines.

Every tracker always gets the one-pass run (OTB metrics as ``ExperimentOTB``
computes them, plus the detection view and the per-attribute breakdown computed
from the same boxes and scores). The GOT-10k protocol (``ExperimentGOT10k``'s
AO / SR, :func:`siamtrack.eval.metrics.evaluate_got10k_sequence`) scores the
same one-pass boxes again when asked for (``got10k=True``): it needs each
sequence's image size, which the runner records from frame 0. The VOT
supervised protocol is a second pass over the frames and runs only when
:class:`~siamtrack.eval.vot.VotSettings` are given.
"""

from __future__ import annotations

from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field
from typing import Callable, Iterable, Mapping, Protocol

import numpy as np
from tqdm.auto import tqdm

from siamtrack.data.sequence import Sequence
from siamtrack.eval.detection import DetectionMetrics, DetectionSettings, detection_metrics
from siamtrack.eval.metrics import (AggregateMetrics, Got10kMetrics, Got10kSequenceMetrics, SequenceMetrics,
                                    aggregate, aggregate_by_attribute, aggregate_got10k, evaluate_got10k_sequence,
                                    evaluate_sequence)
from siamtrack.eval.vot import VotBenchmark, VotSettings, run_vot_sequence, score_vot
from siamtrack.runtime.loop import run_tracker

__all__ = ["Tracker", "RunResult", "BenchmarkResult", "run_sequence", "run_benchmark", "evaluate_trackers"]


class Tracker(Protocol):
    """What the runner needs from a tracker."""

    def init(self, frame: np.ndarray, box) -> None:
        """Start tracking ``box`` ``(x, y, w, h)`` in ``frame`` ``[H, W, 3]`` uint8 BGR."""

    def update(self, frame: np.ndarray) -> tuple[np.ndarray, float]:
        """Return the ``[4]`` ``(x, y, w, h)`` box in ``frame`` and a confidence score."""


@dataclass
class RunResult:
    """Raw output of one tracker on one sequence.

    Attributes:
        boxes: ``[T, 4]`` float64 boxes; row 0 is the initial ground truth.
        scores: ``[T]`` float64 scores; NaN on frame 0 (initialisation has none).
        seconds: Time spent inside ``init`` and ``update`` only (frame loading excluded).
        fps: Frames processed (``T``, initialisation included) per second.
        image_size: ``(W, H)`` of frame 0, what the GOT-10k protocol clips boxes to.
    """

    boxes: np.ndarray
    scores: np.ndarray
    seconds: float
    fps: float
    image_size: tuple[int, int] | None = None


@dataclass
class BenchmarkResult:
    """One tracker over a benchmark.

    Attributes:
        sequences: Per-sequence metrics, in benchmark order.
        runs: Per-sequence raw outputs, aligned with ``sequences``.
        aggregate: Per-sequence curves averaged.
        fps: Mean of the per-sequence FPS (one-pass run).
        attributes: ``{"all": aggregate, tag: aggregate over the sequences with that tag}``.
        detection: Detection view of the one-pass run (``None`` if not computed).
        vot: Supervised-protocol results (``None`` unless requested).
        info: Free-form description of the tracker (kind, bundle path, overrides), kept in JSON.
        got10k: GOT-10k protocol over the one-pass run (``None`` unless requested).
        got10k_sequences: Its per-sequence figures, aligned with ``sequences`` (empty unless requested).
    """

    sequences: list[SequenceMetrics]
    runs: list[RunResult]
    aggregate: AggregateMetrics
    fps: float
    attributes: dict[str, AggregateMetrics] = field(default_factory=dict)
    detection: DetectionMetrics | None = None
    vot: VotBenchmark | None = None
    info: dict = field(default_factory=dict)
    got10k: Got10kMetrics | None = None
    got10k_sequences: list[Got10kSequenceMetrics] = field(default_factory=list)


def run_sequence(tracker: Tracker, seq: Sequence) -> RunResult:
    """Initialise ``tracker`` on frame 0 with the ground truth and track to the end.

    Runs :func:`siamtrack.runtime.loop.run_tracker`: frames are read outside
    the clock (disk I/O is not the tracker's cost), ``init`` and every
    ``update`` are timed.

    Args:
        tracker: A fresh tracker.
        seq: The sequence; its ``boxes[0]`` must be a valid box.

    Returns:
        The :class:`RunResult`.

    Raises:
        ValueError: if the tracker returns something that is not a ``[4]`` box.
    """
    sizes: list[tuple[int, int]] = []

    def note_size(index: int, frame: np.ndarray, box: np.ndarray, score: float) -> None:
        if index == 0:
            sizes.append((int(frame.shape[1]), int(frame.shape[0])))

    run = run_tracker(tracker, (seq.frame(i) for i in range(len(seq))), seq.boxes[0], note_size,
                      where=f"sequence {seq.name!r} ", partial_on_error=False)
    return RunResult(boxes=run.boxes, scores=run.scores, seconds=run.seconds, fps=run.fps, image_size=sizes[0])


def run_benchmark(make_tracker: Callable[[], Tracker], sequences: Iterable[Sequence],
                  progress: bool = True, desc: str = "eval", vot: VotSettings | None = None,
                  detection: DetectionSettings | None = DetectionSettings(),
                  got10k: bool = False, position: int | None = None) -> BenchmarkResult:
    """Run a fresh tracker on every sequence and score the results.

    Args:
        make_tracker: Builds a new tracker; called once per sequence and protocol
            so no state leaks between sequences.
        sequences: The benchmark.
        progress: Show a tqdm bar (on stderr).
        desc: Label of the progress bar.
        vot: Also run the VOT supervised protocol with these settings.
        detection: Thresholds of the detection view (``None``: skip it).
        got10k: Also score the one-pass boxes with the GOT-10k protocol.
        position: Line of the progress bar when several run at once (tqdm's ``position``).

    Returns:
        The :class:`BenchmarkResult`.
    """
    sequences = list(sequences)
    if not sequences:
        raise ValueError("run_benchmark: no sequences")
    metrics: list[SequenceMetrics] = []
    runs: list[RunResult] = []
    bar = tqdm(sequences, desc=desc, unit="seq", disable=not progress, position=position)
    for seq in bar:
        run = run_sequence(make_tracker(), seq)
        runs.append(run)
        metrics.append(evaluate_sequence(run.boxes, seq.boxes, name=seq.name, attributes=seq.attributes))
        bar.set_postfix(seq=seq.name, auc=f"{metrics[-1].auc:.3f}", fps=f"{run.fps:.0f}")
    det = None
    if detection is not None:
        det = detection_metrics([(r.boxes, r.scores, s.boxes) for r, s in zip(runs, sequences)], detection)
    vot_result = None
    if vot is not None:
        vot_runs = []
        bar = tqdm(sequences, desc=f"{desc} (vot)", unit="seq", disable=not progress)
        for seq in bar:
            vot_runs.append(run_vot_sequence(make_tracker(), seq, vot))
            bar.set_postfix(seq=seq.name, failures=int(vot_runs[-1].failure_frames.size))
        vot_result = score_vot(vot_runs, vot)
    got_seqs = [evaluate_got10k_sequence(r.boxes, s.boxes, r.image_size, name=s.name)
                for r, s in zip(runs, sequences)] if got10k else []
    return BenchmarkResult(sequences=metrics, runs=runs, aggregate=aggregate(metrics),
                           fps=float(np.mean([r.fps for r in runs])), attributes=aggregate_by_attribute(metrics),
                           detection=det, vot=vot_result, got10k=aggregate_got10k(got_seqs) if got10k else None,
                           got10k_sequences=got_seqs)


def check_workers(workers: object) -> int:
    """``workers`` of :func:`evaluate_trackers`, checked: a positive integer, else a ValueError naming it."""
    if isinstance(workers, bool) or not isinstance(workers, int) or workers < 1:
        raise ValueError(f"workers={workers!r} must be a positive integer (trackers evaluated at once)")
    return workers


def evaluate_trackers(trackers: Mapping[str, Callable[[], Tracker]], sequences: Iterable[Sequence],
                      progress: bool = True, vot: VotSettings | None = None,
                      detection: DetectionSettings | None = DetectionSettings(),
                      info: Mapping[str, dict] | None = None, got10k: bool = False,
                      workers: int = 1) -> dict[str, BenchmarkResult]:
    """Evaluate several named trackers on the same sequences.

    Args:
        trackers: Name → factory of fresh trackers (e.g. ``functools.partial(load_tracker, dir)``).
        sequences: The benchmark (materialised once and shared by every tracker).
        progress: Show tqdm bars.
        vot: Also run the VOT supervised protocol with these settings.
        detection: Thresholds of the detection view (``None``: skip it).
        info: Optional name → description stored in each result's ``info``.
        got10k: Also score the one-pass boxes with the GOT-10k protocol.
        workers: Trackers run at once, each in its own thread (onnxruntime and
            OpenCV release the GIL while they compute, so a single-threaded
            tracker such as OpenCV's MIL runs beside a bundle instead of after
            it). The boxes are the same as with 1 (OpenCV's random generator is
            per thread; C's ``rand()``, which MIL also draws from, is shared, so
            run at most one MIL at a time); the fps of each tracker are then
            measured while they share the CPU, so time with 1.

    Returns:
        Name → :class:`BenchmarkResult`, in the order of ``trackers``.
    """
    if not trackers:
        raise ValueError("evaluate_trackers: no trackers")
    check_workers(workers)
    sequences = list(sequences)
    threads = min(workers, len(trackers))
    parallel = threads > 1

    def evaluate(index: int, name: str, make: Callable[[], Tracker]) -> BenchmarkResult:
        result = run_benchmark(make, sequences, progress=progress, desc=name, vot=vot, detection=detection,
                               got10k=got10k, position=index if parallel else None)
        result.info = dict((info or {}).get(name, {}))
        return result

    jobs = [(i, name, make) for i, (name, make) in enumerate(trackers.items())]
    if not parallel:
        return {name: evaluate(i, name, make) for i, name, make in jobs}
    with ThreadPoolExecutor(max_workers=threads) as pool:
        futures = [pool.submit(evaluate, *job) for job in jobs]
        return {name: future.result() for name, future in zip(trackers, futures)}
