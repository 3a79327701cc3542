# Coarse-fine fusion (ALTO thesis §3.2.2, eq. 3.8): AlexNet embeddings at stride 4 (conv2) and
# stride 8 (conv5), one correlation head each (33x33 and 17x17 maps for 127/255), trained jointly
# and fused in the search graph on the stride-4 grid (bundle: total_stride 4, response_size 33).
#   siamtrack-train model=fusion
family: fusion
net:
  _target_: siamtrack.models.fusion.SiamFusion
  backbone:
    _target_: siamtrack.models.backbones.alexnet.AlexNet
    width: 1.0
  shallow_head:             # on conv2: post-ReLU, 25x25 kernels, so a ~10x larger raw correlation
    _target_: siamtrack.models.heads.XCorr
    out_scale: 1.0e-4
    learn_bias: true
    fft_in_training: true   # the grouped 25x25 conv's backward is ~10x slower on CPU than the FFT
  deep_head:                # on conv5, as SiamFC
    _target_: siamtrack.models.heads.XCorr
    out_scale: 0.001
    learn_bias: true
  layers: null              # null: the backbone's last two feature_info entries (conv2, conv5)
  weights: [0.5, 0.5]       # fusion weights (shallow, deep) on the logit maps, in the exported graph
task:
  _target_: siamtrack.engine.tasks.scoremap.FusionTask
  _partial_: true
  radius: 16.0              # same R in pixels: 4|u-c| <= R on the stride-4 map, 8|u-c| <= R on stride 8
  loss_weights: [1.0, 1.0]  # (shallow, deep) weights of the two balanced losses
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
  response_up: 8            # 33 x 8 = 264 cells of 0.5 crop px, the same resolution as SiamFC's 17 x 16
  min_scale: 0.2
  max_scale: 5.0
