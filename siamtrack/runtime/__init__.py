"""Torch-free online tracking on exported bundles (numpy, cv2, onnxruntime only).

Nothing under this package may import torch, directly or through another
siamtrack module: deployment targets install only numpy, opencv and
onnxruntime. ``tests/test_runtime.py`` checks this in a subprocess.

Typical use::

    from siamtrack.runtime import load_tracker
    tracker = load_tracker("exported/siamfc_alexnet")
    tracker.init(frame0, (x, y, w, h))
    for frame in frames:
        box, score = tracker.update(frame)

Several targets at once (one tracker and Kalman filter each, see
:mod:`siamtrack.runtime.multi`) and pan/tilt follow control
(:mod:`siamtrack.runtime.follow`)::

    controller = MultiTargetController(lambda: load_tracker("exported/siamfc_alexnet"))
    controller.init(frame0, [(x0, y0, w0, h0), (x1, y1, w1, h1)])
    follower = PanTiltFollower(focal=800.0, image_size=(640, 480))
    for frame in frames:
        states = controller.update(frame)
        if states[0].tracked:
            command = follower.step_box(states[0].box)  # pan/tilt rates
"""

from __future__ import annotations

from pathlib import Path
from typing import Sequence

from siamtrack.runtime.backend import Backend, OrtBackend
from siamtrack.runtime.bundle import FORMAT_VERSION, BundleError, load_bundle_meta, sha256_file
from siamtrack.runtime.follow import PanTiltFollower, PIController
from siamtrack.runtime.frames import validate_frame
from siamtrack.runtime.median_flow import MedianFlow
from siamtrack.runtime.multi import MultiTargetConfig, MultiTargetController
from siamtrack.runtime.registry import TRACKERS, Tracker, register_tracker, tracker_from_backend
from siamtrack.runtime.siamfc import ScoreMapTracker

__all__ = [
    "FORMAT_VERSION",
    "Backend",
    "BundleError",
    "MedianFlow",
    "MultiTargetConfig",
    "MultiTargetController",
    "OrtBackend",
    "PIController",
    "PanTiltFollower",
    "ScoreMapTracker",
    "TRACKERS",
    "Tracker",
    "load_bundle_meta",
    "load_tracker",
    "register_tracker",
    "sha256_file",
    "tracker_from_backend",
    "validate_frame",
]


def load_tracker(bundle_dir: str | Path, providers: Sequence[str] | None = None,
                 threads: int | None = None) -> Tracker:
    """Verify a bundle and build its tracker on onnxruntime.

    Args:
        bundle_dir: Folder with ``bundle.json`` and the ONNX files.
        providers: onnxruntime execution providers (default CPU).
        threads: ``intra_op_num_threads`` (``None``: onnxruntime's default).

    Returns:
        A tracker with ``init(frame, box)`` and ``update(frame) -> (box, score)``.

    Raises:
        BundleError: if the bundle fails verification or its head type is unknown.
    """
    meta = load_bundle_meta(bundle_dir)
    return tracker_from_backend(OrtBackend(bundle_dir, meta, providers=providers, threads=threads), meta)
