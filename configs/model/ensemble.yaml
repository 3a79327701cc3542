# Similarity / dissimilarity ensemble (ALTO thesis §3.2.1, eq. 3.7): two independent SiamFC nets,
# SN on SiamFC's labels and DN on the inverted labels; response r = tanh(SN/2) - tanh(DN/2) in [-2, 2].
#   siamtrack-train model=ensemble
family: ensemble
net:
  # SN and DN as two independently initialised nets of one architecture (the parts are factories).
  # For different architectures, target SiamEnsemble with explicit similarity/dissimilarity nets.
  _target_: siamtrack.models.ensemble.SiamEnsemble.twins
  backbone:
    _target_: siamtrack.models.backbones.alexnet.AlexNet
    _partial_: true
    width: 1.0
  head:                       # SN's head, as SiamFC
    _target_: siamtrack.models.heads.XCorr
    _partial_: true
    out_scale: 0.001
    learn_bias: true
  # DN's head has the opposite sign: at the target the correlation is close to the autocorrelation
  # |theta(z)|^2, the map's largest value, which DN must turn into its minimum.
  dissimilarity_head:
    _target_: siamtrack.models.heads.XCorr
    _partial_: true
    out_scale: -0.001
    learn_bias: true
task:
  _target_: siamtrack.engine.tasks.scoremap.EnsembleTask
  _partial_: true
  radius: 16.0
  separate_optimizers: true   # one SGD per net ("sn", "dn"), each on its own loss
  family: ${model.family}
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
