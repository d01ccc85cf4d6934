"""The benchmark runs and reports the figures under the names the README and the issues use (not a timing test)."""

from __future__ import annotations

import json

import pytest

from hgap_mj import bench
from hgap_mj.bench import stepping, training


def test_bench_reports_physics_env_and_load_figures(tmp_path, capsys):
    out = tmp_path / "bench.json"
    results = bench.main(["--envs", "2", "--seconds", "0.05", "--json", str(out)])
    assert json.loads(out.read_text()) == results
    assert results["cores"] >= 1 and len(results["load_average"]) == 3
    assert "load average" in capsys.readouterr().out
    fig = results["B=2"]
    for key in ("raw_physics_steps_per_s", "world_physics_steps_per_s", "env_steps_per_s", "env_over_physics"):
        assert fig[key] > 0
    assert fig["env_over_physics"] >= 1.0  # the env step contains the physics step


def test_bench_task_override_measures_the_variant_and_records_it(tmp_path):
    """--task-override reaches the model, world and env figures (the control rate stays 20 Hz at 1/60 s x 3)."""
    results = bench.main(["--envs", "2", "--seconds", "0.05", "--task", "arena_3v3",
                          "--task-override", "timestep=0.016666666666666666", "substeps=3"])
    assert results["task_overrides"] == {"timestep": 1 / 60, "substeps": 3}
    assert results["model"]["substeps"] == 3 and results["model"]["timestep_s"] == 1 / 60
    assert results["model"]["control_hz"] == pytest.approx(20.0)
    fig = results["B=2"]
    # one control step is 3 physics steps now: raw physics steps per s are 3x the raw env steps per s
    assert fig["raw_physics_steps_per_s"] == pytest.approx(3 * fig["raw_env_steps_per_s"])


@pytest.mark.parametrize("item, message", [("nope=1", "unknown task key"), ("substeps", "KEY=VALUE"),
                                           ("substeps=abc", "substeps"), ("sim={backend: warp}", "--backend")])
def test_bench_task_override_refuses_bad_items_before_any_work(item, message, capsys):
    with pytest.raises(SystemExit):
        bench.main(["--task-override", item])
    assert message in capsys.readouterr().err


@pytest.mark.parametrize("mode", [["--ray"], ["--soak"], ["--soak-train", "1"]])
def test_bench_task_override_is_refused_where_the_bench_builds_its_own_configs(mode, capsys):
    with pytest.raises(SystemExit):
        bench.main([*mode, "--task-override", "substeps=3"])
    assert "not --ray or the soaks" in capsys.readouterr().err


def test_bench_profile_splits_an_env_step_into_sections_that_add_up(capsys):
    prof = bench.main(["--profile", "--envs", "3", "--profile-steps", "40"])
    assert "load average" in capsys.readouterr().out
    ms = {k.removeprefix("profile_ms/"): v for k, v in prof.items() if k.startswith("profile_ms/")}
    top = ("physics", "observe", "opponents", "scenario_act", "scenario_outcome", "action_checks")
    # every section ran, and the top-level ones do not overlap: the step's time outside them is left over
    assert all(ms[k] > 0 for k in top) and ms["other"] > 0
    assert ms["observe/line_of_sight"] + ms["observe/entity_rows"] + ms["observe/pair_geometry"] < ms["observe"]
    assert 1.0 < prof["profile_env_over_physics"]


def test_bench_peer_reports_both_rates_and_sim_time():
    pytest.importorskip("vmas")
    peer = stepping.bench_peer("arena_3v3", 2, 0.05, 1)
    assert peer["vmas_dt_s"] == pytest.approx(0.1)
    assert peer["ours_over_vmas"] == pytest.approx(peer["ours_env_steps_per_s"] / peer["vmas_env_steps_per_s"])
    assert peer["ours_over_vmas_sim_time"] == pytest.approx(
        peer["ours_over_vmas"] * peer["ours_control_dt_s"] / peer["vmas_dt_s"])


def test_bench_ray_reports_rollout_rates_per_worker_count_and_the_speedup():
    ray = pytest.importorskip("ray")
    ray.shutdown()  # the bench starts its own instance, with a CPU for each of its 3 workers
    try:
        out = training.bench_ray("arena_3v3", [1, 2], rounds=2, rollout_length=10, num_envs=4, process_steps=10)
    finally:
        ray.shutdown()
    for k in (1, 2):
        rounds = out[f"ray_rollout_agent_steps_per_s_{k}_workers_rounds"]
        assert len(rounds) == 2 and out[f"ray_rollout_agent_steps_per_s_{k}_workers"] == max(rounds) > 0
    assert out["processes_speedup_2_over_1"] > 0
    assert out["ray_speedup_2_over_1"] == pytest.approx(out["ray_rollout_agent_steps_per_s_2_workers"]
                                                        / out["ray_rollout_agent_steps_per_s_1_workers"])


def test_bench_train_alternates_random_action_windows_with_the_timed_iterations():
    """A window before every timed iteration and one after the last; the ratio is over their median."""
    out = bench.main(["--train", "--task", "arena_3v3", "--train-iterations", "2", "--seconds", "0.05",
                      "--train-config", "num_envs=2", "rollout_length=10", "minibatch_size=20", "epochs=1",
                      "model.hidden_dim=16"])
    # --train-config reaches the trainer: 2 arenas x 10 steps x 3 learners per iteration
    assert out["train_config"] == {"num_envs": 2, "rollout_length": 10, "minibatch_size": 20, "epochs": 1,
                                   "model": {"hidden_dim": 16}}
    assert out["iterations_timed"] == 2 and out["agent_steps_per_iteration"] == 2 * 10 * 3
    windows, walls = out["env_random_agent_steps_per_s_windows"], out["train_iteration_s_each"]
    assert len(windows) == 3 and min(windows) > 0 and len(walls) == 2 and min(walls) > 0
    assert out["env_random_agent_steps_per_s"] == pytest.approx(sorted(windows)[1])
    assert out["train_iteration_s"] == pytest.approx(sum(walls) / 2)
    # an iteration's time leaves the windows out, yet holds its env, acting and learning
    assert out["train_iteration_s"] >= out["train_env_s"] + out["train_inference_s"] + out["train_learn_s"]
    assert out["train_over_env"] == pytest.approx(out["train_agent_steps_per_s"] / out["env_random_agent_steps_per_s"])


@pytest.mark.parametrize("items, message", [
    (["epochs"], "KEY=VALUE"), (["nope=1"], "nope"), (["epochs=abc"], "epochs"),
    (["task.name=arena_3v3"], "--task"), (["device=cuda"], "--learner-device"), (["run_dir=/tmp/x"], "fixes it")])
def test_bench_train_config_refuses_bad_items_before_any_work(items, message, capsys):
    with pytest.raises(SystemExit):
        bench.main(["--train", "--train-config", *items])
    assert message in capsys.readouterr().err


def test_bench_train_config_is_refused_without_train(capsys):
    with pytest.raises(SystemExit):
        bench.main(["--profile", "--train-config", "epochs=4"])
    assert "--train only" in capsys.readouterr().err
