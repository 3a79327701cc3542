# siamtrack-track: follow one target through a video with an exported bundle.
#   siamtrack-track bundle=exported/<name> input=<video file | folder of frames> box=[x,y,w,h] output=<dir>
# Runs on the torch-free runtime (numpy + cv2 + onnxruntime).

bundle: ???          # folder with bundle.json + template.onnx + search.onnx
input: ???           # video file (cv2.VideoCapture) or folder of images (natural sort order)
box: ???             # initial target [x, y, w, h] in frame-0 pixels (0-based, continuous); "x,y,w,h" also works
output: outputs/track/${now:%Y-%m-%d_%H-%M-%S}   # gets boxes.txt, scores.txt, tracked.mp4
threads: null        # onnxruntime intra-op threads (null: onnxruntime default)
providers: null      # onnxruntime execution providers, e.g. [CUDAExecutionProvider, CPUExecutionProvider]
show_progress: true  # tqdm progress bar

hydra:
  run:
    dir: ${output}   # Hydra's own log and .hydra/ config land next to the results
  job:
    chdir: false
