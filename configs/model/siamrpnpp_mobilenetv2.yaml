# SiamRPN++ on MobileNetV2: pysot's siamrpn_mobilev2_l234_dwxcorr (its own MobileNetV2 layout, stride 8
# by dilation; layers 3/5/7 through 1x1 adjust layers to 256 channels, each into a depth-wise RPN,
# averaged). pysot runs width 1.4; the offline ImageNet weights are width 1.0, which is the default here:
#   siamtrack-weights fetch mobilenet_v2 && siamtrack-train model=siamrpnpp_mobilenetv2
# pysot's width: model.net.backbone.width=1.4 model.net.backbone.pretrained=null
# pysot's trained models import with siamtrack-import source=pysot (no training).
family: siamrpnpp_mobilenetv2
net:
  _target_: siamtrack.models.siamrpn.SiamRPN
  backbone:
    _target_: siamtrack.models.backbones.pysot_nets.PysotMobileNetV2
    width: 1.0
    last_layer: 7
    pretrained: mobilenet_v2  # ImageNet (tonylins' layout at width 1.0) or pysot's layout; null: random
    bn_eval: true
    imagenet_input: true      # pysot itself feeds raw pixels; ImageNet weights expect normalised RGB
  layers: [layer3, layer5, layer7]
  neck:
    _target_: siamtrack.models.necks.AdjustNeck
    _partial_: true
    out_channels: 256
    template_crop: 7          # pysot: the centre 7x7 of the 15x15 template map; 255 search -> 25x25
  head:
    _target_: siamtrack.models.rpn.MultiRPN
    _partial_: true
    hidden: null              # correlated channels per level (null: the level's own, as pysot)
    weighted: false           # pysot's current mobilev2 config: plain mean of the levels
  anchors:
    _target_: siamtrack.targets.anchors.AnchorGenerator
    stride: 8
    ratios: [0.33, 0.5, 1.0, 2.0, 3.0]
    scales: [8.0]
    rounding: exact
task:
  _target_: siamtrack.engine.tasks.rpn.RPNTask
  _partial_: true
  assign:
    _target_: siamtrack.targets.anchors.AssignConfig
    pos_iou: 0.6
    neg_iou: 0.3
    max_pos: 16               # pysot: 16 positives of 64 samples
    num_samples: 64
    neg_pair_samples: 16
    neg_pair_radius: 3
    best_positive: true
  reg_weight: 1.2
  reg_loss: l1                # pysot
  sigma: 3.0
  positive_weighting: pair    # pysot's regression normalisation
  family: ${model.family}
hooks:
  freeze_backbone:            # pysot: backbone frozen for 10 of 20 epochs, then layers 2-4 at 0.1x
    _target_: siamtrack.engine.hooks.FreezeBackbone
    steps: 0
    layers: null
    train_layers: []          # e.g. [layer3, layer4, layer5, layer6, layer7] with steps=<half the run>
    lr_factor: 0.1
input:
  layout: NCHW
  colour_order: BGR
  range: [0, 255]
  mean: [0.0, 0.0, 0.0]
  std: [1.0, 1.0, 1.0]
tracker:                      # pysot's siamrpn_mobilev2_l234_dwxcorr
  penalty_k: 0.04
  window_influence: 0.4
  lr: 0.5
  min_size: 10.0
  top_k: 5
  nms_iou: 0.5
  template_rate: 0.0
