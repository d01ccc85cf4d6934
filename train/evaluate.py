"""``python -m train.evaluate``: deterministic evaluation of any checkpoint on any compatible task.

    python -m train.evaluate checkpoint=runs/arena_5v5/mappo/hgap/<run>/checkpoints/best.pt
    python -m train.evaluate checkpoint=<3v3 ckpt> task=arena_5v5 eval.episodes=200
    python -m train.evaluate checkpoint=<ckpt> task=arena_3v3 task.opponent=static output=eval.json
    python -m train.evaluate checkpoint=<ckpt> +task.opponent_difficulty=hard

Prints the win rate with its 95% Wilson interval and the mean return with its 95% t-interval.
Without ``task=`` the checkpoint's own task is used, with any ``+task.<key>=`` overrides applied to it (the ``+``:
there is no preset to override).
"""

from __future__ import annotations

import json
import sys
from pathlib import Path
from typing import Any

import hydra
import torch
from omegaconf import DictConfig, OmegaConf

from hgap_mj.algos.checkpoint import load_checkpoint, policy_from_checkpoint
from hgap_mj.algos.evaluation import EvalResult, evaluate_policy
from hgap_mj.atomic import atomic_write_text
from hgap_mj.env import TaskSpec, VecEnv
from train.config import EvaluateConfig, register_configs

register_configs()


def run(config: Any) -> EvalResult:
    """Evaluates ``config.checkpoint`` (an ``EvaluateConfig`` or dict/OmegaConf of its fields)."""
    cfg = OmegaConf.merge(OmegaConf.structured(EvaluateConfig), config)
    if OmegaConf.is_missing(cfg, "checkpoint"):
        raise ValueError("no checkpoint given: pass checkpoint=<path of a .pt file>, "
                         "e.g. checkpoint=runs/arena_5v5/mappo/hgap/<run>/checkpoints/best.pt")
    ckpt = load_checkpoint(cfg.checkpoint)
    overrides = OmegaConf.to_container(cfg.task) if cfg.task is not None else {}
    task_cfg = overrides if "name" in overrides else {**ckpt["task"], **overrides}
    task = TaskSpec.from_config(task_cfg)
    if cfg.torch_threads:
        torch.set_num_threads(cfg.torch_threads)
    env = VecEnv(task, min(cfg.eval.num_envs, cfg.eval.episodes), cfg.env_threads)
    actor = policy_from_checkpoint(ckpt, cfg.checkpoint, env)
    seed = cfg.eval.seed if cfg.eval.seed is not None else cfg.seed + 1_000_000
    prog = ckpt["progress"]
    print(f"checkpoint {cfg.checkpoint}: {ckpt['model']['name']} trained on {ckpt['task']['name']!r} "
          f"for {prog['env_steps']:,} env steps ({prog['iteration']} iterations)")
    print(f"evaluating on {task.name!r} ({env.num_agents} agents, M={env.num_entities}), "
          f"{cfg.eval.episodes} episodes, {'deterministic' if cfg.eval.deterministic else 'stochastic'}, seed {seed}")
    result = evaluate_policy(actor, env, cfg.eval.episodes, seed, cfg.eval.deterministic)
    print(result.summary(env.scenario.has_wins))
    if cfg.output:
        out = {"checkpoint": str(cfg.checkpoint), "task": task.name, "task_config": task_cfg,
               "model": ckpt["model"]["name"], "seed": seed, "deterministic": cfg.eval.deterministic,
               **result.as_dict()}
        Path(cfg.output).parent.mkdir(parents=True, exist_ok=True)
        atomic_write_text(cfg.output, json.dumps(out, indent=2))
    return result


@hydra.main(version_base=None, config_path="conf", config_name="evaluate")
def main(cfg: DictConfig) -> float:
    try:
        return run(cfg).win_rate
    except ValueError as err:  # incompatible task, bad checkpoint (CheckpointError), bad task override
        print(f"error: {err}", file=sys.stderr)
        sys.exit(2)


if __name__ == "__main__":
    main()
