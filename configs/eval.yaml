# siamtrack-eval: one-pass (OTB / GOT-10k style) evaluation of an exported bundle and baselines.
#   siamtrack-eval bundle=exported/siamfc benchmark=synthetic
#   siamtrack-eval bundle=null benchmark=otb root=/data/OTB100 baselines=[ncc,static]

bundle: null           # exported bundle folder; null evaluates the baselines only
name: null             # label of the bundle in the table and plots (default: the folder name)

benchmark: synthetic   # synthetic | otb
root: null             # otb: folder holding <name>/img/*.jpg + <name>/groundtruth_rect.txt
seed: 0                # synthetic: generator seed
num_sequences: 20      # synthetic: number of clips
length: 100            # synthetic: frames per clip

baselines: [ncc]       # any of: ncc (template matching), static (stays at the initial box)
ncc_search_factor: 2.0 # ncc search window side relative to the target side

threads: null          # onnxruntime threads for the bundle (null: runtime default)
providers: null        # onnxruntime execution providers (null: runtime default)
progress: true         # tqdm bars on stderr

output: ${hydra:runtime.output_dir}   # where results.json, success.png, precision.png go

hydra:
  run:
    dir: outputs/eval/${now:%Y-%m-%d_%H-%M-%S}
  job:
    chdir: false
