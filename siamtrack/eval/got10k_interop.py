"""GOT-10k toolkit interop: siamtrack trackers as ``got10k.trackers.Tracker``, and toolkit results scored here.

The official toolkit (``pip install got10k``; optional, imported only inside
these functions) drives a tracker through ``init(image, box)`` /
``update(image) -> box`` with **PIL RGB images**; siamtrack trackers take
``[H, W, 3]`` uint8 **BGR** arrays and return ``(box, score)``.
:func:`got10k_tracker` adapts one to the other, so the toolkit's
``ExperimentGOT10k`` and ``ExperimentOTB`` run siamtrack bundles unchanged::

    from got10k.experiments import ExperimentGOT10k
    from siamtrack.eval.got10k_interop import got10k_tracker_from_bundle

    tracker = got10k_tracker_from_bundle("exported/demo")
    experiment = ExperimentGOT10k("data/GOT-10k", subset="val")
    experiment.run(tracker)
    experiment.report([tracker.name])

``ExperimentVOT`` (got10k 0.1.3) does **not** run under numpy >= 2 as shipped:
its supervised run uses the removed ``np.NaN`` as soon as a tracker fails,
and its ``report`` builds a ragged array (refused since numpy 1.24). Inside
:func:`toolkit_numpy2_shim` both run (``tests/test_got10k_interop.py`` runs
them); siamtrack's own VOT protocol (:mod:`siamtrack.eval.vot`) needs neither.

Box conventions agree: both sides use ``(x, y, w, h)`` with a continuous IoU
(no ``+1``). The toolkit's centre is ``x + (w − 1) / 2`` and siamtrack's
``x + w / 2``, but centre *errors* are identical (the offsets cancel), so
:func:`score_toolkit_results` reproduces the toolkit's numbers on its own
result files: ``ExperimentOTB``'s success score, precision score and success
rate (``protocol="ope"``, OTB result layout ``<tracker>/<seq>.txt``) and
``ExperimentGOT10k``'s AO, SR and speed (``protocol="got10k"``, GOT-10k layout
``<tracker>/<seq>/<seq>_001.txt`` + ``<seq>_time.txt``) -- checked by
``tests/test_got10k_interop.py`` and ``tests/test_got10k_protocol.py``.
"""

from __future__ import annotations

import contextlib
import functools
import re
from pathlib import Path
from typing import Any, Callable, Iterable, Iterator, Literal, Mapping

import numpy as np

from siamtrack.data.sequence import Sequence
from siamtrack.eval.metrics import (AggregateMetrics, Got10kMetrics, Got10kSequenceMetrics, SequenceMetrics, aggregate,
                                    aggregate_got10k, evaluate_got10k_sequence, evaluate_sequence)

__all__ = ["pil_to_bgr", "got10k_tracker", "got10k_tracker_from_bundle", "offline_otb_experiment",
           "read_toolkit_runs", "read_toolkit_results", "read_toolkit_times",
           "score_toolkit_results", "toolkit_numpy2_shim"]


def _require_got10k():
    try:
        import got10k  # noqa: F401
    except ImportError as err:  # keep the message actionable: it is an optional dependency
        raise ImportError("the GOT-10k toolkit is not installed: pip install got10k "
                          "(or pip install -e '.[dev]')") from err


def pil_to_bgr(image) -> np.ndarray:
    """PIL image (any mode) or ``[H, W, 3]`` RGB array → ``[H, W, 3]`` uint8 BGR, C-contiguous."""
    if hasattr(image, "convert"):
        image = image.convert("RGB") if image.mode != "RGB" else image
    rgb = np.asarray(image, dtype=np.uint8)
    if rgb.ndim != 3 or rgb.shape[2] != 3:
        raise ValueError(f"expected an RGB image, got an array of shape {rgb.shape}")
    return np.ascontiguousarray(rgb[..., ::-1])


