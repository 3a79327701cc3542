# AdamW, lr log-spaced 1e-3 -> 1e-4 over the run: siamtrack-train optim=adamw
# Decoupled weight decay on conv/linear weights only, as for SGD. The demo's optimiser
# (experiment=demo): a 400-step SiamFC from scratch learns far more with it than with SGD
# (measurements in configs/experiment/demo.yaml). Not for SiamRPN: a 300-step SiamRPN on a
# transferred SiamFC backbone reached val top-1 IoU 0.50 with it vs 0.56 with SGD + clip
# (issue 6 note).
name: adamw
lr: 1.0e-3
lr_end: 1.0e-4
momentum: 0.9      # unused by AdamW (torch's default betas); kept so both share one schema
weight_decay: 1.0e-2
