# python -m train.mappo task=<tasks/*.yaml> model=<hgap|gru|hpn|updet|deepset> [critic=hgap|mlp] [key=value ...]
# Every top-level key is a field of hgap_mj.algos.mappo.MAPPOConfig (docstrings there); the schema
# `mappo_config` and the task/model/critic groups are registered by train/config.py.
# This file sets no values: the composed config equals the dataclass defaults.
defaults:
  - mappo_config
  - task: arena_5v5
  - model: hgap
  - critic: mlp
  - _self_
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
