"""Bounded learning check: HGAP-MAPPO learns to beat the static opponent on arena_3v3 (slow: ~1.5 minutes).

    pytest -m slow tests/test_mappo_learning.py -s      # -s prints the curve

The learners spawn 2.4 m from the opponents, just beyond weapon range (2 m): a policy that does not
drive at them, face them and fire never wins, and the initial policy wins 0%. The asserted win rate
is the **deterministic** one (the distribution's mode, what ``train.evaluate`` reports) on 100
fixed-seed episodes; the sampled policy's training win rate is printed beside it.
"""

from __future__ import annotations

import csv
import math
from pathlib import Path

import pytest

from hgap_mj.algos.experiment import train
from hgap_mj.algos.mappo import MAPPO

BUDGET = 57_600
"""12 iterations of 16 arenas × 300 steps (the task's episode_limit)."""
CONFIG = {
    "task": {"name": "arena_3v3", "opponent": "static"},
    # Rollouts as long as an episode: against a static opponent nothing is rewarded until the learners close in,
    # and with the default 50-step rollouts of 16 arenas the normalised advantages of those reward-free steps
    # are noise that PPO follows (measured: 0% after 57.6k steps with rollout_length=50, 95% with 300).
    "rollout_length": 300, "num_envs": 16, "minibatch_size": 2048,
    "model": {"name": "hgap", "embed_dim": 32, "hidden_dim": 32, "init_log_std": -0.25},
    "critic": {"name": "hgap", "embed_dim": 32, "hidden_dim": 64},
    "seed": 0, "total_steps": BUDGET, "torch_threads": 1, "env_threads": 1, "progress": False, "tensorboard": False,
    "eval": {"every": 19_200, "episodes": 100},
}


@pytest.mark.slow
def test_hgap_mappo_learns_arena_3v3_vs_static(tmp_path: Path) -> None:
    out = train(MAPPO, {**CONFIG, "run_dir": str(tmp_path / "run")})
    with (Path(out["run_dir"]) / "metrics.csv").open() as f:
        rows = list(csv.DictReader(f))
    curve = [(int(r["env_steps"]), float(r["eval/win_rate"]), float(r["eval/return"]), float(r["wall_time"]))
             for r in rows if r["eval/win_rate"] != ""]
    sampled = [(int(r["env_steps"]), round(float(r["train/win_rate"]), 2)) for r in rows if r["train/win_rate"] != ""]
    print("\nenv steps | deterministic eval win rate | eval return | wall s")
    for steps, win, ret, wall in curve:
        print(f"{steps:>9} | {win:6.2f} | {ret:6.2f} | {wall:6.0f}")
    print("sampled (training-episode) win rate per iteration:", sampled)
    assert curve[0][0] == 0 and curve[0][1] <= 0.1, f"the initial policy should (almost) never win: {curve}"
    assert not math.isnan(out["eval"]["win_rate"])
    assert out["eval"]["win_rate"] >= 0.9, f"final deterministic win rate {out['eval']['win_rate']:.2f} < 0.9; {curve}"
