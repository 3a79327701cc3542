# @package _global_
# The README's demo: a half-width SiamFC trained for a few minutes on 2 CPU cores.
# Measured on the project's 2-core AMD EPYC (AVX2, no AVX-512/AMX): fp32 + channels_last
# is fastest there (bf16 autocast is ~9x slower without native bf16 instructions).
# AdamW, lr 1e-3 -> 1e-4, not SGD's 1e-2 -> 1e-5 (SiamFC's 50-epoch schedule, which spends
# most of 400 steps at a rate too small to learn). SGD -> AdamW, training seeds 0 / 1 / 2:
# held-out validation peak error 11.2 / 8.2 / 9.5 -> 6.5 / 5.0 / 4.7 px with the first generator,
# 13.0 / 9.5 / 10.2 -> 9.9 / 8.6 / 8.3 px with the full one. One-pass AUC, mean change over the
# generator x seed x renderer runs: +0.036 on 24 clips of benchmark seed 2 (all 12 runs higher,
# by 0.006 to 0.077), -0.010 on 12 clips of benchmark seed 1 (4 of 8 higher, -0.052 .. +0.043);
# the demo's own benchmark 0.393 -> 0.432 (issue 4 note). Training time unchanged.
defaults:
  - override /optim: adamw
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
