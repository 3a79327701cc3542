# Validation on the dataset's own val split (data=got10k, data=vid): the train node's reader and root,
# held-out targets well off-centre, no appearance effects. data.val=null skips validation.
_target_: siamtrack.data.pairs.TrackingPairs
layout: ${data.train.layout}
root: ${data.root}
split: val
seed: ${data.val_seed}
length: 128
exemplar_size: ${data.exemplar_size}
search_size: ${data.search_size}
context: ${data.context}
frame_range: ${data.frame_range}
min_size: ${data.min_size}
max_size: ${data.max_size}
max_aspect: ${data.max_aspect}
shift: 32.0         # off-centre targets, so a peak error means something
stretch: 0.05
illumination: {prob: 0.0, strength: 0.0}
blur: {prob: 0.0, strength: 0.0}
noise: {prob: 0.0, strength: 0.0}
grayscale_prob: 0.0