@functools.lru_cache(maxsize=None)
def _wrapper_class():
    # Built on first use so that importing this module never needs got10k.
    _require_got10k()
    from got10k.trackers import Tracker as ToolkitTracker

    class SiamtrackToolkitTracker(ToolkitTracker):
        """A siamtrack tracker behind the GOT-10k toolkit's interface.

        A fresh siamtrack tracker is made at every ``init`` (the toolkit calls
        ``init`` once per sequence, and again after each failure in its VOT
        experiments), so no state leaks between sequences. ``last_score`` holds
        the confidence of the latest ``update``, which the toolkit's interface
        has no place for.
        """

        def __init__(self, make_tracker: Callable[[], Any], name: str, is_deterministic: bool = True) -> None:
            super().__init__(name=name, is_deterministic=is_deterministic)
            self.make_tracker = make_tracker
            self.tracker = None
            self.last_score = float("nan")

        def init(self, image, box) -> None:
            """Start on a PIL image with the toolkit's ``(x, y, w, h)`` box."""
            self.tracker = self.make_tracker()
            self.tracker.init(pil_to_bgr(image), np.asarray(box, dtype=np.float64).copy())

        def update(self, image) -> np.ndarray:
            """Track into a PIL image; returns the ``[4]`` ``(x, y, w, h)`` box."""
            if self.tracker is None:
                raise RuntimeError(f"{self.name}: update called before init")
            box, score = self.tracker.update(pil_to_bgr(image))
            self.last_score = float(score)
            return np.asarray(box, dtype=np.float64).reshape(4)

    return SiamtrackToolkitTracker


def got10k_tracker(make_tracker: Callable[[], Any], name: str = "siamtrack", is_deterministic: bool = True):
    """Wrap a siamtrack tracker factory as a ``got10k.trackers.Tracker``.

    Args:
        make_tracker: Builds a fresh siamtrack tracker (``init(bgr, box)``,
            ``update(bgr) -> (box, score)``), e.g. a baseline class or a
            :class:`siamtrack.eval.bundles.BundleTrackerFactory`.
        name: The tracker's name in the toolkit's result and report folders.
        is_deterministic: Tells the toolkit it may run each sequence once
            (its VOT / GOT-10k experiments repeat stochastic trackers).

    Returns:
        A ``got10k.trackers.Tracker`` subclass instance.

    Raises:
        ImportError: if ``got10k`` is not installed.
    """
    return _wrapper_class()(make_tracker, name, is_deterministic)


def got10k_tracker_from_bundle(bundle_dir: str | Path, name: str | None = None,
                               overrides: Mapping[str, Any] | None = None, providers=None, threads=None):
    """:func:`got10k_tracker` for an exported bundle (tracker hyper-parameters overridable)."""
    from siamtrack.eval.bundles import BundleTrackerFactory

    factory = BundleTrackerFactory(bundle_dir, overrides, providers=providers, threads=threads)
    return got10k_tracker(factory, name or Path(bundle_dir).name)


def offline_otb_experiment(root_dir: str | Path, version: int | str = 2015, result_dir: str | Path = "results",
                           report_dir: str | Path = "reports"):
    """The toolkit's ``ExperimentOTB`` on a local folder, without its download step.

    ``ExperimentOTB.__init__`` always asks its dataset to download missing
    sequences, which fails offline and on partial copies. This builds the same
    experiment on ``got10k.datasets.OTB(root_dir, version, download=False)``:
    only sequences of the official ``version`` list that exist under
    ``root_dir`` (``<name>/img/*.jpg`` + ``<name>/groundtruth*.txt``) are used.

    Returns:
        A ``got10k.experiments.ExperimentOTB`` (``run(tracker)``, ``report([names])``).
    """
    _require_got10k()
    import os

    from got10k.datasets import OTB
    from got10k.experiments import ExperimentOTB

    experiment = ExperimentOTB.__new__(ExperimentOTB)
    # The same attributes ExperimentOTB.__init__ sets (got10k 0.1.3), minus the download.
    experiment.dataset = OTB(str(root_dir), version, download=False)
    experiment.result_dir = os.path.join(str(result_dir), "OTB" + str(version))
    experiment.report_dir = os.path.join(str(report_dir), "OTB" + str(version))
    experiment.nbins_iou = 21
    experiment.nbins_ce = 51
    return experiment


