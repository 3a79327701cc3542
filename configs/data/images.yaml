# Pairs from any folder of unlabelled photos (siamtrack.data.image_pairs.ImagePairs): the target is an object
# cut from one photo (a random shape, or the salient region of a window), composited onto a window of another
# photo (or a procedural scene); the synthetic generator's program moves, scales, turns, tilts and deforms it
# between the two frames, adds look-alikes, occluders (pieces of other photos) and negatives, and the crops get
# the shared image effects. The box is the pasted object's exact box. No annotation needed.
#   siamtrack-train data=images data.root=/data/photos         (siamtrack.image_files suffixes, searched recursively)
#   siamtrack-train data=images data.root=skimage:train data.val_root=skimage:val   (scikit-image's photos)
# Unreadable files are skipped and named at start-up. Every PairConfig option of data=synthetic applies here too
# (data.train.<option>=...), with the same meaning and defaults; the photo options are listed below.
seed: 0
val_seed: 1000003
root: null            # required: a folder of photos, or skimage:train (skimage:val: the val split; eval is refused)
val_root: ${data.root}  # validation photos (skimage:val with root=skimage:train keeps the splits apart)
exemplar_size: 127
search_size: 255
context: 0.5
train:
  _target_: siamtrack.data.image_pairs.ImagePairs
  root: ${data.root}
  seed: ${data.seed}
  length: 200000
  exemplar_size: ${data.exemplar_size}
  search_size: ${data.search_size}
  context: ${data.context}
  frame_size: [320, 320]
  target_size: [20.0, 90.0]     # sqrt(w*h) range, log-uniform (as data=synthetic)
  aspect_range: [0.4, 2.5]      # w/h range, log-uniform (as data=synthetic)
  clutter: [4, 14]              # objects cut from a third photo, pasted over the background
  shift: 8.0
  stretch: 0.05
  perspective: {prob: 0.3, strength: 0.08}  # mild tilt of the target between frames; largest corner shift / side
  negative_prob: 0.1
  # the photo options
  max_side: 640                 # photos are downscaled once, at load, to this longest side
  object_window: [0.1, 1.0]     # an object's photo window: longest side / photo's shorter side (log-uniform)
  salient_prob: 0.3             # target outline = the window's salient region (else a random shape)
  copy_prob: 0.5                # a look-alike is a recoloured copy of the target (else another piece of its photo)
  procedural_background_prob: 0.2  # a procedural scene instead of a window of another photo
  background_zoom: [0.6, 1.6]   # frame px per photo px of a photo background (raised so the window fits)
  cache_photos: 256             # decoded photos kept per process
val:
  _target_: siamtrack.data.image_pairs.ImagePairs
  root: ${data.val_root}
  seed: ${data.val_seed}
  length: 128
  exemplar_size: ${data.exemplar_size}
  search_size: ${data.search_size}
  context: ${data.context}
  shift: 32.0         # held-out targets well off-centre, so a peak error means something
  stretch: 0.05
  negative_prob: 0.0  # validation measures peak error: positives only
