"""Feature extractors that publish their geometry (channels, stride, output size)."""

from siamtrack.models.backbones.base import Backbone, FeatureInfo

__all__ = ["Backbone", "FeatureInfo"]