def _repetition_files(folder: Path, name: str) -> list[Path]:
    # ExperimentGOT10k writes <seq>_001.txt, _002.txt ... per repetition (and <seq>_time.txt beside them).
    pattern = re.compile(re.escape(name) + r"_(\d+)\.txt")
    found = [(int(m.group(1)), p) for p in folder.glob("*.txt") if (m := pattern.fullmatch(p.name))]
    return [p for _, p in sorted(found)]


def read_toolkit_runs(tracker_dir: str | Path, sequences: Iterable[Sequence]) -> dict[str, np.ndarray]:
    """Read a toolkit tracker's result files, in either layout the toolkit writes.

    * OTB layout (``ExperimentOTB``): ``<tracker_dir>/<sequence>.txt``;
    * GOT-10k layout (``ExperimentGOT10k``): ``<tracker_dir>/<sequence>/<sequence>_001.txt``,
      ``_002.txt`` ... one file per repetition.

    Returns:
        Sequence name → ``[R, T, 4]`` boxes (``R = 1`` for the OTB layout).

    Raises:
        FileNotFoundError: naming the first sequence with no result file.
        ValueError: if a file's row count differs from the sequence length.
    """
    out = {}
    for seq in sequences:
        flat = Path(tracker_dir) / f"{seq.name}.txt"
        files = [flat] if flat.is_file() else _repetition_files(Path(tracker_dir) / seq.name, seq.name)
        if not files:
            raise FileNotFoundError(f"{tracker_dir}: no toolkit result for sequence {seq.name!r} "
                                    f"(looked for {flat.name} and {seq.name}/{seq.name}_001.txt)")
        runs = []
        for path in files:
            boxes = np.loadtxt(path, delimiter=",", ndmin=2)
            if boxes.shape != (len(seq), 4):
                raise ValueError(f"{path}: {boxes.shape} boxes for a {len(seq)}-frame sequence")
            runs.append(boxes)
        out[seq.name] = np.stack(runs)
    return out


def read_toolkit_results(tracker_dir: str | Path, sequences: Iterable[Sequence]) -> dict[str, np.ndarray]:
    """The first run of each sequence from :func:`read_toolkit_runs` (either layout).

    Returns:
        Sequence name → ``[T, 4]`` boxes.
    """
    return {name: runs[0] for name, runs in read_toolkit_runs(tracker_dir, sequences).items()}


def read_toolkit_times(tracker_dir: str | Path, sequences: Iterable[Sequence]) -> dict[str, np.ndarray]:
    """Per-frame tracking times of the GOT-10k layout (``<tracker_dir>/<seq>/<seq>_time.txt``).

    Returns:
        Sequence name → ``[T]`` or ``[T, R]`` seconds (one column per repetition),
        for the sequences that have a time file.
    """
    out = {}
    for seq in sequences:
        path = Path(tracker_dir) / seq.name / f"{seq.name}_time.txt"
        if path.is_file():
            out[seq.name] = np.loadtxt(path, delimiter=",", ndmin=1)
    return out


