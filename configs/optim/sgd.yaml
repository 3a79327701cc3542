# SiamFC's optimiser: SGD, momentum 0.9, weight decay 5e-4, lr log-spaced 1e-2 -> 1e-5 over the run
# (the decay is configs/schedule/exponential.yaml). Any torch.optim class fits here: the trainer
# calls it with two parameter groups, conv/linear weights (ndim > 1) with this weight decay and
# biases / BatchNorm parameters with none, once per optimiser of the task.
_target_: torch.optim.SGD
_partial_: true
lr: 1.0e-2
momentum: 0.9
weight_decay: 5.0e-4
lr_end: 1.0e-5      # not an optimiser argument: the rate the schedule reaches at the end of the run
