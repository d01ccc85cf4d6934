"""``python -m train.mappo``: train MAPPO with Hydra.

    python -m train.mappo task=arena_5v5                       # the main run: until 95% wins, at most 1.024M env steps
    python -m train.mappo task=arena_3v3 task.opponent=static total_steps=300000 num_envs=16
    python -m train.mappo task=arena_5v5 init_from=runs/arena_3v3/mappo/hgap/<run>/checkpoints/best.pt
    python -m train.mappo resume=true run_dir=runs/arena_5v5/mappo/hgap/<run> [total_steps=...]
    python -m train.mappo -m seed=0,1,2 model=hgap,gru         # multirun sweep, jobs run one after another

Every key is a field of ``hgap_mj.algos.mappo_config.MAPPOConfig`` (the shared ones from ``ExperimentConfig``);
``task``, ``model`` and ``critic`` are config groups (``train/config.py``). A bad key or value fails before
any work starts.
"""

from __future__ import annotations

import hydra
from omegaconf import DictConfig

from hgap_mj.algos.mappo import MAPPO
from train.config import register_configs
from train.trainer import run_trainer

register_configs()


@hydra.main(version_base=None, config_path="conf", config_name="mappo")
def main(cfg: DictConfig) -> float | None:
    """Hydra entry point; returns the final evaluation win rate (for sweepers)."""
    return run_trainer(MAPPO, cfg)


if __name__ == "__main__":
    main()
