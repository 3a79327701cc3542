"""Classical (model-free) trackers and detectors, numpy + cv2 only (no torch, no ONNX model).

* :class:`KernelHOGTracker` (:mod:`.kernel_hog`): a kernelised correlation
  filter (KCF) on HOG features with a scale pyramid;
* :class:`FeatureFusionDetector` (:mod:`.feature_fusion`): HSV segmentation,
  contours and a weighted discriminant over shape (Hu moments), colour
  (hue-value histogram) and motion (constant-velocity Kalman prediction)
  features, driven by a NO_TARGET / FOUND / TRACKING / LOST state machine.

Both follow the tracker protocol of :mod:`siamtrack.runtime`:
``init(frame, box)`` then ``update(frame) -> (box, score)``, and are
registered as eval baselines (``kernel_hog``, ``feature_fusion``).
"""

from siamtrack.runtime.classical.feature_fusion import FeatureFusionDetector, HSVRange, TrackState
from siamtrack.runtime.classical.kernel_hog import KernelHOGTracker, hog_features

__all__ = ["FeatureFusionDetector", "HSVRange", "KernelHOGTracker", "TrackState", "hog_features"]
