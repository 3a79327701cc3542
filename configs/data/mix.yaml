# A weighted mixture of pair sources, synthetic included. A source whose root is null (or weight 0)
# is left out with a logged line, so one file serves any subset of datasets:
#   siamtrack-train data=mix data.got10k_root=/data/GOT-10k data.vid_root=/data/ILSVRC2015
#   siamtrack-train data=mix data.got10k_root=/data/GOT-10k data.train.sources.synthetic.weight=0.5
# Any other registered reader (siamtrack's or a plugin's) joins by name, with no edit here (data.sources):
#   siamtrack-train data=mix +data.sources.trackingnet.root=/data/TrackingNet +data.sources.trackingnet.weight=2
# Sources keep the pair defaults of their class (siamtrack.data.pairs.RealPairConfig: those of data=got10k);
# the order of the sources below is the order items draw them in. Validation: _base/val_synthetic.yaml.
defaults:
  - _base/val_synthetic@val
  - _self_
seed: 0
val_seed: 1000003
exemplar_size: 127
search_size: 255
context: 0.5
frame_range: 100
got10k_root: null
vid_root: null
otb_root: null        # any OTB-style / generic folder of sequences
vot_root: null
images_root: null     # photos: a folder of unlabelled photos, or skimage:train (data=images)
lasot_root: null      # LaSOT: <root>/<class>/<seq>/ (split=train via training_set.txt when present)
coco_root: null       # COCO image folder (file_name in the JSON is relative to it) ...
coco_annotations: null  # ... and its instances JSON; both needed
sources: {}           # more sources by reader name: <name>: {root, weight (1), split, annotations, pair options}
train:
  _target_: siamtrack.data.pairs.MixedPairs
  _recursive_: false  # MixedPairs instantiates only the sources it keeps
  seed: ${data.seed}
  length: 200000
  readers: ${data.sources}   # drawn after the sources below, each with reader_pairs unless it sets its own
  reader_pairs:
    seed: ${data.seed}
    exemplar_size: ${data.exemplar_size}
    search_size: ${data.search_size}
    context: ${data.context}
    frame_range: ${data.frame_range}
  sources:
    synthetic:
      weight: 1.0
      dataset:
        _target_: siamtrack.data.synthetic.SyntheticPairs
        seed: ${data.seed}
        length: 200000
        exemplar_size: ${data.exemplar_size}
        search_size: ${data.search_size}
        context: ${data.context}
    got10k:
      weight: 1.0
      dataset: &tracking_source  # vid, otb, vot and lasot repeat this node (<<:) with their own layout and root
        _target_: siamtrack.data.pairs.TrackingPairs
        layout: got10k
        root: ${data.got10k_root}
        seed: ${data.seed}
        exemplar_size: ${data.exemplar_size}
        search_size: ${data.search_size}
        context: ${data.context}
        frame_range: ${data.frame_range}
    vid:
      weight: 1.0
      dataset:
        <<: *tracking_source
        layout: vid
        root: ${data.vid_root}
    otb:
      weight: 1.0
      dataset:
        <<: *tracking_source
        layout: otb
        root: ${data.otb_root}
    vot:
      weight: 1.0
      dataset:
        <<: *tracking_source
        layout: vot
        root: ${data.vot_root}
    lasot:
      weight: 1.0
      dataset:
        <<: *tracking_source
        layout: lasot
        root: ${data.lasot_root}
        split: train
    coco:
      weight: 1.0
      dataset:
        _target_: siamtrack.data.pairs.StillPairs  # the still-image jitter defaults (shift 64, stretch 0.18, ...)
        root: ${data.coco_root}
        annotations: ${data.coco_annotations}
        seed: ${data.seed}
        exemplar_size: ${data.exemplar_size}
        search_size: ${data.search_size}
        context: ${data.context}
    images:
      weight: 1.0
      dataset:
        _target_: siamtrack.data.image_pairs.ImagePairs  # objects cut from photos (see configs/data/images.yaml)
        root: ${data.images_root}
        seed: ${data.seed}
        exemplar_size: ${data.exemplar_size}
        search_size: ${data.search_size}
        context: ${data.context}
