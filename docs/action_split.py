"""Win rate of a checkpoint's policy with each part of the action deterministic or sampled, for
docs/reproducibility.md ("no plateau"):

    python docs/action_split.py runs/<task>/mappo/<model>/<run>/checkpoints/last.pt [--episodes 100] [--seed S]

The deterministic action is the distribution's mode: ``tanh(move mean)``, and the likeliest allowed target when
``P(fire) > ½``. Each arena plays one episode of the checkpoint's task; the sampling is seeded.
"""

from __future__ import annotations

import argparse

import numpy as np
import torch

from hgap_mj.algos.acting import act, obs_tensors, reset_hidden
from hgap_mj.algos.checkpoint import load_checkpoint
from hgap_mj.env import TaskSpec, VecEnv
from viz.policies import from_checkpoint


@torch.inference_mode()
def win_rate(actor, task: TaskSpec, episodes: int, seed: int, move_mode: bool, engage_mode: bool) -> float:
    env = VecEnv(task, episodes, 1)
    obs, _ = env.reset(seed=seed)
    gen = torch.Generator().manual_seed(seed)
    N = env.num_agents
    hidden = actor.initial_state(episodes * N)
    won = np.full(episodes, np.nan)
    while np.isnan(won).any():
        step = act(actor, obs_tensors(obs, torch.device("cpu")), hidden, deterministic=True)
        sample = step.dist.sample(gen)
        move = step.action.move if move_mode else sample.move
        engage = step.action.engage if engage_mode else sample.engage
        obs, _, _, _, info = env.step(move.view(episodes, N, 2), engage.view(episodes, N))
        done = info["episode_done"]
        first = done & np.isnan(won)
        won[first] = info["battle_won"][first]
        hidden = reset_hidden(step.out.hidden, done, N)
    return float(won.mean())


def main() -> None:
    parser = argparse.ArgumentParser(prog="python docs/action_split.py", description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("checkpoint")
    parser.add_argument("--episodes", type=int, default=100)
    parser.add_argument("--seed", type=int, default=1_000_000)
    args = parser.parse_args()
    ckpt = load_checkpoint(args.checkpoint)
    task = TaskSpec.from_config(ckpt["task"])
    actor = from_checkpoint(ckpt, args.checkpoint, VecEnv(task, 1, 1)).actor
    for move_mode, engage_mode, name in ((True, True, "deterministic"), (False, False, "sampled"),
                                         (True, False, "mode move, sampled engagement"),
                                         (False, True, "sampled move, mode engagement")):
        rate = win_rate(actor, task, args.episodes, args.seed, move_mode, engage_mode)
        print(f"{name:32s} win rate {rate:.2f}")


if __name__ == "__main__":
    main()
