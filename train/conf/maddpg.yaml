# python -m train.maddpg task=<tasks/*.yaml> model=<hgap|gru|hpn|updet|deepset> [key=value ...]
# Every top-level key is a field of hgap_mj.algos.maddpg_config.MADDPGConfig (docstrings there); the schema
# `maddpg_config` and the task/model/critic groups are registered by train/config.py, and trainer.yaml
# holds what every trainer shares. The composed config equals the dataclass defaults (critic: hgap, the
# joint-action Q critic, MADDPG's only one, with the factorised H_tran that MADDPGConfig.critic sets).
defaults:
  - maddpg_config
  - trainer
  - _self_
  - override critic: hgap

critic:
  hyper_rank: 32
