"""Hydra entry points: composed config = dataclass defaults, override validation, CLI train/resume/evaluate/multirun."""

from __future__ import annotations

import dataclasses
import json
import os
import subprocess
import sys
from pathlib import Path

import pytest
from hydra import compose, initialize_config_dir
from omegaconf import OmegaConf

import hgap_mj
from hgap_mj.algos.checkpoint import CheckpointError
from hgap_mj.algos.config import to_plain
from hgap_mj.algos.experiment import train
from hgap_mj.algos.mappo import MAPPO, MAPPOConfig
from hgap_mj.env import TaskSpec
from hgap_mj.env.task import legacy_keys
from hgap_mj.nets import AGENTS, CRITICS
from train.config import GROUPS, register_configs

REPO = Path(__file__).resolve().parents[1]
CONF = REPO / "train" / "conf"
TINY = ["task=arena_3v3", "task.opponent=static", "task.episode_limit=20", "rollout_length=10", "chunk_length=5",
        "num_envs=2", "epochs=1", "model.hidden_dim=16", "model.embed_dim=16", "critic.hidden_dim=16",
        "eval.episodes=2", "eval.num_envs=2", "env_threads=1", "progress=false",
        "tensorboard=false"]



def compose_cfg(name: str = "mappo", overrides: list[str] | tuple[str, ...] = ()):
    register_configs()
    with initialize_config_dir(version_base=None, config_dir=str(CONF)):
        return compose(name, overrides=list(overrides))


def net_defaults(cls: type) -> dict:
    return {k: v for k, v in to_plain(dataclasses.asdict(cls())).items() if k != "feature_names"}


def test_composed_config_equals_dataclass_defaults() -> None:
    cfg = OmegaConf.to_container(compose_cfg(), resolve=True)
    defaults = to_plain(dataclasses.asdict(MAPPOConfig()))
    assert {k: v for k, v in cfg.items() if k not in GROUPS} == {k: v for k, v in defaults.items() if k not in GROUPS}
    assert without_legacy_keys(cfg["task"]) == to_plain(dataclasses.asdict(hgap_mj.load_task(defaults["task"]["name"])))
    assert cfg["model"] == {"name": defaults["model"]["name"], **net_defaults(AGENTS["hgap"].config_cls)}
    assert cfg["critic"] == {"name": defaults["critic"]["name"], **net_defaults(CRITICS[defaults["critic"]["name"]].config_cls)}


def without_legacy_keys(task: dict) -> dict:
    """A composed task node without its scenario's flat keys of earlier versions, after checking they are null."""
    legacy = legacy_keys(task["scenario"])
    assert all(task[k] is None for k in legacy)
    return {k: v for k, v in task.items() if k not in legacy}


@pytest.mark.parametrize("task", hgap_mj.list_tasks())
def test_every_task_preset_is_a_group_option_with_its_full_spec(task: str) -> None:
    cfg = OmegaConf.to_container(compose_cfg(overrides=[f"task={task}"]))
    assert without_legacy_keys(cfg["task"]) == to_plain(dataclasses.asdict(hgap_mj.load_task(task)))


def test_scenario_rules_are_set_by_their_nested_keys_and_by_the_flat_keys_of_earlier_versions() -> None:
    for overrides, radius in ((["task.rules.radius=0.4"], 0.4), (["task.spread_radius=0.35"], 0.35),
                              (["task.rules.radius=0.4", "task.spread_radius=0.3"], 0.3)):
        cfg = OmegaConf.to_container(compose_cfg(overrides=["task=spread_3", *overrides]))
        assert TaskSpec.from_config(cfg["task"]).rules.radius == radius
    cfg = OmegaConf.to_container(compose_cfg(overrides=["task.reward_win=50", "task.rules.reward_kill=1"]))
    rules = TaskSpec.from_config(cfg["task"]).rules
    assert (rules.reward_win, rules.reward_kill, rules.reward_scale) == (50.0, 1.0, 20.0)
    with pytest.raises(Exception, match="rules.radius"):  # a key its scenario does not have
        compose_cfg(overrides=["task=arena_3v3", "task.rules.radius=0.4"])


def test_every_model_and_critic_is_a_group_option() -> None:
    for name, cls in AGENTS.items():
        assert OmegaConf.to_container(compose_cfg(overrides=[f"model={name}"]))["model"] == {"name": name, **net_defaults(cls.config_cls)}
    for name, cls in CRITICS.items():
        assert OmegaConf.to_container(compose_cfg(overrides=[f"critic={name}"]))["critic"] == {"name": name, **net_defaults(cls.config_cls)}


