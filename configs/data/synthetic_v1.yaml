# The spine's first pair generator, kept bit-for-bit (siamtrack.data.synthetic_v1), as a baseline:
#   siamtrack-train data=synthetic_v1   (scripts/compare_generators.py trains it against data=synthetic)
seed: 0
val_seed: 1000003
exemplar_size: 127
search_size: 255      # SiamFC trains on 239 (15x15 response); 255 matches tracking
context: 0.5
train:
  _target_: siamtrack.data.synthetic_v1.SyntheticPairsV1
  seed: ${data.seed}
  length: 200000
  exemplar_size: ${data.exemplar_size}
  search_size: ${data.search_size}
  context: ${data.context}
  shift: 8.0          # max search-crop shift, crop pixels (SiamFC: 4)
  stretch: 0.05       # max relative stretch of the search crop (SiamFC: 0.05)
val:
  _target_: siamtrack.data.synthetic_v1.SyntheticPairsV1
  seed: ${data.val_seed}
  length: 128
  exemplar_size: ${data.exemplar_size}
  search_size: ${data.search_size}
  context: ${data.context}
  shift: 32.0         # held-out targets well off-centre, so a peak error means something
  stretch: 0.05