def score_toolkit_results(tracker_dir: str | Path, sequences: Iterable[Sequence],
                          protocol: Literal["ope", "got10k"] = "ope",
                          image_sizes: Mapping[str, tuple[int, int]] | None = None):
    """siamtrack's metrics of a toolkit result folder (OTB or GOT-10k layout, :func:`read_toolkit_runs`).

    Args:
        tracker_dir: ``<result_dir>/<experiment>/<tracker name>`` as the toolkit
            writes it (``results/OTB2015/<name>`` or ``results/GOT-10k/<name>``).
        sequences: The sequences those results are for (their ground truth).
        protocol: ``"ope"``: the one-pass metrics (``ExperimentOTB``'s numbers)
            of each sequence's first run; ``"got10k"``: the GOT-10k protocol
            (``ExperimentGOT10k``'s numbers) over every run, with the toolkit's
            speed from the ``_time.txt`` files when present.
        image_sizes: ``got10k`` only: sequence name → ``(W, H)``; default the
            size of each sequence's frame 0.

    Returns:
        ``(aggregate, per-sequence metrics)``: :class:`AggregateMetrics` and
        :class:`SequenceMetrics` for ``ope``, :class:`Got10kMetrics` and
        :class:`Got10kSequenceMetrics` for ``got10k``.
    """
    sequences = list(sequences)
    runs = read_toolkit_runs(tracker_dir, sequences)
    if protocol == "ope":
        per_seq = [evaluate_sequence(runs[s.name][0], s.boxes, name=s.name, attributes=s.attributes)
                   for s in sequences]
        return aggregate(per_seq), per_seq
    if protocol != "got10k":
        raise ValueError(f"protocol must be 'ope' or 'got10k', got {protocol!r}")
    sizes = dict(image_sizes or {})
    got: list[Got10kSequenceMetrics] = []
    for s in sequences:
        if s.name not in sizes:
            frame = s.frame(0)
            sizes[s.name] = (frame.shape[1], frame.shape[0])
        got.append(evaluate_got10k_sequence(runs[s.name], s.boxes, sizes[s.name], name=s.name))
    times = read_toolkit_times(tracker_dir, sequences)
    result: Got10kMetrics = aggregate_got10k(got, frame_times=list(times.values()) if times else None)
    return result, got


def _calc_iou_numpy2(self, boxes, anno, bound, burnin=False):
    """``ExperimentVOT._calc_iou`` of got10k 0.1.3 with a scalar per frame (its own builds a ragged array)."""
    from got10k.utils.metrics import poly_iou

    if burnin:  # as the toolkit: burnin frames from every initialisation (code 1) become "no box"
        boxes = list(boxes)
        for i in [i for i, box in enumerate(boxes) if box == [1.0]]:
            boxes[i:i + self.burnin] = [[0]] * self.burnin
    return np.array([float(poly_iou(np.array(a), b, bound)[0]) if len(a) > 1 else np.nan
                     for a, b in zip(boxes, anno)])


@contextlib.contextmanager
def toolkit_numpy2_shim() -> Iterator[None]:
    """Let got10k 0.1.3's ``ExperimentVOT`` run and report under numpy >= 2, for the ``with`` block only.

    Two fixes, both undone on exit: ``numpy.NaN`` (removed in numpy 2, used by
    ``run_supervised`` / ``run_realtime`` after a failure) is aliased to
    ``numpy.nan``; ``ExperimentVOT._calc_iou`` is replaced by the same
    computation returning one float per frame (the toolkit's stacks length-1
    arrays with NaN scalars, a ragged array numpy >= 1.24 refuses). Nothing
    else of the toolkit changes::

        with toolkit_numpy2_shim():
            experiment = ExperimentVOT("data/vot2018", version=2018, experiments="supervised")
            experiment.run(got10k_tracker_from_bundle("exported/demo"))
            experiment.report(["demo"])

    Raises:
        ImportError: if ``got10k`` is not installed.
    """
    _require_got10k()
    from got10k.experiments.vot import ExperimentVOT

    had_nan = "NaN" in np.__dict__
    original = ExperimentVOT.__dict__["_calc_iou"]
    if not had_nan:
        np.NaN = np.nan
    ExperimentVOT._calc_iou = _calc_iou_numpy2
    try:
        yield
    finally:
        ExperimentVOT._calc_iou = original
        if not had_nan:
            del np.NaN
