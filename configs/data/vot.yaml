# VOT-style folders: <root>/<seq>/color/*.jpg (or frames in <seq>/) + groundtruth.txt (rectangles or polygons)
#   siamtrack-train data=vot data.root=/data/vot2018              (validation: held-out synthetic pairs)
# Everything but the reader's name comes from _base/tracking.yaml (keys, pairs) and _base/val_synthetic.yaml.
defaults:
  - _base/tracking@_here_
  - _base/val_synthetic@val
  - _self_
train:
  layout: vot
