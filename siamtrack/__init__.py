"""siamtrack: train Siamese visual object trackers and deploy them as ONNX bundles."""

__version__ = "0.1.0"
