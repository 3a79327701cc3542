max_steps: 3000
batch_size: 8
precision: fp32        # fp32 | bf16 | fp16 (CUDA only)
channels_last: false
num_workers: 1
threads: auto          # torch threads on a CPU: auto = cores - num_workers (>= 1), a number, or null (torch: all cores)
log_every: 10
val_every: 500
ckpt_every: 500
resume: null           # null | auto | path/to/step_XXXXXXXX.pt
init_from: null        # another run's checkpoint: its weights under init_prefixes start this run
init_prefixes: [backbone.]
grad_clip: null
device: auto           # auto | cpu | cuda | cuda:1
progress: true
images_every: 500
nonfinite: stop        # stop | skip (drop the step's update, count it)
max_nonfinite: 5       # with skip: stop after this many non-finite steps in a row
ema: null             # e.g. 0.999: validate and export an exponential moving average of the weights
hooks: []             # more hooks, each {_target_: a siamtrack.engine.hooks.Hook subclass, its arguments}