def test_overrides_reach_task_model_and_algorithm() -> None:
    cfg = MAPPOConfig.from_any(compose_cfg(overrides=["task=arena_3v3", "task.opponent=static", "task.sight_radius=2",
                                                      "model=gru", "model.hidden_dim=32", "lr_actor=3e-4",
                                                      "eval.episodes=7", "init_from=/x.pt", "seed=3"]))
    task = hgap_mj.load_task(cfg.task["name"], **{k: v for k, v in cfg.task.items() if k != "name"})
    assert (task.opponent, task.sight_radius, task.num_agents) == ("static", 2.0, 3)
    assert cfg.model["hidden_dim"] == 32 and cfg.lr_actor == 3e-4 and cfg.eval.episodes == 7 and cfg.seed == 3


@pytest.mark.parametrize("override, key", [
    ("learning_rate=1e-3", "learning_rate"),      # unknown key
    ("num_envs=many", "num_envs"),                # wrong type
    ("eval.episodes=lots", "episodes"),
    ("task.episode_limit=long", "episode_limit"),
    ("task.sight=3", "sight"),                    # unknown task key
    ("task=arena_99", "arena_99"),                # unknown preset
    ("model=transformer", "transformer"),         # unknown model
    ("model.embed_dim=wide", "embed_dim"),
    ("model.width=3", "width"),
    ("anneal_lr=maybe", "anneal_lr"),
])
def test_bad_override_fails_at_composition(override: str, key: str) -> None:
    with pytest.raises(Exception, match=key):
        compose_cfg(overrides=[override])


@pytest.mark.parametrize("override", ["lr_actor=inf", "lr_actor=nan", "lr_critic=-inf"])
def test_non_finite_learning_rates_are_refused_before_any_work(tmp_path: Path, override: str) -> None:
    cfg = compose_cfg(overrides=[override, f"run_dir={tmp_path / 'never'}"])
    with pytest.raises(ValueError, match=override.split("=")[0]):
        train(MAPPO, cfg)
    assert not (tmp_path / "never").exists()


def test_task_override_choices_are_validated_by_taskspec_before_any_work(tmp_path: Path) -> None:
    cfg = compose_cfg(overrides=["task.opponent=rocks", f"run_dir={tmp_path / 'never'}"])  # a str: composes
    with pytest.raises(ValueError, match="opponent"):
        train(MAPPO, cfg)
    assert not (tmp_path / "never").exists()


def _cli(args: list[str], cwd: Path, timeout: float = 120) -> subprocess.CompletedProcess:
    env = {**os.environ, "PYTHONPATH": str(REPO), "OMP_NUM_THREADS": "1"}
    return subprocess.run([sys.executable, "-m", *args], cwd=cwd, env=env, capture_output=True, text=True,
                          timeout=timeout)


def test_cli_bad_override_exits_before_any_work(tmp_path: Path) -> None:
    p = _cli(["train.mappo", "num_envs=many"], tmp_path)
    assert p.returncode != 0 and "num_envs" in p.stderr
    p = _cli(["train.mappo", "task.opponent=rocks", "progress=false"], tmp_path)
    assert p.returncode == 2 and "opponent" in p.stderr and "Traceback" not in p.stderr
    assert not (tmp_path / "runs").exists()


def test_cli_train_then_resume(tmp_path: Path) -> None:
    run = tmp_path / "run"
    p = _cli(["train.mappo", *TINY, "total_steps=40", "eval.every=20", f"run_dir={run}"], tmp_path)
    assert p.returncode == 0, p.stderr
    assert "--- config ---" in p.stdout and "lr_actor: 0.0005" in p.stdout and "[eval @ 40 env steps]" in p.stdout
    assert OmegaConf.load(run / "config.yaml").task.opponent == "static"
    assert [p.name for p in tmp_path.iterdir()] == ["run"]  # trainer.yaml's Hydra settings: Hydra writes nothing
    # resume extends the run; only the new budget is on the command line, the rest comes from the run
    p = _cli(["train.mappo", "resume=true", f"run_dir={run}", "total_steps=60"], tmp_path)
    assert p.returncode == 0, p.stderr
    assert "resuming" in p.stdout and "iteration 2" in p.stdout
    assert len((run / "metrics.csv").read_text().splitlines()) == 1 + 1 + 3  # header, start eval, 3 iterations


