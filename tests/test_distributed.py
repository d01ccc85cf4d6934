"""``distributed=ray``: MAPPO's and MADDPG's rollouts on Ray workers (a local Ray instance; skipped without Ray).

One worker is seeded as the plain run, so it must reproduce the plain run bit for bit (same torch threads), for
either algorithm; two workers must resume exactly (MAPPO; MADDPG's resume refills its replay, so only the workers'
rollouts continue exactly) and learn as the plain run does (the bounded learning check's bar).
"""

from __future__ import annotations

import importlib.util
from pathlib import Path

import pytest
import torch
from run_helpers import interrupt_at, metric_rows
from test_maddpg import tiny_config as tiny_maddpg_config
from test_mappo import tiny_config
from test_mappo_learning import BUDGET, FULL_CONFIG, SEEDS, check_learns, learning_curve

from hgap_mj.algos import MADDPG, MAPPO
from hgap_mj.algos.checkpoint import CheckpointError, load_checkpoint
from hgap_mj.algos.distributed import shard_sizes, worker_seed
from hgap_mj.algos.experiment import train
from hgap_mj.algos.mappo import MAPPOConfig

pytestmark = pytest.mark.skipif(importlib.util.find_spec("ray") is None,
                                reason='Ray is not installed: pip install -e ".[ray]"')


@pytest.fixture(autouse=True, scope="module")
def local_ray():
    """The trainers start a local Ray instance on first use; it is shut down after this module."""
    yield
    import ray

    ray.shutdown()



def test_shards_cover_every_arena_and_workers_draw_their_own_streams() -> None:
    assert shard_sizes(64, 3) == [22, 21, 21] and shard_sizes(5, 5) == [1] * 5
    seeds = [worker_seed(7, k) for k in range(4)]
    assert seeds[0] == 7 and len(set(seeds)) == 4 and worker_seed(8, 1) != seeds[1]


@pytest.mark.parametrize(("overrides", "error"), [
    ({"num_workers": 2}, "num_workers=2 needs distributed=ray"),
    ({"distributed": "ray", "num_workers": 3, "num_envs": 2}, "num_workers \\(3\\) must be at most num_envs \\(2\\)"),
    ({"distributed": "ray", "num_workers": 0}, "num_workers must be >= 1"),
    ({"distributed": "spark"}, "distributed must be none or ray, got 'spark'"),
])
def test_bad_distributed_configs_are_refused_before_any_work(overrides: dict, error: str) -> None:
    with pytest.raises(ValueError, match=error):
        MAPPOConfig.from_any(overrides)


@pytest.mark.parametrize("algorithm, config", [(MAPPO, tiny_config), (MADDPG, tiny_maddpg_config)],
                         ids=["mappo", "maddpg"])
def test_one_worker_reproduces_the_plain_run_exactly(algorithm, config, tmp_path: Path) -> None:
    plain = train(algorithm, config(tmp_path / "plain", torch_threads=1))
    ray1 = train(algorithm, config(tmp_path / "ray", torch_threads=1, distributed="ray", num_workers=1))
    assert metric_rows(plain["run_dir"]) == metric_rows(ray1["run_dir"])
    a = load_checkpoint(Path(plain["run_dir"]) / "checkpoints" / "last.pt")
    b = load_checkpoint(Path(ray1["run_dir"]) / "checkpoints" / "last.pt")
    for key in a["actor"]:
        assert torch.equal(a["actor"][key], b["actor"][key]), key
    assert len(b["runner"]["workers"]) == 1


def test_two_workers_resume_exactly_and_refuse_another_worker_count(tmp_path: Path) -> None:
    config = {"torch_threads": 1, "distributed": "ray", "num_workers": 2}
    full = train(MAPPO, tiny_config(tmp_path / "full", **config))
    plain = train(MAPPO, tiny_config(tmp_path / "plain", torch_threads=1))
    assert metric_rows(full["run_dir"]) != metric_rows(plain["run_dir"])  # worker 1 draws its own stream

    part = tmp_path / "part"
    with pytest.raises(KeyboardInterrupt):
        train(MAPPO, tiny_config(part, **config), callback=interrupt_at(2))
    with pytest.raises(CheckpointError, match="num_workers: 2 \\(run\\) vs 1 \\(now\\)"):
        train(MAPPO, tiny_config(part, resume=True, **{**config, "num_workers": 1}))
    train(MAPPO, tiny_config(part, resume=True, **config))
    assert metric_rows(part) == metric_rows(full["run_dir"])


@pytest.mark.slow
def test_two_ray_workers_learn_arena_3v3_vs_static_as_the_plain_run_does(tmp_path: Path) -> None:
    """The bounded learning check (``tests/test_mappo_learning.py``: the median of three seeds ends at >= 90%
    deterministic wins after 57.6k env steps) with its 16 arenas stepped by two Ray workers."""
    finals, curves = {}, {}
    for seed in SEEDS:
        out = train(MAPPO, {**FULL_CONFIG, "seed": seed, "distributed": "ray", "num_workers": 2,
                            "run_dir": str(tmp_path / f"seed{seed}")})
        curves[seed], _ = learning_curve(Path(out["run_dir"]))
        finals[seed] = out["eval"]["win_rate"]
        print(f"\nseed {seed}: env steps, deterministic win rate:", [(c[0], c[1]) for c in curves[seed]])
        assert curves[seed][-1][0] >= BUDGET
    check_learns(finals, curves)


def test_two_maddpg_workers_train_checkpoint_and_continue_their_rollouts_on_resume(tmp_path: Path) -> None:
    """Each worker's rollout state (env, hidden states, RNG, pending sequences, exploration noise) is in the
    checkpoint: the first iteration after a resume collects exactly what the uninterrupted run collected then
    (its updates differ afterwards: the replay buffer is refilled)."""
    config = {"torch_threads": 1, "distributed": "ray", "num_workers": 2}
    full = train(MADDPG, tiny_maddpg_config(tmp_path / "full", **config))
    plain = train(MADDPG, tiny_maddpg_config(tmp_path / "plain", torch_threads=1))
    assert metric_rows(full["run_dir"]) != metric_rows(plain["run_dir"])  # worker 1 draws its own stream
    ckpt = load_checkpoint(Path(full["run_dir"]) / "checkpoints" / "last.pt")
    assert len(ckpt["runner"]["workers"]) == 2
    assert {"pending", "noise", "env", "gen"} <= set(ckpt["runner"]["workers"][1])

    part = tmp_path / "part"
    with pytest.raises(KeyboardInterrupt):
        train(MADDPG, tiny_maddpg_config(part, **config), callback=interrupt_at(2))
    train(MADDPG, tiny_maddpg_config(part, resume=True, **config))
    first = {run: next(r for r in metric_rows(run) if r["iteration"] == "3") for run in (part, full["run_dir"])}
    resumed, uninterrupted = first[part], first[full["run_dir"]]
    rollout = [k for k in resumed if k.startswith("train/")]
    assert resumed["train/episodes"] != "0"  # an episode ended in it: the statistics are not all nan
    assert {k: resumed[k] for k in rollout} == {k: uninterrupted[k] for k in rollout}

