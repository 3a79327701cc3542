# SiamResNet22 (SiamDW, Zhang & Peng 2019): SiamFC's head, labels and loss on a CIResNet-22 backbone.
#   siamtrack-train model=siamresnet22
# Deeper/wider variants are a config change, e.g. model.net.backbone.blocks=[3,6] model.net.backbone.width=1.5
family: siamresnet22
net:
  _target_: siamtrack.models.siamfc.SiamFC
  backbone:
    _target_: siamtrack.models.backbones.resnet22.CIResNet
    blocks: [3, 4]          # CIR units per stage (Table 3.1)
    planes: [64, 128]       # bottleneck widths; stage outputs are 4x (256, 512)
    stem_channels: 64
    width: 1.0              # multiplier on every channel count
  head:
    _target_: siamtrack.models.heads.XCorr
    # Fixed scale on the 512-channel correlation. SiamDW's 0.1 suits ImageNet-pretrained features;
    # trained from scratch (Kaiming init, BN) the raw correlation is ~1e4, so 0.1 would start with
    # saturated logits. 1e-4 starts them at O(1), like SiamFC's 0.001 on AlexNet.
    out_scale: 1.0e-4
    learn_bias: true
task:
  _target_: siamtrack.engine.tasks.scoremap.ScoreMapTask
  _partial_: true
  radius: 16.0              # positive radius in search-crop pixels (2 cells at stride 8)
  family: ${model.family}
# Written into the exported bundle; the runtime reads them from there.
input:
  layout: NCHW
  colour_order: BGR
  range: [0, 255]           # raw pixels, as SiamFC (the stem's BN absorbs the scale)
  mean: [0.0, 0.0, 0.0]
  std: [1.0, 1.0, 1.0]
# SiamFC's tracker settings, kept so the comparison isolates the backbone.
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
