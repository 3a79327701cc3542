# @package _global_
# The README's demo: a half-width SiamFC trained for a few minutes on 2 CPU cores.
# Measured on the project's 2-core AMD EPYC (AVX2, no AVX-512/AMX): fp32 + channels_last
# is fastest there (bf16 autocast is ~9x slower without native bf16 instructions).
run_name: demo
model:
  net:
    backbone:
      width: 0.5
trainer:
  max_steps: 400
  precision: fp32
  channels_last: true
  val_every: 200
  ckpt_every: 100
  images_every: 200
