"""No lost runs: run-directory refusals, run paths per algorithm, no-op resumes, checkpoint validation, crash
leftovers, file modes."""

from __future__ import annotations

import os
import stat
from pathlib import Path

import pytest
import torch
import yaml

import hgap_mj
from hgap_mj.algos.checkpoint import MAX_ARCH_SIZE, CheckpointError, load_checkpoint, save_checkpoint
from hgap_mj.algos.experiment import train
from hgap_mj.algos.runs import check_resume, find_run_to_resume, transfer_weights
from hgap_mj.algos.mappo import MAPPO, MAPPOConfig
from hgap_mj.atomic import atomic_path, atomic_write_text
from test_mappo import tiny_config


@pytest.fixture(scope="module")
def finished_run(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A finished tiny run (80 env steps); tests copy it before changing anything."""
    run = tmp_path_factory.mktemp("finished") / "run"
    train(MAPPO, tiny_config(run))
    return run


def _copy_run(src: Path, dst: Path) -> Path:
    import shutil

    shutil.copytree(src, dst)
    return dst


def _snapshot(run: Path) -> dict[str, bytes]:
    return {str(p.relative_to(run)): p.read_bytes() for p in sorted(run.rglob("*")) if p.is_file()}


def test_new_run_refuses_a_non_empty_run_dir_and_a_file(tmp_path: Path) -> None:
    run = tmp_path / "old"
    run.mkdir()
    (run / "metrics.csv").write_text("precious\n")
    with pytest.raises(CheckpointError, match="is not empty \\(metrics.csv\\).*resume=true"):
        train(MAPPO, tiny_config(run))
    assert (run / "metrics.csv").read_text() == "precious\n" and sorted(p.name for p in run.iterdir()) == ["metrics.csv"]
    (tmp_path / "file").write_text("x")
    with pytest.raises(CheckpointError, match="is a file; pass a directory"):
        train(MAPPO, tiny_config(tmp_path / "file"))


def test_resume_without_last_pt_says_what_to_pass(tmp_path: Path) -> None:
    run = tmp_path / "run"
    run.mkdir()
    with pytest.raises(CheckpointError, match="holds no checkpoints/last.pt") as err:
        train(MAPPO, tiny_config(run, resume=True))
    assert "best.pt" not in str(err.value)  # best.pt cannot be resumed from


def test_no_op_and_failed_resumes_leave_every_file_alone(finished_run: Path, tmp_path: Path,
                                                         capsys: pytest.CaptureFixture) -> None:
    run = _copy_run(finished_run, tmp_path / "run")
    before = _snapshot(run)
    out = train(MAPPO, tiny_config(run, resume=True, total_steps=40))
    assert "nothing to do" in capsys.readouterr().out and out["iterations"] == 4
    assert _snapshot(run) == before
    with pytest.raises(CheckpointError, match="lr_actor"):
        train(MAPPO, tiny_config(run, resume=True, total_steps=200, lr_actor=1e-3))
    assert _snapshot(run) == before


def _as_algorithm(path: Path, algo: str) -> None:
    """Rewrites the checkpoint at ``path`` as if another algorithm had written it (a consistent digest)."""
    ckpt = load_checkpoint(path)
    ckpt["algo"] = algo
    save_checkpoint(path, ckpt)


def test_run_path_names_the_algorithm_and_resume_finds_only_its_own(tmp_path: Path, monkeypatch) -> None:
    monkeypatch.chdir(tmp_path)
    quick = {"total_steps": 20, "eval": {"at_start": False, "every": 0, "episodes": 1, "num_envs": 1}}
    run = Path(train(MAPPO, tiny_config(None, **quick))["run_dir"])
    assert run.parts[:4] == ("runs", "arena_3v3", "mappo", "hgap") and run.name.startswith("0-")
    other = Path("runs/arena_3v3/maddpg/hgap/0-99991231-235959")  # same task, model and seed, and newer
    _copy_run(run, other)
    _as_algorithm(other / "checkpoints" / "last.pt", "maddpg")
    assert find_run_to_resume("arena_3v3", "mappo", "hgap", 0) == run
    assert train(MAPPO, tiny_config(None, **quick, resume=True))["run_dir"] == str(run)
    with pytest.raises(CheckpointError, match="under runs/arena_3v3/mappo/gru/0-"):
        find_run_to_resume("arena_3v3", "mappo", "gru", 0)


def test_another_algorithms_checkpoint_is_never_resumed_but_its_actor_transfers(finished_run: Path,
                                                                               tmp_path: Path) -> None:
    run = _copy_run(finished_run, tmp_path / "run")
    last = run / "checkpoints" / "last.pt"
    _as_algorithm(last, "maddpg")
    before = _snapshot(run)
    with pytest.raises(CheckpointError, match="is a maddpg run, not mappo; continue it with python -m train.maddpg "
                                              "resume=true"):
        train(MAPPO, tiny_config(run, resume=True, total_steps=200))
    assert _snapshot(run) == before
    # init_from: the actor (same policy interface) is taken, the critic and normaliser are not
    cfg = MAPPOConfig.from_any(tiny_config(tmp_path / "new"))
    algo = MAPPO(cfg, hgap_mj.make_vec_env("arena_3v3", 2, nthread=1, opponent="static", episode_limit=15))
    critic = {k: v.clone() for k, v in algo.critic.state_dict().items()}
    msg = transfer_weights(last, algo.runner.env, algo)
    assert "actor loaded" in msg and "by maddpg" in msg and "everything else starts fresh" in msg
    ckpt = load_checkpoint(last)
    assert all(torch.equal(v, ckpt["actor"][k]) for k, v in algo.actor.state_dict().items())
    assert all(torch.equal(v, critic[k]) for k, v in algo.critic.state_dict().items())
    assert not all(torch.equal(v, ckpt["critic_state"][k]) for k, v in algo.critic.state_dict().items())


def test_a_resumed_fine_tune_still_records_the_checkpoint_it_began_from(finished_run: Path, tmp_path: Path) -> None:
    source = str(finished_run / "checkpoints" / "last.pt")
    run = tmp_path / "ft"
    train(MAPPO, tiny_config(run, init_from=source, total_steps=40))
    train(MAPPO, tiny_config(run, resume=True))  # init_from may not be passed again; the run keeps its own
    assert yaml.safe_load((run / "config.yaml").read_text())["init_from"] == source
    assert load_checkpoint(run / "checkpoints" / "last.pt")["config"]["init_from"] == source


def test_task_mismatch_on_resume_names_the_differing_keys(finished_run: Path, tmp_path: Path) -> None:
    run = _copy_run(finished_run, tmp_path / "run")
    cfg = tiny_config(run, resume=True, total_steps=200)
    cfg["task"] = {**cfg["task"], "episode_limit": 20}
    with pytest.raises(CheckpointError, match="task.episode_limit: 15 \\(run\\) vs 20 \\(now\\)") as err:
        train(MAPPO, cfg)
    assert "sight_radius" not in str(err.value)  # only the keys that differ, not the whole task


def test_a_run_from_before_a_task_key_existed_resumes_at_its_default_and_refuses_another(finished_run: Path,
                                                                                         tmp_path: Path) -> None:
    """A checkpoint written before TaskSpec had ``sim`` (its config lacks task.sim) resumes with the default
    backend; asking for another backend is a config change, named (with the value the run's config resolves to)."""
    run = _copy_run(finished_run, tmp_path / "run")
    last = run / "checkpoints" / "last.pt"
    ckpt = load_checkpoint(last)
    del ckpt["config"]["task"]["sim"]
    save_checkpoint(last, ckpt)
    train(MAPPO, tiny_config(run, resume=True, total_steps=200))
    assert load_checkpoint(last)["progress"]["env_steps"] >= 200
    now = load_checkpoint(last)["config"]
    now["task"]["sim"] = {"backend": "warp", "device": "cpu"}
    with pytest.raises(CheckpointError, match=r"task.sim: \{'backend': 'batch', 'device': 'cpu'\} \(run\) vs "
                                              r"\{'backend': 'warp', 'device': 'cpu'\}"):
        check_resume(ckpt["config"], now, last)


def test_flipped_bytes_in_a_weight_are_refused(finished_run: Path, tmp_path: Path) -> None:
    good = finished_run / "checkpoints" / "last.pt"
    weight = load_checkpoint(good)["actor"]["ego.move_mean.weight"]
    data = bytearray(good.read_bytes())
    at = data.find(weight.numpy().tobytes())
    assert at > 0
    data[at + 4: at + 12] = bytes(b ^ 0xFF for b in data[at + 4: at + 12])
    bad = tmp_path / "bad.pt"
    bad.write_bytes(bytes(data))
    flipped = torch.load(bad, weights_only=True)["actor"]["ego.move_mean.weight"]
    assert not torch.equal(flipped, weight)  # torch itself loads the damaged file silently
    with pytest.raises(CheckpointError, match="corrupt: its content does not match the SHA-256"):
        load_checkpoint(bad)


@pytest.mark.parametrize("damage, key", [
    (lambda c: c.update(model="hgap"), "'model'"),
    (lambda c: c["progress"].update(iteration="two"), "'progress.iteration'"),
    (lambda c: c["model"].pop("config"), "'model.config'"),
    (lambda c: c["obs_dims"].update(own_dim=True), "'obs_dims.own_dim'"),
    (lambda c: c["feature_names"].update(own="rel_x"), "'feature_names.own'"),
    (lambda c: c["actor"].update({"ego.move_mean.weight": [1.0]}), "'actor.ego.move_mean.weight'"),
    (lambda c: c["model"]["config"].update(hidden_dim=2**22), f"model.config.hidden_dim=4194304, outside 1..{MAX_ARCH_SIZE}"),
])
def test_mistyped_or_oversized_keys_are_named(finished_run: Path, tmp_path: Path, damage, key: str) -> None:
    ckpt = load_checkpoint(finished_run / "checkpoints" / "last.pt")
    damage(ckpt)
    crafted = tmp_path / "crafted.pt"
    save_checkpoint(crafted, ckpt)  # a consistent digest: only the layout checks can catch it
    with pytest.raises(CheckpointError, match=key.replace(".", "\\.").replace("(", "\\(")):
        load_checkpoint(crafted)


def test_resume_names_a_missing_critic_state(finished_run: Path, tmp_path: Path) -> None:
    run = _copy_run(finished_run, tmp_path / "run")
    last = run / "checkpoints" / "last.pt"
    ckpt = load_checkpoint(last)
    del ckpt["critic_state"]
    save_checkpoint(last, ckpt)
    with pytest.raises(CheckpointError, match="lacks 'critic_state'"):
        train(MAPPO, tiny_config(run, resume=True, total_steps=200))


def test_a_directory_given_as_checkpoint_points_at_its_file(finished_run: Path) -> None:
    with pytest.raises(CheckpointError, match=f"is a directory; pass the path of a .pt file, e.g. {finished_run}/checkpoints/best.pt"):
        load_checkpoint(finished_run)


def test_evaluate_without_checkpoint_says_how_to_pass_one() -> None:
    from train.evaluate import run

    with pytest.raises(ValueError, match="no checkpoint given: pass checkpoint="):
        run({})


def test_crash_leftovers_are_removed_and_files_get_the_normal_mode(finished_run: Path, tmp_path: Path) -> None:
    run = _copy_run(finished_run, tmp_path / "run")
    leftovers = [run / "checkpoints" / ".last.pt.k3j2.tmp", run / "checkpoints" / ".best.pt.x9.tmp",
                 run / ".metrics.csv.a1.tmp"]
    for p in leftovers:
        p.write_bytes(b"half a file")
    old = os.umask(0o022)
    try:
        train(MAPPO, tiny_config(run, resume=True, total_steps=100))
    finally:
        os.umask(old)
    assert not any(p.exists() for p in leftovers)
    assert not list(run.rglob("*.tmp"))
    for name in ("checkpoints/last.pt", "config.yaml", "curves.png"):
        assert stat.S_IMODE((run / name).stat().st_mode) == 0o644, name


def test_atomic_write_keeps_the_old_file_when_the_writer_fails(tmp_path: Path) -> None:
    target = tmp_path / "out.json"
    atomic_write_text(target, "old")
    with pytest.raises(RuntimeError, match="crash"):
        with atomic_path(target) as tmp:
            tmp.write_text("half")
            raise RuntimeError("crash")
    assert target.read_text() == "old" and sorted(p.name for p in tmp_path.iterdir()) == ["out.json"]


# ------------------------------------------------------------------------------ the stop rule
def test_stop_at_ends_the_run_at_the_first_evaluation_that_reaches_it(tmp_path: Path, monkeypatch: pytest.MonkeyPatch,
                                                                       capsys: pytest.CaptureFixture) -> None:
    """Evaluations after every iteration read 0 (start), 0.5, 0.95, ...: the run stops after iteration 2 with its
    checkpoint and metrics of that iteration, and ``resume=true eval.stop_at=null`` trains on to total_steps."""
    import dataclasses

    import hgap_mj.algos.experiment as experiment

    real, win_rates = experiment.evaluate_policy, iter([0.0, 0.5, 0.95, 1.0, 1.0])
    monkeypatch.setattr(experiment, "evaluate_policy",
                        lambda *a, **k: dataclasses.replace(real(*a, **k), win_rate=next(win_rates)))
    run = tmp_path / "run"
    out = train(MAPPO, tiny_config(run, eval={"every": 20, "episodes": 2, "num_envs": 2, "stop_at": 0.95}))
    assert out["iterations"] == 2 and out["eval"]["win_rate"] == 0.95
    assert "eval.stop_at=0.95: the win rate reached 0.95 at 40 env steps" in capsys.readouterr().out
    assert load_checkpoint(run / "checkpoints" / "last.pt")["progress"]["iteration"] == 2
    rows = (run / "metrics.csv").read_text().splitlines()[1:]
    assert [int(r.split(",")[0]) for r in rows] == [0, 1, 2]

    monkeypatch.setattr(experiment, "evaluate_policy", real)
    out = train(MAPPO, tiny_config(run, resume=True, eval={"every": 20, "episodes": 2, "num_envs": 2}))
    assert out["iterations"] == 4 and load_checkpoint(run / "checkpoints" / "last.pt")["progress"]["iteration"] == 4


@pytest.mark.parametrize("stop_at", [0.0, 1.5])
def test_a_stop_rule_outside_the_win_rates_is_refused_before_any_work(tmp_path: Path, stop_at: float) -> None:
    with pytest.raises(ValueError, match="eval.stop_at is a win rate in \\(0, 1\\]"):
        train(MAPPO, tiny_config(tmp_path / "run", eval={"stop_at": stop_at}))
    assert not (tmp_path / "run").exists()


def test_the_stop_rule_says_when_it_does_not_apply(tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    """Spread has no wins, and eval.every=0 has no periodic evaluation: both runs train to total_steps."""
    out = train(MAPPO, tiny_config(tmp_path / "spread", task={"name": "spread_3", "episode_limit": 15}))
    assert out["iterations"] == 4
    assert "eval.stop_at=0.95 does not apply (task 'spread_3' has no wins)" in capsys.readouterr().out
    train(MAPPO, tiny_config(tmp_path / "end", eval={"every": 0, "episodes": 2, "num_envs": 2}))
    assert "does not apply (eval.every=0 evaluates only at the end)" in capsys.readouterr().out
