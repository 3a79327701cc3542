# OTB-style / generic folders: <root>/<seq>/img/*.jpg (or frames in <seq>/) + groundtruth_rect.txt or groundtruth.txt
#   siamtrack-train data=otb data.root=/data/my_videos           (validation: held-out synthetic pairs)
# Everything but the reader's name comes from _base/tracking.yaml (keys, pairs) and _base/val_synthetic.yaml.
defaults:
  - _base/tracking@_here_
  - _base/val_synthetic@val
  - _self_
train:
  layout: otb
