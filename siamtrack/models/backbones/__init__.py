"""Feature extractors that publish their geometry (channels, stride, output size)."""

from siamtrack.models.backbones.base import Backbone, FeatureInfo, pretrained_records

__all__ = ["Backbone", "FeatureInfo", "pretrained_records"]
