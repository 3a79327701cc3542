# SiamRPN (Li et al. 2018): AlexNet Siamese features + region-proposal head.
#   siamtrack-train experiment=siamrpn   (this model + its data and optimiser recipe)
# The recipe widens the search-crop shift (pysot: 64 px) so targets appear off-centre and the
# classifier must localise; the data group's defaults (8 px) are SiamFC's setting.
family: siamrpn
net:
  _target_: siamtrack.models.siamrpn.SiamRPN
  backbone:
    _target_: siamtrack.models.backbones.alexnet.AlexNet
    width: 1.0            # 2.0 gives SiamRPN's wider AlexNet (192/512/768/768/512 channels)
  head:
    _target_: siamtrack.models.rpn.UpChannelRPN   # or siamtrack.models.rpn.DepthwiseRPN (SiamRPN++; half
                          # width, 1200 steps of experiment=siamrpn: aspect-clip IoU 0.393 vs 0.531 here)
    _partial_: true       # SiamRPN passes in_channels and num_anchors from the backbone and anchors
    hidden: null          # channels C' of the correlated features (null: the backbone's)
  anchors:
    _target_: siamtrack.targets.anchors.AnchorGenerator
    stride: 8             # must equal the backbone's total stride
    ratios: [0.33, 0.5, 1.0, 2.0, 3.0]   # h / w
    scales: [8.0]         # in units of stride: base area 64^2 ([5.657, 8, 11.314] measured worse at
                          # 1200 steps: aspect-clip IoU 0.498 vs 0.558, benchmark seeds 0-3)
    rounding: exact       # exact: w = stride*scale/sqrt(ratio) | pysot: pysot's integer shapes
                          # (int(sqrt(stride^2/ratio)), int(ws*ratio)) * scale, as its weights expect
task:
  _target_: siamtrack.engine.tasks.rpn.RPNTask
  _partial_: true
  assign:
    _target_: siamtrack.targets.anchors.AssignConfig
    pos_iou: 0.6          # IoU > 0.6: positive
    neg_iou: 0.3          # IoU < 0.3: negative; in between: ignored
    max_pos: 48           # positives sampled per pair (pysot: 16 of 64; denser sampling learns
    num_samples: 256      # much faster from scratch: val top-1 IoU 0.45 vs 0.30 after 300 steps;
                          # experiment=siamrpn labels every anchor: 0.49)
    neg_pair_samples: 16  # negatives per negative pair (batch["negative"])
    neg_pair_radius: 3    # ... drawn within this many cells of the projected target
    best_positive: false  # also the best-overlapping anchor of each target (Faster R-CNN); without it
                          # a target no anchor fits to pos_iou has no positive (experiment=siamrpn: true)
  reg_weight: 1.2         # lambda in L = L_cls + lambda * L_reg
  reg_loss: smooth_l1     # smooth_l1 (eq. 13) | l1 (pysot)
  sigma: 3.0              # smooth-L1 sigma: quadratic for |x| < 1 / sigma^2
  positive_weighting: batch  # batch: every positive anchor weighs the same | pair: every pair's
                          # positives weigh the same in total (pysot's regression normalisation)
  family: ${model.family}
# Training hooks of this family's recipe (LR warm-up: schedule.warmup_steps / schedule.warmup_start).
hooks:
  freeze_backbone:        # pysot's staged training: the backbone frozen first (useful with pretrained weights)
    _target_: siamtrack.engine.hooks.FreezeBackbone
    steps: 0              # steps with the layers frozen (0: none)
    layers: null          # backbone attributes, e.g. [conv1, conv2, conv3]; null: the whole backbone
# Written into the exported bundle; the runtime reads them from there.
input:
  layout: NCHW
  colour_order: BGR
  range: [0, 255]
  mean: [0.0, 0.0, 0.0]
  std: [1.0, 1.0, 1.0]
tracker:
  penalty_k: 0.04         # scale/aspect change penalty exp(-k (r_c s_c - 1)); pysot AlexNet: 0.16 at 287
  window_influence: 0.44  # cosine window weight; pysot AlexNet: 0.40 at 287
  lr: 0.4                 # size update rate, times penalty * score; pysot AlexNet: 0.30 at 287
  min_size: 10.0          # smallest box side in image pixels
  top_k: 5                # candidates returned by SiamRPNTracker.track (0: none)
  nms_iou: 0.5            # IoU threshold of the candidates' NMS
  template_rate: 0.0      # online template update T <- (1 - r) T + r phi(z_t); 0: the first frame's, as published
