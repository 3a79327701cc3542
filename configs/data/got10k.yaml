# GOT-10k on disk: <root>/{train,val}/<seq>/00000001.jpg ... + groundtruth.txt, absence.label, cover.label
#   siamtrack-train data=got10k data.root=/data/GOT-10k        (validation reads <root>/val; data.val=null to skip)
# Everything but the reader's name comes from _base/tracking.yaml (keys, pairs) and _base/val_split.yaml.
defaults:
  - _base/tracking@_here_
  - _base/val_split@val
  - _self_
train:
  layout: got10k
