# SiamFC schedule: SGD, momentum 0.9, lr log-spaced 1e-2 -> 1e-5 over the run.
name: sgd
lr: 1.0e-2
lr_end: 1.0e-5
momentum: 0.9
weight_decay: 5.0e-4
