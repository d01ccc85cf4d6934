"""``python -m train.mappo``: train MAPPO with Hydra.

    python -m train.mappo task=arena_5v5                       # the default research run (10M env steps)
    python -m train.mappo task=arena_3v3 task.opponent=static total_steps=300000 num_envs=16
    python -m train.mappo task=arena_5v5 init_from=runs/arena_3v3/hgap/<run>/checkpoints/best.pt
    python -m train.mappo resume=true run_dir=runs/arena_5v5/hgap/<run> [total_steps=...]
    python -m train.mappo -m seed=0,1,2 model=hgap,gru         # multirun sweep, jobs run one after another

Every key is a field of ``hgap_mj.algos.mappo.MAPPOConfig``; ``task``, ``model`` and ``critic`` are
config groups (``train/config.py``). A bad key or value fails before any work starts.
"""

from __future__ import annotations

import sys
from pathlib import Path
from typing import Any

import hydra
from hydra.core.hydra_config import HydraConfig
from omegaconf import DictConfig, OmegaConf

from hgap_mj.algos.mappo import DivergedError, find_run_to_resume, train
from train.config import GROUPS, register_configs
from viz.hooks import EvalRecorder

register_configs()


def resume_config(cfg: DictConfig) -> DictConfig:
    """The config of the run to resume: its saved config.yaml plus this command line's explicit overrides.

    Raises:
        ValueError: A group (task/model/critic) choice that differs from the run's, or a ``+``/``~`` override.
    """
    run_dir = Path(cfg.run_dir) if cfg.run_dir else find_run_to_resume(cfg.task.name, cfg.model.name, cfg.seed)
    saved_path = run_dir / "config.yaml"
    if not saved_path.is_file():
        raise ValueError(f"resume=true: {str(saved_path)!r} does not exist; run_dir must be a run directory")
    saved = OmegaConf.load(saved_path)
    from hydra.core.override_parser.overrides_parser import OverridesParser

    for o in OverridesParser.create().parse_overrides(list(HydraConfig.get().overrides.task)):
        key = o.key_or_group
        if key in ("resume", "run_dir") or key.startswith("hydra"):
            continue
        if o.is_add() or o.is_delete() or o.is_force_add():
            raise ValueError(f"resume=true does not take '+'/'~' overrides ({o.input_line})")
        if key in GROUPS:
            if o.value() != saved[key]["name"]:
                raise ValueError(f"resume=true continues {run_dir} with {key}={saved[key]['name']}; drop {key}={o.value()}")
            continue
        OmegaConf.update(saved, key, o.value(), merge=False)
    saved.resume = True
    saved.run_dir = str(run_dir)
    return saved


@hydra.main(version_base=None, config_path="conf", config_name="mappo")
def main(cfg: DictConfig) -> Any:
    """Hydra entry point; returns the final evaluation win rate (for sweepers)."""
    try:
        if cfg.resume:
            cfg = resume_config(cfg)
        recorder = EvalRecorder(every=cfg.record.every, episodes=cfg.record.episodes) if cfg.record.every else None
        result = train(cfg, eval_wrapper=recorder.evaluation if recorder else None)
    except (ValueError, DivergedError) as err:  # bad config, task overrides, checkpoint, divergence: no traceback
        print(f"error: {err}", file=sys.stderr)
        sys.exit(2)
    except KeyboardInterrupt:
        sys.exit(130)
    return result["eval"]["win_rate"] if result["eval"] else None


if __name__ == "__main__":
    main()
