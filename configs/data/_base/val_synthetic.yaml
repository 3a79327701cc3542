# Validation on held-out synthetic pairs (datasets without a val split: otb, vot, lasot, coco, mix):
# targets well off-centre, so a peak error means something; positives only.
_target_: siamtrack.data.synthetic.SyntheticPairs
seed: ${data.val_seed}
length: 128
exemplar_size: ${data.exemplar_size}
search_size: ${data.search_size}
context: ${data.context}
shift: 32.0
negative_prob: 0.0
