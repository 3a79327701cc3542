"""Export trained networks to ONNX bundles for the runtime, with parity checks."""
