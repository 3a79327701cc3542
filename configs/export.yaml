# siamtrack-export: checkpoint -> bundle folder for the torch-free runtime.
#   siamtrack-export checkpoint=runs/demo/checkpoints/step_00000400.pt output=exported/demo   (make demo's last)
#   siamtrack-export checkpoint=... output=exported/demo_int8 quantize=int8
#   siamtrack-export bundle=exported/demo output=exported/demo_wi03 +tracker.window_influence=0.3  (no checkpoint:
#       the graphs copied, the tracker settings replaced, source.retuned records them)
# Hydra writes nothing: a failed export must leave the output folder (and a bundle already in it) as it was.
defaults:
  - override hydra/job_logging: console   # messages on the console, no log file
  - override hydra/hydra_logging: none
  - _self_
plugins: []         # your own modules, imported first: their parts, readers, hooks, backends and baselines
                    # (siamtrack/plugins.py); their YAML via hydra.searchpath=[file://DIR] (docs/extending.md)
checkpoint: null     # a step_XXXXXXXX.pt written by siamtrack-train
bundle: null         # or an exported bundle to copy with new tracker settings (tracker below)
output: exported/siamfc
search_size: 255     # search crop side at tracking time (training may use 239)
opset: 17
tolerance: 1.0e-4    # parity: max |onnx - torch| / max |torch| on every check
quantize: null       # null (fp32) | int8: static QDQ quantization calibrated on synthetic pairs
quantize_options:    # siamtrack.export.quantize.QuantizeConfig
  calibration_pairs: 64
  check_pairs: 16
  per_channel: true
  reduce_range: false
  min_correlation: 0.98  # export fails if int8 responses correlate less with fp32 on held-out pairs
tracker: {}          # overrides of the bundle tracker settings, e.g. +tracker.window_influence=0.3 (unknown names and
                     # values the runtime would refuse fail before anything is written)
tracker_allow_new: false   # bundle=: accept tracker keys the bundle lacks but its tracker reads with a default
                           # (e.g. +tracker.template_rate=0.03 on a bundle exported before that key existed)

hydra:
  run:
    dir: .           # (see defaults) no .hydra/, no log file: messages go to the console only
  output_subdir: null
  job:
    chdir: false
