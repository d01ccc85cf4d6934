# python -m viz.record [checkpoint=<path.pt> | policy=<name>] [task=<tasks/*.yaml> task.<key>=...] [key=value ...]
# Fields: viz.record.RecordConfig (schema `record_config`); the task group is train/config.py's.
# With a checkpoint and no task=, the checkpoint's own task replaces the default below.
defaults:
  - record_config
  - task: arena_5v5
  - _self_
  - override hydra/hydra_logging: none  # viz.record prints; it configures no logging (also when called in-process)
  - override hydra/job_logging: none

hydra:
  run:
    dir: .
  sweep:
    dir: runs/multirun/${now:%Y%m%d-%H%M%S}
    subdir: ${hydra.job.num}
  output_subdir: null
  job:
    chdir: false
  help:
    app_name: viz.record
    header: |
      python -m viz.record key=value ...: run a policy on one arena and write its episodes to one rerun .rrd.

        python -m viz.record checkpoint=runs/<task>/<algo>/<model>/<run>/checkpoints/best.pt episodes=2 out=episode.rrd
        python -m viz.record policy=scripted task=arena_5v5_obstacles out=scripted.rrd
        python -m viz.record policy=hgap-untrained task=arena_3v3 task.sight_radius=2.5 out=untrained.rrd

      checkpoint=<path.pt>  a trained checkpoint, run deterministically; its attention and critic value are recorded
      policy=<name>         without a checkpoint: scripted (default), random or static (built-in controllers),
                            or <model>-untrained (e.g. hgap-untrained: a seeded, untrained net, so attention exists)
      task=<preset>         the task (default arena_5v5; with a checkpoint and no task=, the checkpoint's own task)
      task.<key>=<value>    any TaskSpec key, set on that task
      out=<file.rrd>        the recording (its folder must exist); written atomically
      Every key is a field of viz.record.RecordConfig, documented there. Quote a value holding a comma: out="'a,b.rrd'"
    footer: |
      Open a recording with: python -m viz.play episode.rrd
      Use --hydra-help to view Hydra specific help
