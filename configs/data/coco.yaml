# COCO instances (or any file in its format): still images with object boxes.
#   siamtrack-train data=coco data.root=/data/coco/train2017 \
#       data.annotations=/data/coco/annotations/instances_train2017.json
# Pairs: one object per item; exemplar and search are two augmentations of the same image (as DaSiamRPN and
# SiamRPN++ train on COCO/DET): the search crop shifted by up to +-shift crop px, stretched by +-stretch, its
# width stretched by up to 1+aspect_jitter, the pair mirrored with flip_prob, appearance effects per crop.
# Crowd and zero-size boxes are left out by the reader; too small / too large / extreme-aspect boxes by the
# thresholds below (counts logged at start-up). Validation: held-out synthetic pairs (_base/val_synthetic.yaml).
defaults:
  - _base/val_synthetic@val
  - _self_
seed: 0
val_seed: 1000003
root: null            # required: data.root=<image folder>; file_name in the JSON is relative to it
annotations: null     # required: data.annotations=<instances.json>
exemplar_size: 127
search_size: 255
context: 0.5
min_size: 16.0        # px, sqrt(w*h): a smaller box is magnified more than 4x into the exemplar crop
max_size: 2000.0      # px, sqrt(w*h)
max_aspect: 6.0       # max(w/h, h/w)
train:
  _target_: siamtrack.data.pairs.StillPairs
  root: ${data.root}
  annotations: ${data.annotations}
  seed: ${data.seed}
  length: 200000
  exemplar_size: ${data.exemplar_size}
  search_size: ${data.search_size}
  context: ${data.context}
  min_size: ${data.min_size}
  max_size: ${data.max_size}
  max_aspect: ${data.max_aspect}
  shift: 64.0         # pysot's search-crop shift on COCO/DET
  stretch: 0.18       # pysot's search-crop scale jitter
  aspect_jitter: 0.18 # with stretch: pysot's independent per-axis scale
  flip_prob: 0.5      # mirrors both crops (and the box): a new image, the same pair
  illumination: {prob: 0.3, strength: 0.15}
  blur: {prob: 0.15, strength: 0.6}
  noise: {prob: 0.1, strength: 4.0}
  grayscale_prob: 0.05
  negative_prob: 0.0  # > 0: search crop from another image (box outside the crop, negative=1)
