# siamtrack-import: a peer's trained weights -> bundle folder for the torch-free runtime,
# through the normal export (onnx.checker + onnxruntime-vs-PyTorch parity check).
#   siamtrack-import source=siamfc-pytorch checkpoint=pretrained/siamfc_alexnet_e50.pth output=exported/siamfc_pytorch
#   siamtrack-import source=pysot config=experiments/siamrpn_alex_dwxcorr/config.yaml \
#       checkpoint=experiments/siamrpn_alex_dwxcorr/model.pth output=exported/pysot_alex
#   siamtrack-import source=pysot config=experiments/siamrpn_r50_l234_dwxcorr/config.yaml \
#       checkpoint=experiments/siamrpn_r50_l234_dwxcorr/model.pth output=exported/pysot_r50     (SiamRPN++;
#       also siamrpn_mobilev2_l234_dwxcorr)
# Hydra writes nothing: a failed import must leave the output folder (and a bundle already in it) as it was.
defaults:
  - override hydra/job_logging: console   # messages on the console, no log file
  - override hydra/hydra_logging: none
  - _self_
plugins: []         # your own modules, imported first: their parts, readers, hooks, backends and baselines
                    # (siamtrack/plugins.py); their YAML via hydra.searchpath=[file://DIR] (docs/extending.md)
source: null         # siamfc-pytorch (Net(AlexNetV1, SiamFC), RGB) | pysot (siamrpn_alex_dwxcorr, siamrpn_r50_l234_dwxcorr,
                     # siamrpn_mobilev2_l234_dwxcorr; BGR)
checkpoint: null     # the peer's .pth (state_dict, or pysot's {'state_dict': ...}); read with weights_only=True
config: null         # pysot: the experiment's config.yaml (yaml.safe_load); siamfc-pytorch: none
output: exported/imported
search_size: null    # search crop side at tracking time; null: the source's (siamfc-pytorch 255, pysot TRACK.INSTANCE_SIZE)
out_scale: null      # siamfc-pytorch only: its head's factor (null: 0.001, TrackerSiamFC's default)
opset: 17
tolerance: 1.0e-4    # parity: max |onnx - torch| / max |torch| on every check
tracker: {}          # overrides of the source's tracker settings, e.g. +tracker.window_influence=0.3 (unknown names and
                     # values the runtime would refuse fail before anything is written)

hydra:
  run:
    dir: .           # (see defaults) no .hydra/, no log file: messages go to the console only
  output_subdir: null
  job:
    chdir: false
