# python -m train.evaluate checkpoint=<path.pt> [task=<tasks/*.yaml> task.<key>=...] [eval.episodes=...]
# Fields: train.config.EvaluateConfig. Without task=, the checkpoint's own task is used (+task.<key>= overrides apply to it).
defaults:
  - evaluate_config
  - task: null
  - _self_
  - override hydra/job_logging: stdout

hydra:
  run:
    dir: .
  sweep:
    dir: runs/multirun/${now:%Y%m%d-%H%M%S}
    subdir: ${hydra.job.num}
  output_subdir: null
  job:
    chdir: false
