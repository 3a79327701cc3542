# The runtime's default backend: template.onnx and search.onnx on onnxruntime
# (siamtrack/runtime/backends/onnxruntime.py). Its options are the app's threads= and providers=.
name: onnxruntime
