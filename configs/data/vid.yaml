# ILSVRC VID: <root>/Annotations/VID/{train,val}/**/*.xml + <root>/Data/VID/{train,val}/**/*.JPEG
#   siamtrack-train data=vid data.root=/data/ILSVRC2015           (validation reads the val split; data.val=null to skip)
# Everything but the reader's name comes from _base/tracking.yaml (keys, pairs) and _base/val_split.yaml.
defaults:
  - _base/tracking@_here_
  - _base/val_split@val
  - _self_
train:
  layout: vid
