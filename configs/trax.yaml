# siamtrack-trax: serve an exported bundle as a TraX tracker (VOT toolkit, trackers.ini: protocol = trax).
#   siamtrack-trax bundle=/abs/path/exported/<name>
# Needs the trax extra (pip install 'siamtrack[trax]'); runs on the torch-free runtime.
# stdout carries the TraX protocol, so Hydra writes no files and logs to stderr only.

plugins: []         # your own modules, imported first: their parts, readers, hooks, backends and baselines
                    # (siamtrack/plugins.py); their YAML via hydra.searchpath=[file://DIR] (docs/extending.md)
bundle: ???          # folder with bundle.json + ONNX files; absolute (the VOT toolkit runs trackers in a temp folder)
multiobject: false   # announce multi-object support: one tracker per initial object, sharing one session pair
name: null           # tracker name announced to the client (null: the bundle folder's name)
threads: null        # onnxruntime intra-op threads (null: onnxruntime default)
providers: null      # onnxruntime execution providers, e.g. [CUDAExecutionProvider, CPUExecutionProvider]
max_message_mb: 256  # a larger client message ends the session (status 1): no TraX frame is that big
message_timeout_s: 60  # silence in the middle of a client message that ends the session (status 1)

defaults:
  - backend: onnxruntime   # backend=<name>: configs/backend/<name>.yaml (onnxruntime | torch | a plugin's)
  - override hydra/job_logging: none
  - override hydra/hydra_logging: none
  - _self_

hydra:
  run:
    dir: .           # nothing is written there (no output_subdir, no log file)
  output_subdir: null
  job:
    chdir: false
  job_logging:
    formatters:
      plain:
        format: "siamtrack-trax: %(message)s"
    handlers:
      stderr:
        class: logging.StreamHandler
        formatter: plain
        stream: ext://sys.stderr
    root:
      level: INFO
      handlers: [stderr]
