# siamtrack-track: follow one or several targets through a video with an exported bundle.
#   siamtrack-track bundle=exported/<name> input=<video file | folder of frames> box=[x,y,w,h] output=<dir>
#   siamtrack-track bundle=exported/<name> input=<...> boxes=[[x,y,w,h],[x,y,w,h]] output=<dir>
# Runs on the torch-free runtime (numpy + cv2 + onnxruntime).
defaults:
  - backend: onnxruntime   # backend=<name>: configs/backend/<name>.yaml (onnxruntime | torch | a plugin's)
  - override hydra/job_logging: siamtrack   # messages on the console as text, in <output>/track.log with time
  - _self_

plugins: []         # your own modules, imported first: their parts, readers, hooks, backends and baselines
                    # (siamtrack/plugins.py); their YAML via hydra.searchpath=[file://DIR] (docs/extending.md)
bundle: ???          # folder with bundle.json + template.onnx + search.onnx
input: ???           # video file (cv2.VideoCapture) or folder of images (natural sort order)
box: null            # one target: [x, y, w, h] in frame-0 pixels (0-based, continuous); "x,y,w,h" also works
boxes: null          # several targets: [[x, y, w, h], [x, y, w, h], ...] (give box or boxes, not both)
output: outputs/track/${now:%Y-%m-%d_%H-%M-%S}   # boxes.txt, scores.txt (one target) or boxes_<i>.txt,
                                                  # scores_<i>.txt, tracked_<i>.txt (several); tracked.mp4
threads: null        # onnxruntime intra-op threads (null: onnxruntime default)
providers: null      # onnxruntime execution providers, e.g. [CUDAExecutionProvider, CPUExecutionProvider]
show_progress: true  # tqdm progress bar
on_bad_frame: error  # an unreadable or truncated frame: error (stop; boxes so far are written) | skip (leave it out, count it)

# Multi-target controller (used with two or more boxes), see siamtrack/runtime/multi.py.
multi:
  high: 0.65              # θ+: confidence to (re)become tracked
  low: 0.55               # θ−: confidence to stay tracked (<= high)
  confidence: auto        # score -> confidence: raw (clip to [0,1]), relative (/ the first score), auto (rpn: raw, else relative)
  reference_rate: 0.05    # averaging rate of the relative reference while confidently tracked
  process_noise: 1.0      # Kalman acceleration variance (px^2/frame^4): larger follows manoeuvres faster
  measurement_noise: 4.0  # Kalman measurement variance (px^2): larger smooths more, lags more
  steer: true             # centre each search on the Kalman prediction
  wide_search_rings: 1    # while lost: rings of 8 probes around the prediction (0: prediction only)
  wide_search_step: 1.0   # ring spacing in target sizes
  max_detections: 5       # detector candidates probed per lost target (API detector hook only)
  appearance_interval: 0  # blend the template every N confident frames (0: off)
  appearance_rate: 0.1    # template blend weight
  appearance_max_iou: 0.0 # skip the update while another target overlaps more than this
  duplicate_iou: 0.5      # two targets overlapping more are one object: the less confident is marked lost
  median_flow: false      # fuse a median-flow (LK optical flow) candidate by confidence
  fuse_iou: 0.3           # average tracker and flow boxes when they overlap at least this much
  flow_weight: 1.0        # trust in the flow relative to the tracker
  flow_fb_threshold: 1.0  # forward-backward error limit of a flow point (px)

hydra:
  run:
    dir: ${output}   # Hydra's own log and .hydra/ config land next to the results
  job:
    chdir: false
  callbacks:
    output_folder:   # output=<a file> fails here in one line, before Hydra creates the folder
      _target_: siamtrack.cli._hydra.OutputFolderCheck
      key: output
