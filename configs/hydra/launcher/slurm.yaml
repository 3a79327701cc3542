# Slurm through hydra-submitit-launcher (pip install -e ".[cluster]"):
#   siamtrack-train -m hydra/launcher=slurm hydra.launcher.partition=gpu optim.lr=0.01,0.005
# One Slurm job per sweep point. For several GPUs per job, launch torchrun inside the job
# (docs/training.md, "Several processes, several machines"); every siamtrack option stays a Hydra override.
defaults:
  - submitit_slurm

timeout_min: 720
nodes: 1
tasks_per_node: 1
gpus_per_node: 1
cpus_per_task: 8
mem_gb: 32
partition: null
