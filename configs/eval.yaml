# siamtrack-eval: exported bundles and baselines side by side (one pass + VOT + detection + attributes).
#   siamtrack-eval bundle=exported/demo baselines=[ncc,static,mil]
#   siamtrack-eval bundle=[exported/a,exported/b] name=[a,b]
#   siamtrack-eval bundle=null benchmark=otb root=/data/OTB100 baselines=[ncc,static]
#   siamtrack-eval bundle=exported/demo benchmark=got10k root=/data/GOT-10k split=val   (+ AO, SR0.50, SR0.75)
#   siamtrack-eval bundle=exported/demo benchmark=lasot root=/data/LaSOTBenchmark      (split=test; or vot, vid)
#   siamtrack-eval bundle=exported/demo benchmark=photos baselines=[ncc,mil]   (clips cut from real photos)
#   siamtrack-eval bundle=exported/demo benchmark=realvideo split=val baselines=[ncc,mil]   (real footage; split=eval
#       reports once; clips: siamtrack-data fetch realvideo)
# Sweep tracker hyper-parameters without re-exporting (Hydra multirun; summary after the last job):
#   siamtrack-eval -m bundle=exported/demo baselines=[] tracker.window_influence=0.1,0.3 sweep.metric=auc
defaults:
  - backend: onnxruntime   # backend=<name>: configs/backend/<name>.yaml (onnxruntime | torch | a plugin's)
  - override hydra/job_logging: siamtrack   # messages on the console as text, in <output>/eval.log with time
  - _self_

plugins: []         # your own modules, imported first: their parts, readers, hooks, backends and baselines
                    # (siamtrack/plugins.py); their YAML via hydra.searchpath=[file://DIR] (docs/extending.md)
bundle: null           # an exported bundle folder or a list of them; null evaluates the baselines only
name: null             # label(s) in the table and plots, aligned with bundle (default: the folder name)

# Overrides of the bundles' tracker hyper-parameters (bundle.json "tracker" block), applied at load
# time. null keeps the bundle's value. A key the bundle lacks is an error (another tracker family's
# key, or a typo) unless tracker_allow_new=true; add keys not listed here with +tracker.<key>=value.
tracker:
  window_influence: null   # score-map (SiamFC) and SiamRPN
  scale_step: null         # score-map
  scale_penalty: null      # score-map
  scale_lr: null           # score-map
  penalty_k: null          # SiamRPN
  lr: null                 # SiamRPN
  template_rate: null      # both: online template update rate (bundles exported before it existed lack
                           # the key: add tracker_allow_new=true)
tracker_allow_new: false

benchmark: synthetic   # any sequence reader of siamtrack.data.registry.READERS: synthetic | photos | realvideo
                       # | otb | vot | got10k | vid | lasot (a new one: siamtrack/data/readers/); realvideo is
                       # real footage, evaluation only (split=val chooses settings, split=eval reports once)
root: null             # the benchmark's folder: otb: <name>/img/*.jpg + <name>/groundtruth_rect.txt;
                       # vot: <name>/color/*.jpg + groundtruth.txt; got10k: <split>/<seq>/00000001.jpg ... +
                       # groundtruth.txt, cover.label; lasot: <class>/<seq>/img/ + groundtruth.txt + flag files;
                       # vid: Annotations/VID/ + Data/VID/; photos: a folder of photos instead of photo_split
split: null            # got10k, vid (val | train), lasot (test | train), realvideo (val | eval); null: the
                       # benchmark's evaluation split (got10k, vid, realvideo: val; lasot: test); got10k's test
                       # split has no ground truth
attributes: null       # optional per-sequence tags file ("name tag tag" lines or JSON {name: [tags]})
photo_split: eval      # photos: scikit-image's photos of this split (eval: never trained on | val | train)
seed: 0                # synthetic, photos: generator seed
num_sequences: null    # synthetic, photos: number of clips (null: 20 synthetic, 24 photos)
length: 100            # synthetic, photos: frames per clip

baselines: [ncc]       # ncc (template matching), static (stays at the initial box), and OpenCV trackers
                       # of this build that need no model (mil; kcf/csrt/... with opencv-contrib);
                       # "opencv" = every available one; nanotrack (needs nanotrack_dir)
ncc_search_factor: 2.0 # ncc search window side relative to the target side
nanotrack_dir: null    # nanotrack (OpenCV's TrackerNano, NanoTrack v2): folder holding its backbone.onnx and
                       # head.onnx (not shipped; a peer to measure against)

protocols: [ope, vot]  # ope (one pass) always runs; vot adds the supervised reset-based protocol; got10k adds
                       # ExperimentGOT10k's AO / SR0.50 / SR0.75 from the one-pass boxes (on by itself for
                       # benchmark=got10k: frame 0 dropped, frames pooled, boxes clipped to the image)
vot:
  skip: 5              # re-initialise this many frames after a failure
  burnin: 10           # frames left out of accuracy from every (re)initialisation on, init frame included
  overlap: continuous  # continuous (IoU, no +1) | pixel_inclusive (VOT C code: inclusive pixels, frame-clipped)
                       # | pysot (pysot toolkit's vot_overlap: integer boxes span w+1 pixels; its bounds and EAO)
  eao_range: null      # [low, high] sequence lengths (VOT2016 [108, 371], VOT2017/18 [100, 356]);
                       # null: from this benchmark's lengths (KDE, half the mass around the mode)
detection:
  iou_threshold: 0.5   # a reported box detects the target when IoU > this
  score_threshold: null  # reported present when score >= this; null: every frame reported present

sweep:
  metric: auc          # ranking metric of the multirun summary (auc, eao, precision20, failures, best_f1, ...)

threads: null          # onnxruntime threads for the bundles (null: runtime default)
providers: null        # onnxruntime execution providers (null: runtime default)
progress: true         # tqdm bars on stderr
workers: 1             # trackers evaluated at once, a thread each: same boxes, but fps measured sharing the CPU

output: ${hydra:runtime.output_dir}   # where results.json, the CSVs and the plots go

hydra:
  run:
    dir: outputs/eval/${now:%Y-%m-%d_%H-%M-%S}
  sweep:
    dir: outputs/eval_sweep/${now:%Y-%m-%d_%H-%M-%S}
    subdir: ${hydra.job.num}
  job:
    chdir: false
  callbacks:
    sweep_summary:     # after a multirun: <sweep dir>/sweep_summary.{json,csv} + the best setting
      _target_: siamtrack.eval.sweep.SweepSummaryCallback
