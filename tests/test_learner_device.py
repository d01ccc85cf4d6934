"""The learner on any torch device (``device=cpu|cuda``): clear errors, CPU checkpoints, resume on the same device.

The runs on ``cuda`` need a GPU and skip without one; the rest runs everywhere.
"""

from __future__ import annotations

from pathlib import Path

import pytest
import torch
from run_helpers import interrupt_at, metric_rows
from test_maddpg import tiny_config as maddpg_config
from test_mappo import tiny_config as mappo_config

import hgap_mj
from hgap_mj.algos import MADDPG, MAPPO, runs
from hgap_mj.algos.checkpoint import CheckpointError, load_checkpoint, policy_from_checkpoint
from hgap_mj.algos.evaluation import evaluate_policy
from hgap_mj.algos.experiment import train
from hgap_mj.algos.runs import host_copy
from hgap_mj.algos.mappo import MAPPOConfig

needs_cuda = pytest.mark.skipif(not torch.cuda.is_available(), reason="needs a CUDA GPU")


def tensors(x) -> list[torch.Tensor]:
    """Every tensor in a nested checkpoint dict."""
    if isinstance(x, dict):
        return [t for v in x.values() for t in tensors(v)]
    if isinstance(x, (list, tuple)):
        return [t for v in x for t in tensors(v)]
    return [x] if isinstance(x, torch.Tensor) else []



@pytest.mark.parametrize(("device", "error"), [
    ("banana", "device must be a torch device \\(cpu, cuda, cuda:<i>\\), got 'banana'"),
    ("meta", "the learner runs on cpu or cuda"),
    ("cuda:64", "cuda"),
])
def test_bad_device_is_refused_before_any_work(device: str, error: str) -> None:
    with pytest.raises(ValueError, match=error):
        MAPPOConfig.from_any({"device": device})


@pytest.mark.skipif(torch.cuda.is_available(), reason="this machine has a CUDA GPU")
def test_cuda_without_a_gpu_names_the_fix() -> None:
    with pytest.raises(ValueError, match="torch sees no CUDA GPU .* or use device=cpu"):
        MAPPOConfig.from_any({"device": "cuda"})


def test_resume_keeps_the_device_and_runs_older_than_the_key_resume_on_the_cpu() -> None:
    saved = {"seed": 0, "device": "cuda"}
    with pytest.raises(CheckpointError, match="device: 'cuda' \\(run\\) vs 'cpu' \\(now\\)"):
        runs.check_resume(saved, {"seed": 0, "device": "cpu"}, Path("last.pt"))
    runs.check_resume({"seed": 0}, {"seed": 0, "device": "cpu"}, Path("last.pt"))  # before `device` existed
    with pytest.raises(CheckpointError, match="device: not in the run's config .* the run had 'cpu'.* vs 'cuda' "
                                              "\\(now\\): pass device=cpu"):
        runs.check_resume({"seed": 0}, {"seed": 0, "device": "cuda"}, Path("last.pt"))


def test_checkpoint_copies_hold_cpu_tensors_that_share_nothing() -> None:
    device = "cuda" if torch.cuda.is_available() else "cpu"
    state = {"a": torch.ones(3, device=device), "b": [torch.zeros(2, device=device), 4], "c": {"d": "x"}}
    copied = host_copy(state)
    assert all(t.device.type == "cpu" for t in tensors(copied))
    state["a"].add_(1.0)
    assert torch.equal(copied["a"], torch.ones(3)) and copied["b"][1] == 4 and copied["c"] == {"d": "x"}


DEVICES = ["cpu", pytest.param("cuda", marks=needs_cuda)]


@pytest.mark.parametrize("device", DEVICES)
@pytest.mark.parametrize("algo,config", [(MAPPO, mappo_config), (MADDPG, maddpg_config)])
def test_run_on_a_device_resumes_there_exactly_and_its_checkpoint_acts_on_the_cpu(tmp_path: Path, device: str, algo,
                                                                                 config) -> None:
    full = Path(train(algo, config(tmp_path / "full", device=device))["run_dir"])
    ckpt = load_checkpoint(full / "checkpoints" / "last.pt")
    assert all(t.device.type == "cpu" for t in tensors(ckpt))

    part = tmp_path / "part"
    with pytest.raises(KeyboardInterrupt):
        train(algo, config(part, device=device), callback=interrupt_at(2))
    if device != "cpu":
        with pytest.raises(CheckpointError, match=f"device: '{device}' \\(run\\) vs 'cpu' \\(now\\)"):
            train(algo, config(part, resume=True))
    train(algo, config(part, resume=True, device=device))
    if algo is MAPPO:  # MADDPG's resume starts an empty replay buffer (tests/test_maddpg.py)
        assert metric_rows(part) == metric_rows(full)

    env = hgap_mj.make_vec_env("arena_3v3", 2, nthread=1, opponent="static", episode_limit=15)
    actor = policy_from_checkpoint(ckpt, full / "checkpoints" / "last.pt", env)
    assert next(actor.parameters()).device.type == "cpu"
    res = evaluate_policy(actor, env, episodes=2, seed=0)
    assert res.episodes == 2 and 0.0 <= res.win_rate <= 1.0


@pytest.mark.parametrize("algo, config", [(MAPPO, mappo_config), (MADDPG, maddpg_config)])
def test_training_on_an_env_whose_arrays_are_tensors_matches_the_numpy_env(monkeypatch, tmp_path: Path, algo,
                                                                             config) -> None:
    """MAPPO and MADDPG, their evaluations and a recording, on an env whose observations, rewards and infos are
    torch tensors (what a world on the learner's GPU gives; here on the CPU): the run takes them as they are and
    gives the numpy env's metrics, to the bit (torch's float64 maths differ from numpy's at most in the last
    bits, which the float32 observations round away)."""
    from env_helpers import use_torch_readouts

    from viz.hooks import EvalRecorder

    ref = train(algo, config(tmp_path / "numpy"))
    use_torch_readouts(monkeypatch, "cpu")
    got = train(algo, config(tmp_path / "torch"), eval_observer=EvalRecorder(every=1).evaluation)
    assert list(Path(got["run_dir"]).glob("recordings/*.rrd"))
    want_rows, got_rows = metric_rows(ref["run_dir"]), metric_rows(got["run_dir"])
    assert len(got_rows) == len(want_rows) > 1
    assert got_rows == want_rows
