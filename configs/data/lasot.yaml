# LaSOT: <root>/<class>/<seq>/img/00000001.jpg ... + groundtruth.txt, full_occlusion.txt, out_of_view.txt
#   siamtrack-train data=lasot data.root=/data/LaSOTBenchmark        (validation: held-out synthetic pairs)
# Frames flagged fully occluded or out of view are absent: never sampled. With <root>/training_set.txt or
# testing_set.txt (the official split, one sequence name per line) split=train|test reads the listed
# sequences that are on disk; with only the other split's file, the sequences not in it; with neither, all.
# The rest comes from _base/tracking.yaml (keys, pairs) and _base/val_synthetic.yaml.
defaults:
  - _base/tracking@_here_
  - _base/val_synthetic@val
  - _self_
split: train          # train | test (needs the split files, see above)
train:
  layout: lasot
  split: ${data.split}
