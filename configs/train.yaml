# siamtrack-train: compose a model, data, optimiser, learning-rate schedule and trainer.
#   siamtrack-train model=siamfc trainer.max_steps=300 data.seed=3
defaults:
  - model: siamfc
  - data: synthetic
  - optim: sgd
  - schedule: exponential
  - trainer: default
  - _self_
  - optional experiment: null
  - override hydra/job_logging: siamtrack   # messages on the console as text, in runs/<run_name>/train.log with time

plugins: []         # your own modules, imported first: their parts, readers, hooks, backends and baselines
                    # (siamtrack/plugins.py); their YAML via hydra.searchpath=[file://DIR] (docs/extending.md)
# Runs land in runs/<run_name>; give a fixed name to resume with trainer.resume=auto.
run_name: ${model.family}_${now:%Y-%m-%d_%H-%M-%S}
seed: 0

hydra:
  run:
    dir: runs/${run_name}
  sweep:
    dir: runs/multirun_${now:%Y-%m-%d_%H-%M-%S}
    subdir: ${hydra.job.num}
  job:
    chdir: false
  callbacks:
    settings_check:            # an unknown key or bad value fails here, naming it, before anything is written
      _target_: siamtrack.cli.train.SettingsCheck
    sweep_summary:             # multirun (-m): writes <sweep dir>/summary.csv of final val metrics
      _target_: siamtrack.engine.sweep.SweepSummary
    run_folder_check:          # a run_name another live siamtrack-train holds fails here, before .hydra/ is written
      _target_: siamtrack.cli.train.RunFolderCheck
