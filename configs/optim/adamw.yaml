# AdamW, lr log-spaced 1e-3 -> 1e-4 over the run: siamtrack-train optim=adamw
# Decoupled weight decay on conv/linear weights only, as for SGD; torch's default betas. The demo's
# optimiser (experiment=demo): a 400-step SiamFC from scratch learns far more with it than with SGD
# (measurements in configs/experiment/demo.yaml). Not for SiamRPN: a 300-step SiamRPN on a
# transferred SiamFC backbone reached val top-1 IoU 0.50 with it vs 0.56 with SGD + clip.
_target_: torch.optim.AdamW
_partial_: true
lr: 1.0e-3
weight_decay: 1.0e-2
lr_end: 1.0e-4      # not an optimiser argument: the rate the schedule reaches at the end of the run
