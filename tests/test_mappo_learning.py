"""HGAP-MAPPO learns to beat the static opponent on arena_3v3: a short check in the default run, and the full
bounded check (``slow``).

    pytest tests/test_mappo_learning.py -s              # the short check; -s prints the curves
    pytest -m slow tests/test_mappo_learning.py -s      # the full check (three seeds, ~10 minutes)

The learners spawn 2.4 m from the opponents, just beyond weapon range (2 m): a policy that does not
drive at them, face them and fire never wins, and the initial policy wins 0%. The asserted win rate
is the **deterministic** one (the distribution's mode, what ``train.evaluate`` reports) on 100
fixed-seed episodes; the sampled policy's training win rate is printed beside it.

The full check bounds the move std, from 1 down to 0.1 over the run (``FULL_CONFIG``): without the bound the
deterministic policy fell back late on a third of the runs while the sampled one kept winning, so the check turned
on the CPU kernels; with it every seed that learns is at 0.99-1.00 at the budget under each kernel setting
(docs/reproducibility.md). Three seeds, and the median must reach the bar. The short check runs the default
learner (no bound): a bound that falls over its shorter budget leaves seed 0 without a reward to find.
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
    # the checks read the budget's last evaluation, and the short one was measured without the move-std bound
    "eval": {"every": 19_200, "episodes": 100, "stop_at": None}, "move_std_cap": None,
}


FULL_CONFIG = {**CONFIG, "move_std_cap": 1.0}
"""The full checks' config: ``CONFIG`` with the move std bounded from 1 down to ``move_std_cap_end`` (0.1)."""

SEEDS = (0, 1, 2)


def learning_curve(run_dir: Path) -> tuple[list[tuple[int, float, float, float]], list[tuple[int, float]]]:
    """A run's deterministic evaluations ``(env steps, win rate, return, wall s)`` and sampled training win rates."""
    with (run_dir / "metrics.csv").open() as f:
        rows = list(csv.DictReader(f))
    curve = [(int(r["env_steps"]), float(r["eval/win_rate"]), float(r["eval/return"]), float(r["wall_time"]))
             for r in rows if r["eval/win_rate"] != ""]
    sampled = [(int(r["env_steps"]), round(float(r["train/win_rate"]), 2)) for r in rows if r["train/win_rate"] != ""]
    return curve, sampled


def check_learns(finals: dict[int, float], curves: dict[int, list]) -> None:
    """The initial policy (almost) never wins, and the median seed ends at >= 90% deterministic wins."""
    for seed, curve in curves.items():
        assert curve[0][0] == 0 and curve[0][1] <= 0.1, f"seed {seed}: the initial policy should (almost) never win"
    assert not any(math.isnan(w) for w in finals.values())
    median = sorted(finals.values())[len(finals) // 2]
    assert median >= 0.9, f"median final deterministic win rate {median:.2f} < 0.9 over seeds: {finals}"


SHORT_BUDGET = 38_400
"""8 iterations: past the jump of every measured curve (docs/reproducibility.md), not yet at 90% wins."""
SHORT_MARGIN = 10.0
"""Deterministic evaluation return the best of the run's evaluations must gain over the initial policy's, which is
0 (it never closes in); the measured runs' won episodes returned 20."""


@pytest.mark.learning
def test_hgap_mappo_improves_on_arena_3v3_vs_static_within_a_short_budget(tmp_path: Path) -> None:
    """One seed, ``SHORT_BUDGET`` env steps, 50 evaluation episodes every 9.6k steps: the best evaluation's return
    (what ``best.pt`` keeps) beats the initial policy's by ``SHORT_MARGIN``."""
    out = train(MAPPO, {**CONFIG, "total_steps": SHORT_BUDGET, "eval": {"every": 9_600, "episodes": 50, "stop_at": None},
                        "run_dir": str(tmp_path / "run")})
    curve, sampled = learning_curve(Path(out["run_dir"]))
    print("\nenv steps | deterministic eval win rate | eval return | wall s")
    for steps, win, ret, wall in curve:
        print(f"{steps:>9} | {win:6.2f} | {ret:6.2f} | {wall:6.0f}")
    assert curve[0][0] == 0 and curve[-1][0] == SHORT_BUDGET, curve
    gain = max(ret for _, _, ret, _ in curve) - curve[0][2]
    assert gain >= SHORT_MARGIN, f"best evaluation return gained {gain:.2f} < {SHORT_MARGIN} over the initial policy: {curve}"


@pytest.mark.slow
def test_hgap_mappo_learns_arena_3v3_vs_static(tmp_path: Path) -> None:
    finals, curves = {}, {}
    for seed in SEEDS:
        out = train(MAPPO, {**FULL_CONFIG, "seed": seed, "run_dir": str(tmp_path / f"seed{seed}")})
        curves[seed], sampled = learning_curve(Path(out["run_dir"]))
        finals[seed] = out["eval"]["win_rate"]
        print(f"\nseed {seed}: env steps | deterministic eval win rate | eval return | wall s")
        for steps, win, ret, wall in curves[seed]:
            print(f"{steps:>9} | {win:6.2f} | {ret:6.2f} | {wall:6.0f}")
        print("sampled (training-episode) win rate per iteration:", sampled)
    check_learns(finals, curves)
