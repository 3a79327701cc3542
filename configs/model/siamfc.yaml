# SiamFC (Bertinetto et al. 2016): AlexNet embedding + cross-correlation head.
family: siamfc
net:
  _target_: siamtrack.models.siamfc.SiamFC
  backbone:
    _target_: siamtrack.models.backbones.alexnet.AlexNet
    width: 1.0
  head:
    _target_: siamtrack.models.heads.XCorr
    out_scale: 0.001
    learn_bias: true
task:
  _target_: siamtrack.engine.tasks.scoremap.ScoreMapTask
  _partial_: true
  radius: 16.0          # positive radius in search-crop pixels (2 cells at stride 8)
  family: ${model.family}
# Written into the exported bundle; the runtime reads them from there.
input:
  layout: NCHW
  colour_order: BGR
  range: [0, 255]
  mean: [0.0, 0.0, 0.0]
  std: [1.0, 1.0, 1.0]
tracker:
  scale_num: 3
  scale_step: 1.0375
  scale_penalty: 0.9745
  scale_lr: 0.59
  window_influence: 0.176
  template_rate: 0.0       # online template update T <- (1 - r) T + r phi(z_t); 0: the first frame's, as published
  response_up: 16
  min_scale: 0.2
  max_scale: 5.0
