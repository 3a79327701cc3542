# siamtrack-export: checkpoint -> bundle folder for the torch-free runtime.
#   siamtrack-export checkpoint=runs/demo/checkpoints/step_00000600.pt output=exported/demo
checkpoint: null     # a step_XXXXXXXX.pt written by siamtrack-train
output: exported/siamfc
search_size: 255     # search crop side at tracking time (training may use 239)
opset: 17
tolerance: 1.0e-4    # parity: max |onnx - torch| / max |torch| on every check
tracker: {}          # overrides of the bundle tracker settings, e.g. +tracker.window_influence=0.3 (unknown names fail)

hydra:
  run:
    dir: ${output}/.hydra_run
  output_subdir: null
  job:
    chdir: false
