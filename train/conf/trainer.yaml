# What every trainer's config (train/conf/<algo>.yaml) shares: the task/model/critic group defaults and
# Hydra's settings. The groups are registered by train/config.py.
defaults:
  - task: arena_5v5
  - model: hgap
  - critic: mlp
  - override hydra/job_logging: stdout

hydra:
  run:
    dir: .          # the trainer makes its own run directory (run_dir); Hydra writes nothing
  sweep:
    dir: runs/multirun/${now:%Y%m%d-%H%M%S}
    subdir: ${hydra.job.num}
  output_subdir: null
  job:
    chdir: false
