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

or, with the one tracking loop (:func:`run_tracker`: per-frame callback,
early stop, timing, partial results when a frame fails)::

    run = run_tracker(load_tracker("exported/siamfc_alexnet"), frames, (x, y, w, h))
    run.boxes, run.scores, run.fps

``bundle.json`` is read as a typed, validated :class:`BundleMeta`
(:func:`load_bundle_meta`); ``load_tracker(..., backend="torch", model=net)``
runs the same tracker on a PyTorch model (the backend registry,
:mod:`siamtrack.runtime.backends`, imports torch only then).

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

from siamtrack.runtime.backends import Backend, backend_names, create_backend, register_backend
from siamtrack.runtime.backends.onnxruntime import OrtBackend
from siamtrack.runtime.bundle import FORMAT_VERSION, BundleError, BundleMeta, load_bundle_meta, sha256_file
from siamtrack.runtime.follow import PanTiltFollower, PIController
from siamtrack.runtime.frames import validate_frame
from siamtrack.runtime.loop import TrackingAborted, TrackRun, run_tracker
from siamtrack.runtime.median_flow import MedianFlow
from siamtrack.runtime.multi import MultiTargetConfig, MultiTargetController
from siamtrack.runtime.registry import (TRACKERS, Tracker, load_tracker, register_tracker, tracker_factory,
                                        tracker_from_backend)
from siamtrack.runtime.siamfc import ScoreMapTracker
from siamtrack.runtime.siamrpn import SiamRPNTracker

__all__ = [
    "FORMAT_VERSION",
    "Backend",
    "BundleError",
    "BundleMeta",
    "MedianFlow",
    "MultiTargetConfig",
    "MultiTargetController",
    "OrtBackend",
    "PIController",
    "PanTiltFollower",
    "ScoreMapTracker",
    "SiamRPNTracker",
    "TRACKERS",
    "TrackRun",
    "Tracker",
    "TrackingAborted",
    "backend_names",
    "create_backend",
    "load_bundle_meta",
    "load_tracker",
    "register_backend",
    "register_tracker",
    "run_tracker",
    "sha256_file",
    "tracker_factory",
    "tracker_from_backend",
    "validate_frame",
]
