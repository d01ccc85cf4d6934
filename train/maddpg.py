"""``python -m train.maddpg``: train MADDPG with Hydra.

    python -m train.maddpg task=arena_3v3 model=hgap
    python -m train.maddpg task=arena_3v3 task.opponent=static total_steps=300000 num_envs=16
    python -m train.maddpg task=arena_5v5 init_from=runs/arena_3v3/maddpg/hgap/<run>/checkpoints/best.pt
    python -m train.maddpg resume=true run_dir=runs/arena_5v5/maddpg/hgap/<run> [total_steps=...]

Every key is a field of ``hgap_mj.algos.maddpg_config.MADDPGConfig`` (the shared ones from ``ExperimentConfig``);
``task``, ``model`` and ``critic`` are config groups (``train/config.py``; ``critic=hgap``, the joint-action
Q critic, is the only choice). A bad key or value fails before any work starts.
"""

from __future__ import annotations

import hydra
from omegaconf import DictConfig

from hgap_mj.algos.maddpg import MADDPG
from train.config import register_configs
from train.trainer import run_trainer

register_configs()


@hydra.main(version_base=None, config_path="conf", config_name="maddpg")
def main(cfg: DictConfig) -> float | None:
    """Hydra entry point; returns the final evaluation win rate (for sweepers)."""
    return run_trainer(MADDPG, cfg)


if __name__ == "__main__":
    main()