def _tiny_checkpoint(tmp_path: Path) -> Path:
    cfg = compose_cfg(overrides=[*TINY, "total_steps=20", "eval.at_start=false", f"run_dir={tmp_path / 'r'}"])
    return Path(train(MAPPO, cfg)["run_dir"]) / "checkpoints" / "last.pt"


def test_cli_evaluate_on_another_team_size_and_incompatible_task(tmp_path: Path) -> None:
    ckpt = _tiny_checkpoint(tmp_path)
    p = _cli(["train.evaluate", f"checkpoint={ckpt}", "eval.episodes=2", "eval.num_envs=2", "task=arena_5v5",
              "task.episode_limit=15", f"output={tmp_path / 'e.json'}"], tmp_path)
    assert p.returncode == 0, p.stderr
    assert "win rate" in p.stdout and "Wilson" in p.stdout and (tmp_path / "e.json").is_file()
    p = _cli(["train.evaluate", f"checkpoint={ckpt}", "task=arena_3v3", "task.lidar_rays=3"], tmp_path)
    assert p.returncode == 2 and "incompatible" in p.stderr


def test_cli_evaluate_applies_task_overrides_to_the_checkpoints_own_task(tmp_path: Path) -> None:
    """Without task=, +task.<key>= overrides change the checkpoint's own task (arena_3v3, static opponent, 20 steps)."""
    ckpt = _tiny_checkpoint(tmp_path)
    p = _cli(["train.evaluate", f"checkpoint={ckpt}", "eval.episodes=2", "eval.num_envs=2",
              "+task.opponent_difficulty=hard", "+task.episode_limit=7", f"output={tmp_path / 'e.json'}"], tmp_path)
    assert p.returncode == 0, p.stderr
    result = json.loads((tmp_path / "e.json").read_text())
    task = result["task_config"]
    assert (task["name"], task["opponent"], task["opponent_difficulty"], task["episode_limit"]) == (
        "arena_3v3", "static", "hard", 7)
    assert result["mean_length"] <= 7
    p = _cli(["train.evaluate", f"checkpoint={ckpt}", "+task.opponent_difficulty=nightmare"], tmp_path)
    assert p.returncode == 2 and "nightmare" in p.stderr and "hard" in p.stderr


def test_cli_multirun_sweep(tmp_path: Path) -> None:
    tiny = [o for o in TINY if not o.startswith(("model.embed_dim", "critic."))]
    p = _cli(["train.mappo", "-m", "seed=0,1", "model=hgap,gru", *tiny, "critic=mlp", "critic.hidden_dim=16",
              "total_steps=20", "eval.at_start=false"], tmp_path, timeout=300)
    assert p.returncode == 0, p.stderr
    runs = sorted(str(r.relative_to(tmp_path / "runs")) for r in (tmp_path / "runs").glob("arena_3v3/*/*/*"))
    assert [r.rsplit("-", 2)[0] for r in runs] == ["arena_3v3/mappo/gru/0", "arena_3v3/mappo/gru/1",
                                                   "arena_3v3/mappo/hgap/0", "arena_3v3/mappo/hgap/1"]
    for r in (tmp_path / "runs").glob("arena_3v3/*/*/*"):
        assert (r / "checkpoints" / "last.pt").is_file() and (r / "metrics.csv").is_file()


def test_evaluate_run_in_process(tmp_path: Path) -> None:
    from train.evaluate import run as evaluate

    ckpt = _tiny_checkpoint(tmp_path)
    res = evaluate({"checkpoint": str(ckpt), "eval": {"episodes": 3, "num_envs": 2}})
    assert res.episodes == 3 and 0.0 <= res.win_ci_low <= res.win_rate <= res.win_ci_high <= 1.0
    bad = tmp_path / "bad.pt"
    bad.write_bytes(ckpt.read_bytes()[:1000])
    with pytest.raises(CheckpointError, match="truncated"):
        evaluate({"checkpoint": str(bad)})


def test_record_every_writes_recordings(tmp_path):
    """`record.every=1` records an evaluation episode into <run_dir>/recordings through the viz hook."""
    import subprocess
    import sys

    run = tmp_path / "run"
    cmd = [sys.executable, "-m", "train.mappo", "task=arena_3v3", "task.opponent=static", "num_envs=2",
           "total_steps=600", "eval.every=600", "eval.episodes=1", "eval.num_envs=1", "record.every=1",
           "progress=false", "tensorboard=false", f"run_dir={run}", "model.embed_dim=16", "critic=mlp"]
    subprocess.run(cmd, check=True, capture_output=True, timeout=300)
    assert sorted(p.suffix for p in (run / "recordings").iterdir()) == [".rrd", ".rrd"]
