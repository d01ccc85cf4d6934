"""Bounded learning check: HGAP-MAPPO learns to beat the static opponent on arena_3v3 (slow: ~2-3 minutes).

    pytest -m slow tests/test_mappo_learning.py -s      # -s prints the curve

The learners spawn 2.4 m from the opponents, just beyond weapon range (2 m): a policy that does not
drive at them, face them and fire never wins, and the initial policy wins 0%. The win rate asserted
is that of the policy as trained (actions sampled), evaluated on 32 fixed-seed episodes; the
deterministic (mean-action) win rate is printed too: at this budget the move std is still ~0.75
and the policy relies on it to swing onto off-axis targets, so the mean-action policy lags behind.
"""

from __future__ import annotations

import csv
import math
from pathlib import Path

import pytest

import hgap_mj
from hgap_mj.algos import mappo
from hgap_mj.algos.checkpoint import load_checkpoint, policy_from_checkpoint
from hgap_mj.algos.evaluation import evaluate_policy

BUDGET_ENV_STEPS = 57_600
"""12 iterations of 16 arenas × 300 steps (the task's episode_limit)."""
CONFIG = {
    "task": {"name": "arena_3v3", "opponent": "static"},
    "model": {"name": "hgap", "embed_dim": 32, "hidden_dim": 32, "init_log_std": -0.25},
    "critic": {"name": "hgap", "embed_dim": 32, "hidden_dim": 64},
    "seed": 0, "num_envs": 16, "total_steps": BUDGET_ENV_STEPS, "minibatch_size": 2048,
    "eval": {"every": 19_200, "episodes": 32, "num_envs": 32, "deterministic": False},
    "progress": False, "tensorboard": False,
}


@pytest.mark.slow
def test_hgap_mappo_learns_arena_3v3_vs_static(tmp_path: Path) -> None:
    out = mappo.train({**CONFIG, "run_dir": str(tmp_path / "run")})
    run = Path(out["run_dir"])
    with (run / "metrics.csv").open() as f:
        rows = [r for r in csv.DictReader(f)]
    curve = [(int(r["env_steps"]), float(r["eval/win_rate"]), float(r["eval/return"]), float(r["wall_time"]))
             for r in rows if r["eval/win_rate"] != ""]
    train_curve = [(int(r["env_steps"]), float(r["train/win_rate"])) for r in rows if r["train/win_rate"] != ""]
    env = hgap_mj.make_vec_env("arena_3v3", 32, opponent="static")
    ckpt = load_checkpoint(run / "checkpoints" / "last.pt")
    det = evaluate_policy(policy_from_checkpoint(ckpt, "last.pt", env), env, 32, seed=1_000_000, deterministic=True)
    print("\nenv steps | eval win rate (sampled actions) | eval return | wall s")
    for steps, win, ret, wall in curve:
        print(f"{steps:>9} | {win:6.2f} | {ret:6.2f} | {wall:6.0f}")
    print("training-episode win rate per iteration:", [(s, round(w, 2)) for s, w in train_curve])
    print(f"final deterministic (mean action) evaluation: {det.summary()}")
    assert curve[0][0] == 0 and curve[0][1] <= 0.1, f"the initial policy should (almost) never win: {curve}"
    assert not math.isnan(out["eval"]["win_rate"])
    assert out["eval"]["win_rate"] >= 0.8, f"final win rate {out['eval']['win_rate']:.2f} < 0.8; curve {curve}"
