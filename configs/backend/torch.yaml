# The runtime's trackers on the PyTorch network of a training checkpoint instead of the bundle's graphs
# (siamtrack/export/torch_backend.py; needs the train extra): the parity reference of an export.
#   siamtrack-track backend=torch backend.checkpoint=runs/<run>/checkpoints/step_XXXXXXXX.pt bundle=... input=...
# The checkpoint goes through the safe loader: plain data, registered parts, its plugins named in plugins=[...].
name: torch
checkpoint: null   # a step_XXXXXXXX.pt of the run the bundle was exported from
