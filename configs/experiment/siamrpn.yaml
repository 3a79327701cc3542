# @package _global_
# SiamRPN's training recipe on the synthetic generator:  siamtrack-train experiment=siamrpn
#   [trainer.init_from=runs/<siamfc run>/checkpoints/step_XXXXXXXX.pt  model.hooks.freeze_backbone.steps=100]
# (scripts/compare_rpn_siamfc.py measures it against SiamFC.)
defaults:
  - override /model: siamrpn
data:
  train:
    shift: 64.0                         # targets well off-centre, so the classifier must localise (pysot: 64)
    scale: {prob: 0.8, strength: 0.25}  # stronger size and shape changes between the frames than SiamFC's
    aspect: {prob: 1.0, strength: 0.25} # default, so the regression sees sizes to learn
    swap_prob: 0.5                      # target poses trade frames in half the pairs: no mean size
                                        # change for the regression to learn (it was +2 %, and a
                                        # tracker compounds it every frame)
model:
  task:
    assign:                   # every anchor labelled: the balanced loss needs no subsampling, and
      max_pos: 1000           # dense labels learn faster from scratch than pysot's 16 of 64
      num_samples: 100000
      neg_iou: 0.6            # no ignore band: with 0.3 the square anchor on a 2:1 or 3:1 target
                              # (IoU 0.55, 0.40) is never a negative, so nothing teaches the classifier
                              # aspect (300 steps: aspect-clip IoU 0.360 -> 0.379)
      best_positive: true     # a target no anchor fits to 0.6 (27 % of this recipe's positive pairs) gets
                              # its best anchor positive instead of being all background; without it the
                              # classifier scores a target ~2x off the anchor size near 0, so the tracker
                              # cannot follow a shrinking target (300 steps, aspect clips of
                              # benchmark seeds 2-3: 0.381 -> 0.435)
    positive_weighting: pair  # every pair's positives weigh the same (pysot's regression normalisation),
                              # so pairs whose target fits few anchors (extreme aspect, size off the
                              # anchor) count as much as easy ones. 1200 steps after the 300-step SiamFC
                              # stage: val top-1 IoU 0.690 -> 0.708, aspect-clip mean IoU on tuning
                              # benchmark seeds 6-7 0.536 -> 0.546 (SiamFC 0.523); held-out seeds
                              # 0-5, 8-11 (107 clips) SiamRPN 0.523 vs SiamFC 0.510
optim:
  lr_end: 1.0e-3              # the default 1e-5 stalls the RPN loss after ~200 steps
trainer:
  grad_clip: 5.0              # the loss diverged without one at the higher final lr
