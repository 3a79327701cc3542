# @package _global_
# The README's demo: a quarter-width SiamFC trained for about 4.5 minutes on 2 CPU cores, half its pairs
# procedural and half objects cut from the train split of scikit-image's photos (data=images).
#
# Chosen on validation suites only (synthetic benchmark v1 and v2 seed 3, 12 clips x 60 frames each; the
# photo benchmark's val split seed 3, 24 clips x 50 frames), 2 training seeds per option, every option
# given the same ~5 minutes of training on the project's 2-core AMD EPYC (issue 24 note). One-pass AUC,
# mean of the seeds (per-clip paired bootstrap 95 % interval vs the first row):
#                                        syn v1   syn v2   photos val
#   width 0.5, search 255, procedural    0.595    0.564    0.471          (320 steps)
#   width 0.25, search 191, procedural   0.587    0.505    0.465          (800 steps)
#   width 0.25, search 191, mix (chosen) 0.594    0.549    0.483          (800 steps)
#                                        -0.001 [-0.070, +0.079], -0.015 [-0.041, +0.010], +0.012 [-0.038, +0.067]
#   NCC / MIL                            0.489 / 0.522   0.429 / 0.445   0.447 / 0.477
# All three are inside each other's noise; the quarter width tracks at 32 fps on 2 cores instead of 13.5
# (3 scales of a 255 search crop), which the shipped bundle needs (>= 25 fps) and which leaves the demo
# time to evaluate on both benchmarks, and the mix is the better of the two at that width on every suite.
# Steps, chosen with the width, crops and data fixed (2 seeds each; the suites above plus the same three at
# seed 4, 96 clips in all; trainer.threads=auto): 800 -> 1600 steps +0.018 [+0.001, +0.038] AUC over the 96
# clips (photos +0.010 [-0.016, +0.040]); 2000 steps +0.001 more. 1600 steps take ~4.4 min on a family 25 EPYC.
# Tracker: online template update (tracker.template_rate, T <- (1 - r) T + r phi(z_t)), chosen last on the
# same 96 validation clips with the 1600-step bundles of both seeds, nothing else changed; mean AUC:
#   rate 0: 0.478   0.02: 0.493   0.03: 0.496   0.05 (chosen, highest): 0.502, +0.024 [+0.010, +0.038] over 0
#   (photos 48 clips +0.032 [+0.013, +0.055], synthetic 48 +0.015 [-0.003, +0.033]).
# Training crops are 191 px (search region the exemplar plus 32 px margins of motion): ~0.34 s/step
# instead of 0.6 at 255; export still builds the 255 px tracking graph (siamtrack-export search_size).
#
# Optimiser: AdamW, lr 1e-3 -> 1e-4, not SGD's 1e-2 -> 1e-5 (SiamFC's 50-epoch schedule, which spends
# most of a short run at a rate too small to learn). SGD -> AdamW at width 0.5, 400 steps, training
# seeds 0 / 1 / 2: held-out validation peak error 13.0 / 9.5 / 10.2 -> 9.9 / 8.6 / 8.3 px (issue 4 note).
# Precision: fp32 + channels_last is fastest on AVX2-only CPUs (bf16 autocast is ~9x slower without
# native bf16 instructions).
defaults:
  - override /data: mix
  - override /optim: adamw
run_name: demo
data:
  search_size: 191
  images_root: skimage:train  # never the eval split (siamtrack.data.photos.PHOTO_SPLITS; refused for training)
model:
  net:
    backbone:
      width: 0.25
  tracker:
    template_rate: 0.05
trainer:
  max_steps: 1600
  precision: fp32
  channels_last: true
  val_every: 400
  ckpt_every: 200
  images_every: 400
