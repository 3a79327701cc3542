# @package _global_
# A shrunken run for tests: narrow network, small crops, a handful of steps.
model:
  net:
    backbone:
      width: 0.125
trainer:
  max_steps: 4
  batch_size: 2
  num_workers: 0
  log_every: 2
  val_every: 0
  ckpt_every: 2
  images_every: 0
  progress: false
  device: cpu
data:
  train:
    length: 64
    frame_size: [160, 160]
    target_size: [16.0, 40.0]
    clutter: [1, 3]
  val:
    length: 4
    frame_size: [160, 160]
    target_size: [16.0, 40.0]
    clutter: [1, 3]
