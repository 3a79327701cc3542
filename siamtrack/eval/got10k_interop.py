"""GOT-10k toolkit interop: siamtrack trackers as ``got10k.trackers.Tracker``, and toolkit results scored here.

The official toolkit (``pip install got10k``; optional, imported only inside
these functions) drives a tracker through ``init(image, box)`` /
``update(image) -> box`` with **PIL RGB images**; siamtrack trackers take
``[H, W, 3]`` uint8 **BGR** arrays and return ``(box, score)``.
:func:`got10k_tracker` adapts one to the other, so the toolkit's experiments
(``ExperimentGOT10k``, ``ExperimentOTB``, ``ExperimentVOT`` ...) run siamtrack
bundles unchanged::

    from got10k.experiments import ExperimentGOT10k
    from siamtrack.eval.got10k_interop import got10k_tracker_from_bundle

    tracker = got10k_tracker_from_bundle("exported/demo")
    experiment = ExperimentGOT10k("data/GOT-10k", subset="val")
    experiment.run(tracker)
    experiment.report([tracker.name])

Box conventions agree: both sides use ``(x, y, w, h)`` with a continuous IoU
(no ``+1``). The toolkit's centre is ``x + (w − 1) / 2`` and siamtrack's
``x + w / 2``, but centre *errors* are identical (the offsets cancel), so
:func:`score_toolkit_results` reproduces the toolkit's OTB success score,
precision score and success rate on the same result files (checked by
``tests/test_got10k_interop.py``).
"""

from __future__ import annotations

import functools
from pathlib import Path
from typing import Any, Callable, Iterable, Mapping

import numpy as np

from siamtrack.data.sequence import Sequence
from siamtrack.eval.metrics import AggregateMetrics, SequenceMetrics, aggregate, evaluate_sequence

__all__ = ["pil_to_bgr", "got10k_tracker", "got10k_tracker_from_bundle", "offline_otb_experiment",
           "read_toolkit_results", "score_toolkit_results"]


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


def read_toolkit_results(tracker_dir: str | Path, sequences: Iterable[Sequence]) -> dict[str, np.ndarray]:
    """Read a toolkit tracker's OTB-style result files (``<tracker_dir>/<sequence>.txt``).

    Returns:
        Sequence name → ``[T, 4]`` boxes.

    Raises:
        FileNotFoundError: naming the first missing file.
        ValueError: if a file's row count differs from the sequence length.
    """
    out = {}
    for seq in sequences:
        path = Path(tracker_dir) / f"{seq.name}.txt"
        if not path.is_file():
            raise FileNotFoundError(f"{path}: no toolkit result for sequence {seq.name!r}")
        boxes = np.loadtxt(path, delimiter=",", ndmin=2)
        if boxes.shape != (len(seq), 4):
            raise ValueError(f"{path}: {boxes.shape} boxes for a {len(seq)}-frame sequence")
        out[seq.name] = boxes
    return out


def score_toolkit_results(tracker_dir: str | Path, sequences: Iterable[Sequence]) -> tuple[AggregateMetrics,
                                                                                          list[SequenceMetrics]]:
    """siamtrack's one-pass metrics of a toolkit result folder.

    Args:
        tracker_dir: ``<result_dir>/<experiment>/<tracker name>`` as the toolkit writes it.
        sequences: The sequences those results are for (their ground truth).

    Returns:
        ``(aggregate, per-sequence metrics)``.
    """
    sequences = list(sequences)
    boxes = read_toolkit_results(tracker_dir, sequences)
    per_seq = [evaluate_sequence(boxes[s.name], s.boxes, name=s.name, attributes=s.attributes) for s in sequences]
    return aggregate(per_seq), per_seq
