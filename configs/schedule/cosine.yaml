# Half-cosine decay from optim.lr to optim.lr_end over trainer.max_steps:  siamtrack-train schedule=cosine
_target_: siamtrack.engine.schedules.cosine
_partial_: true           # the trainer passes total_steps (trainer.max_steps)
lr: ${optim.lr}
lr_end: ${optim.lr_end}
warmup_steps: 0           # steps of linear warm-up (0: none)
warmup_start: 0.1         # rate multiplier at step 0 of the warm-up
