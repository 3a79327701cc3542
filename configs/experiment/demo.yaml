# @package _global_
# The README's demo: SiamFC on ImageNet MobileNetV2 features (blocks 0-6, 32 channels at stride 8, frozen,
# BatchNorm in eval mode), a 1x1 adjust layer started as the identity and trained for about 80 s on 2 CPU
# cores with a small learning rate, on half procedural pairs and half objects cut from the train split of
# scikit-image's photos (data=mix). The template is never updated online.
#
# Chosen on validation suites only, camera footage among them (docs/recipes.md has the tables): synthetic v1, v2
# at seed 3 (12 clips x 60 frames each), the photo benchmark's val split seed 3 (24 x 50) and the real-video
# benchmark's val split (10 clips, 764 frames of camera footage). On the real clips these features, without
# any training, already beat every network siamtrack trained from random weights (the AlexNet bundles: 0.36
# and 0.42 there, against 0.52); what training adds on top is inside the noise at this budget (2 seeds), so
# the recipe keeps the layer that trains small and starts it where the untrained tracker is.
defaults:
  - override /model: siamfc_mobilenetv2
  - override /data: mix
  - override /optim: adamw
run_name: demo
data:
  search_size: 191            # training crops: the exemplar plus the labels' motion margin; export tracks at 255
  images_root: skimage:train  # never the eval split (siamtrack.data.photos.PHOTO_SPLITS; refused for training)
model:
  net:
    neck:
      out_channels: 32        # = the backbone's channels, so that it can start as the identity
      norm: false
      identity_init: true
      template_crop: 6        # centre 6x6 of the 16x16 template map
optim:
  lr: 1.0e-4                  # pretrained features: 1e-3 moved the adjust layer away from them (worse on real video)
  lr_end: 1.0e-5
trainer:
  max_steps: 400
  precision: fp32
  channels_last: true
  val_every: 200
  ckpt_every: 100
  images_every: 200
