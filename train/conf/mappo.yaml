# python -m train.mappo task=<tasks/*.yaml> model=<hgap|gru|hpn|updet|deepset> [critic=hgap|mlp] [key=value ...]
# Every top-level key is a field of hgap_mj.algos.mappo_config.MAPPOConfig (docstrings there); the schema
# `mappo_config` and the task/model/critic groups are registered by train/config.py, and trainer.yaml
# holds what every trainer shares. This file sets no values: the composed config equals the dataclass defaults.
defaults:
  - mappo_config
  - trainer
  - _self_
