# SiamRPN++ on ResNet-50: pysot's siamrpn_r50_l234_dwxcorr (pysot's resnet_atrous layout: padding-0 stem,
# 3x3 downsample convs, layer3/4 dilated to stride 8; layers 2/3/4 through 1x1 adjust layers to 256
# channels, each into a depth-wise RPN, averaged with learned softmax weights).
#   siamtrack-train model=siamrpnpp_r50 model.net.backbone.pretrained=<pysot's pretrained_models/resnet50.model>
# Without a weights file it starts from random weights. pysot's trained models import with
# siamtrack-import source=pysot (no training).
family: siamrpnpp_r50
net:
  _target_: siamtrack.models.siamrpn.SiamRPN
  backbone:
    _target_: siamtrack.models.backbones.pysot_nets.PysotResNet50
    last_layer: layer4
    width: 1.0
    pretrained: null          # a weights file in pysot's layout
    bn_eval: true
    imagenet_input: true      # pysot itself feeds raw pixels; ImageNet weights expect normalised RGB
  layers: [layer2, layer3, layer4]
  neck:
    _target_: siamtrack.models.necks.AdjustNeck
    _partial_: true
    out_channels: 256
    template_crop: 7
  head:
    _target_: siamtrack.models.rpn.MultiRPN
    _partial_: true
    hidden: null
    weighted: true            # pysot's r50 config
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
    max_pos: 16
    num_samples: 64
    neg_pair_samples: 16
    neg_pair_radius: 3
    best_positive: true
  reg_weight: 1.2
  reg_loss: l1
  sigma: 3.0
  positive_weighting: pair
  family: ${model.family}
hooks:
  freeze_backbone:            # pysot: backbone frozen for 10 of 20 epochs, then layer2-4 at 0.1x
    _target_: siamtrack.engine.hooks.FreezeBackbone
    steps: 0
    layers: null
    train_layers: null        # null: after `steps` the whole backbone trains (pysot: [layer2, layer3, layer4])
    lr_factor: 0.1
input:
  layout: NCHW
  colour_order: BGR
  range: [0, 255]
  mean: [0.0, 0.0, 0.0]
  std: [1.0, 1.0, 1.0]
tracker:                      # pysot's siamrpn_r50_l234_dwxcorr
  penalty_k: 0.05
  window_influence: 0.42
  lr: 0.38
  min_size: 10.0
  top_k: 5
  nms_iou: 0.5
  template_rate: 0.0
