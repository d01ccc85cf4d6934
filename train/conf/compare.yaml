# python -m train.compare suite=<train/conf/suite/*.yaml> [jobs=N] [shard=i/n] [out=<folder>] [suite.<key>=...]
# python -m train.compare merge=[<folder>,...] out=<folder>
# Fields: train.compare.CompareConfig (schema `compare_config`); a suite's: train.suite.SuiteConfig.
# Multiruns (the cells, launched by train.compare itself) use Hydra's joblib launcher.
defaults:
  - compare_config
  - suite: null
  - _self_
  - override hydra/launcher: joblib
  - override hydra/job_logging: stdout

hydra:
  run:
    dir: .          # the cells make their own run directories; Hydra writes nothing
  sweep:
    dir: .          # train.compare passes hydra.sweep.dir=<out>/logs (multirun.yaml goes there)
    subdir: .
  output_subdir: null
  job:
    chdir: false
  help:
    app_name: train.compare
    header: |
      python -m train.compare key=value ...: run a suite's grid of training runs, resume it, and tabulate it.

        python -m train.compare suite=smoke                   # results/smoke/: results.md, results.csv, curves_<task>.png
        python -m train.compare suite=agents jobs=2           # two cells at a time; run it again to resume
        python -m train.compare suite=agents shard=1/2 out=results/agents-1    # one of two slices of the grid
        python -m train.compare merge=[results/agents-1,results/agents-2] out=results/agents

      suite=<name>      a suite of train/conf/suite (the "suite" group below)
      jobs=<N>          cells run at once, each in its own process (default 1)
      shard=<i>/<n>     run only slice i of n of the grid (1 <= i <= n)
      out=<folder>      results folder (default results/<suite>); it keeps the suite it was run with
      merge=[<a>,<b>]   copy the finished cells of these results folders into out= and tabulate them
      allow_mixed_commits=true   tabulate cells that ran on different commits together (refused by default)
      Fields: train.compare.CompareConfig and train.suite.SuiteConfig, documented there.
    footer: |
      Each cell's command is in <out>/commands.sh; use --hydra-help to view Hydra specific help
