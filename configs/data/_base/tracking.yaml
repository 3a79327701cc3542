# The body of every real-dataset config (data=got10k|otb|vot|vid|lasot name it first in their defaults).
# Pairs: two frames of one track at most frame_range apart, skipping absent, too small, too large and
# extreme-aspect frames (counts logged at start-up); cropped and augmented like the synthetic pairs.
# A config built on it names its reader (train.layout: a name in siamtrack.data.registry.READERS) and
# its validation (_base/val_split: the dataset's val split; _base/val_synthetic: held-out synthetic pairs).
seed: 0
val_seed: 1000003
root: null            # required: data.root=<folder>
exemplar_size: 127
search_size: 255
context: 0.5
frame_range: 100
min_size: 8.0         # px, sqrt(w*h)
max_size: 2000.0      # px, sqrt(w*h)
max_aspect: 6.0       # max(w/h, h/w)
train:
  _target_: siamtrack.data.pairs.TrackingPairs
  layout: ???         # the reader: got10k | otb | vot | vid | lasot | any registered one
  root: ${data.root}
  split: train
  seed: ${data.seed}
  length: 200000
  exemplar_size: ${data.exemplar_size}
  search_size: ${data.search_size}
  context: ${data.context}
  frame_range: ${data.frame_range}
  min_size: ${data.min_size}
  max_size: ${data.max_size}
  max_aspect: ${data.max_aspect}
  shift: 8.0
  stretch: 0.05
  illumination: {prob: 0.3, strength: 0.15}
  blur: {prob: 0.15, strength: 0.6}
  noise: {prob: 0.1, strength: 4.0}
  grayscale_prob: 0.05
  negative_prob: 0.0  # > 0: search crop from another track (box outside the crop, negative=1)
