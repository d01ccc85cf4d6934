"""``python -m train.compare``: the smoke suite end to end, the statistics on known data, resume, shards and merge."""

from __future__ import annotations

import csv
import dataclasses
import json
import math
import os
import shlex
import shutil
import subprocess
import sys
import time
from pathlib import Path

import pytest
from hydra import compose, initialize_config_dir
from omegaconf import OmegaConf

from hgap_mj.algos.config import to_plain
from hgap_mj.algos.runs import canonical_task

from hgap_mj.algos.experiment import TIMING_COLUMNS, train
from train import compare, results
from train.results import RunCurve
from train.suite import GridConfig, SuiteConfig, as_dict, cell_dir, parse_shard, plan, shard_cells

REPO = Path(__file__).resolve().parents[1]
CONF = REPO / "train" / "conf"
SMOKE_CELLS = ["arena_3v3-mappo-hgap-s0", "arena_3v3-mappo-hgap-s1", "arena_3v3-mappo-gru-s0",
               "arena_3v3-mappo-gru-s1", "arena_3v3-maddpg-hgap-s0"]


def _cli(args: list[str], cwd: Path) -> subprocess.Popen:
    env = {**os.environ, "PYTHONPATH": str(REPO), "OMP_NUM_THREADS": "1"}
    return subprocess.Popen([sys.executable, "-m", *args], cwd=cwd, env=env, stdout=subprocess.PIPE,
                            stderr=subprocess.STDOUT, text=True)


def _finish(p: subprocess.Popen, timeout: float = 300) -> str:
    out, _ = p.communicate(timeout=timeout)
    assert p.returncode == 0, out[-4000:]
    return out


def _compose_compare(overrides: list[str]):
    with initialize_config_dir(version_base=None, config_dir=str(CONF)):
        return compose("compare", overrides=overrides)


def _smoke_suite() -> SuiteConfig:
    return OmegaConf.to_object(_compose_compare(["suite=smoke"]).suite)


def _read_csv(path: Path, drop: tuple[str, ...] = results.TIMING_COLUMNS) -> list[dict[str, str]]:
    with path.open(newline="") as f:
        return [{k: v for k, v in row.items() if k not in drop} for row in csv.DictReader(f)]


def _section(md: str, title: str) -> str:
    return md.split(f"## {title}\n", 1)[1].split("\n## ", 1)[0]


def _tables(out: Path) -> tuple:
    """What two runs of one suite must agree on: every number but the machine's timings."""
    md = (out / "results.md").read_text()
    return (_read_csv(out / "results.csv"), _read_csv(out / "cells.csv"), _section(md, "Results"),
            md.split("\n", 1)[0])


def _metrics(run_dir: Path) -> list[dict[str, str]]:
    return _read_csv(run_dir / "metrics.csv", drop=TIMING_COLUMNS)


@pytest.fixture(scope="module")
def smoke(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """``python -m train.compare suite=smoke jobs=2`` as a user runs it: the suite file's own budget."""
    cwd = tmp_path_factory.mktemp("smoke")
    t0 = time.perf_counter()
    out = _finish(_cli(["train.compare", "suite=smoke", "jobs=2"], cwd))
    print(f"\nsuite=smoke jobs=2: {time.perf_counter() - t0:.1f} s wall\n{out[-1500:]}")
    return cwd / "results" / "smoke"


# ------------------------------------------------------------------------------------------- statistics
def _curve(rate: list[float], ret: list[float] | None = None, steps: list[int] | None = None) -> RunCurve:
    steps = steps or [100 * i for i in range(len(rate))]
    return RunCurve("win_rate", tuple(steps), tuple(rate), tuple(ret or [0.0] * len(rate)),
                    wall=tuple(s / 10 for s in steps), agent_steps=3000, final_eval=None, wall_s=10.0)


def test_t_interval_matches_known_values() -> None:
    """t_0.975 with 4 and 2 degrees of freedom is 2.776445 and 4.302653 (tables)."""
    lo, hi = results.t_interval([1.0, 2.0, 3.0, 4.0, 5.0])  # mean 3, s = sqrt(2.5)
    half = 2.776445 * math.sqrt(2.5) / math.sqrt(5)
    assert lo == pytest.approx(3 - half, abs=1e-5) and hi == pytest.approx(3 + half, abs=1e-5)
    steps, mean, low, high = results.mean_curve([_curve([0.0, 0.6]), _curve([0.0, 0.7]), _curve([0.0, 0.8])])
    half = 4.302653 * 0.1 / math.sqrt(3)
    assert steps == [0, 100] and mean[1] == pytest.approx(0.7)
    assert (low[1], high[1]) == pytest.approx((0.7 - half, 0.7 + half), abs=1e-6)
    assert (low[0], high[0]) == (0.0, 0.0)


def test_steps_to_threshold_is_the_first_evaluation_at_or_above() -> None:
    steps, values = [0, 100, 200, 300, 400], [0.0, 0.4, 0.5, 0.9, 0.7]
    assert results.steps_to(steps, values, 0.5) == 200  # at, not only above
    assert results.steps_to(steps, values, 0.8) == 300  # the first, though it falls back later
    assert results.steps_to(steps, values, 0.95) is None
    assert results.steps_to([0, 1], [0.0, (0.7 + 0.9 + 0.8) / 3], 0.8) == 1  # 0.7999...: float noise is not a miss


def test_rows_summarise_seeds_and_transfer_savings() -> None:
    """Rows from synthetic curves: final mean and t-interval over seeds, thresholds on the mean curve (and seeds
    that reach them alone), and the env steps fine-tuning saved against scratch."""
    suite = SuiteConfig(name="t", total_steps=400, grids=[
        GridConfig(label="pre", tasks=["arena_3v3"], models=["hgap"], seeds=[0, 1, 2]),
        GridConfig(label="scratch", tasks=["arena_5v5"], models=["hgap"], seeds=[0, 1, 2]),
        GridConfig(label="ft", init_from="pre", tasks=["arena_5v5"], models=["hgap"], seeds=[0, 1, 2])])
    cells = plan(suite)
    scratch = [[0.0, 0.2, 0.5, 0.8, 0.9], [0.0, 0.1, 0.4, 0.7, 0.75], [0.0, 0.3, 0.6, 0.9, 0.9]]
    ft = [[0.3, 0.8, 0.9, 0.9, 0.95], [0.2, 0.9, 0.9, 0.9, 1.0], [0.4, 0.7, 0.9, 0.9, 0.95]]
    curves = {c.id: _curve(s) for c, s in zip(cells[3:6], scratch)} | {c.id: _curve(s) for c, s in zip(cells[6:], ft)}
    curves |= {c.id: _curve([0.0, 1.0]) for c in cells[:2]}  # pre-training: seed 2 unfinished
    rows = results.summarise(cells, curves)
    assert [(r.label, r.task, r.seeds) for r in rows] == [("pre", "arena_3v3", 2), ("scratch", "arena_5v5", 3),
                                                          ("ft", "arena_5v5", 3)]
    s, f = rows[1], rows[2]
    half = 4.302653 * math.sqrt(0.0075) / math.sqrt(3)  # finals 0.9, 0.75, 0.9: s^2 = 0.0075
    assert s.final == pytest.approx((0.85, 0.85 - half, 0.85 + half)) and f.init_from == "arena_3v3 (pre)"
    # scratch mean curve 0, .2, .5, .8, .85: 50% at 200, 80% at 300 (one seed never reaches 80% alone)
    assert s.reach == ((200, 3), (300, 2)) and f.reach == ((100, 3), (100, 3))
    [t] = results.transfers(rows)
    assert (t.fine_tuned, t.scratch, t.pretrain) == (f, s, rows[0]) and t.pretrain_cost == (100, 10.0)
    assert t.costs(0.9) == ((100 + 200, 10.0 + 20.0), None)  # ft's mean curve: .3 .8 .9 .9 .967; scratch never
    assert results.saved(None, 300) is None and results.saved(100, None) is None and results.saved(450, 300) == -50
    # normalised AUCs (trapezoids over 0..400): ft 0.80625, 0.825, 0.79375; scratch 0.4875, 0.39375, 0.5625
    assert f.aucs == pytest.approx((0.80625, 0.825, 0.79375)) and s.aucs == pytest.approx((0.4875, 0.39375, 0.5625))
    assert f.auc.value == pytest.approx(0.808333, abs=1e-6) and f.auc.low <= f.auc.value <= f.auc.high
    assert f.final3.value == pytest.approx((0.91667 + 0.93333 + 0.91667) / 3, abs=1e-4)
    md = results.markdown("t", "", rows, cells, curves, [])
    assert "| ft | arena_5v5 | mappo | hgap | 3 | 80.8 [" in md
    assert ("| arena_5v5 | mappo | hgap | arena_3v3 (pre) | 30.0% | 0.0% | 100 (10 s) | 300 (30 s) / not reached / n/a |"
            in _section(md, "Transfer"))
    assert "| 96.7% ± " in _section(md, "Results")
    [comp] = results.comparisons(rows)  # arena_5v5: scratch (listed first) against ft, by grid label
    assert (comp.reference, comp.other, comp.varies) == (s, f, "label")
    assert comp.auc.probability.value == 0.0 and comp.auc.p_value == pytest.approx(1.0) and comp.holm_p == 1.0
    assert "| arena_5v5 | label | scratch mappo hgap | ft mappo hgap | 3 / 3 | 0.00 [0.00, 0.00] |" in md
    assert "not reached (" not in md
    assert "not reached (0/3 seeds)" in results.markdown("t", "", results.summarise(
        cells[3:6], {c.id: _curve([0.0, 0.1]) for c in cells[3:6]}), cells, curves, [])


# ------------------------------------------------------------------------------------------- bad input
def test_transfer_counts_the_pre_training_in_env_steps_and_wall_time() -> None:
    """Pre-training of 100 env steps (10 s); fine-tuned reaches 90% at 100 (10 s), scratch at 400 (40 s): the
    transfer costs 200 env steps and 20 s against 400 and 40, half of each saved. Zero-shot is its own column."""
    suite = SuiteConfig(name="t", total_steps=400, grids=[
        GridConfig(label="pre", tasks=["arena_3v3"], models=["hgap"], seeds=[0, 1]),
        GridConfig(label="scratch", tasks=["arena_5v5"], models=["hgap"], seeds=[0, 1]),
        GridConfig(label="ft", init_from="pre", tasks=["arena_5v5"], models=["hgap"], seeds=[0, 1])])
    cells = plan(suite)
    curves = {c.id: _curve([0.0, 1.0]) for c in cells[:2]}
    curves |= {c.id: _curve([0.0, 0.2, 0.5, 0.8, 0.96]) for c in cells[2:4]}
    curves |= {c.id: _curve([0.85, 0.96, 0.96, 0.96, 0.96]) for c in cells[4:]}
    [t] = results.transfers(results.summarise(cells, curves))
    assert t.costs(0.9) == ((200, 20.0), (400, 40.0)) and t.costs(0.95) == ((200, 20.0), (400, 40.0))
    [row] = results.transfer_rows([t])
    assert (row["zero_shot"], row["scratch_at_start"], row["pretrain_env_steps"]) == ("0.85", "0", "100")
    assert (row["saved_env_steps_pct_90"], row["saved_wall_pct_95"]) == ("50", "50")
    md = results.markdown("t", "", results.summarise(cells, curves), cells, curves, [])
    assert "| 85.0% | 0.0% | 100 (10 s) | 200 (20 s) / 400 (40 s) / 50% (50% of the wall time) |" in md


@pytest.mark.parametrize("shard", ["3/2", "0/2", "1/0", "2", "a/b"])
def test_a_bad_shard_is_refused_naming_the_form(shard: str) -> None:
    with pytest.raises(ValueError, match=f"shard={shard}: .*shard=1/"):
        parse_shard(shard)


@pytest.mark.parametrize("change, match", [
    ({"overrides": ["seed=3"]}, "the grid sets task, model, seed, total_steps"),
    ({"overrides": ["num_envs"]}, "not a 'key=value' override"),
    ({"model_overrides": {"transformer": ["model.embed_dim=8"]}}, "unknown model 'transformer'; choose from hgap"),
    ({"grids": [GridConfig(tasks=["arena_99"], models=["hgap"])]}, "unknown task 'arena_99'; choose from arena_3v3"),
    ({"grids": [GridConfig(tasks=["arena_3v3"], models=["hgap"], algos=["qmix"])]}, "unknown algorithm 'qmix'"),
    ({"grids": [GridConfig(tasks=["arena_5v5"], models=["hgap"], init_from="pre")]}, "init_from='pre' must be"),
    ({"grids": [GridConfig(tasks=["arena_3v3"], models=["hgap"])] * 2}, "appears twice; give the grids distinct"),
    ({"grids": [GridConfig(tasks=["arena_3v3"], models=["hgap"], total_steps=0)]}, "grids\\[0\\]: total_steps must be"),
])
def test_a_bad_suite_is_refused_naming_the_problem(change: dict, match: str) -> None:
    with pytest.raises(ValueError, match=match):
        plan(dataclasses.replace(_smoke_suite(), **change))


def test_bad_keys_fail_before_any_cell_runs(tmp_path: Path) -> None:
    with pytest.raises(Exception, match="Could not find 'suite/nope'(.|\n)*smoke"):
        _compose_compare(["suite=nope"])
    with pytest.raises(Exception, match="Could not override 'suite.budget'"):
        _compose_compare(["suite=smoke", "suite.budget=3"])
    with pytest.raises(ValueError, match="unknown suite key\\(s\\) suite.grids.1.size, suite.budget"):
        compare.run(_compose_compare(["suite=smoke", "+suite.budget=3", "+suite.grids.1.size=2"]))
    with pytest.raises(ValueError, match="pass suite=<name> \\(one of agents, algos, fullinfo, graph, population, smoke"):
        compare.run(_compose_compare([]))
    bad = dataclasses.replace(_smoke_suite(), overrides=["lr_actorr=1e-3"])  # composes for no cell
    with pytest.raises(ValueError, match="cell arena_3v3-mappo-hgap-s0 .*lr_actorr"):
        compare.run_suite(bad, tmp_path / "out", jobs=1, shard="1/1")
    assert not (tmp_path / "out").exists()


def test_a_cell_that_could_stop_before_its_budget_is_refused(tmp_path: Path) -> None:
    smoke = _smoke_suite()
    early = dataclasses.replace(smoke, overrides=[o for o in smoke.overrides if not o.startswith("eval.stop_at")])
    with pytest.raises(ValueError, match="cell arena_3v3-mappo-hgap-s0 .*eval.stop_at=0.95 would end the run before "
                                         "its budget.*add eval.stop_at=null"):
        compare.run_suite(early, tmp_path / "out", jobs=1, shard="1/1")
    assert not (tmp_path / "out").exists()


def test_a_results_folder_refuses_another_suite_config(tmp_path: Path) -> None:
    suite = _smoke_suite()
    compare.pin_suite(tmp_path, suite)
    compare.pin_suite(tmp_path, suite)  # the same: fine
    with pytest.raises(ValueError, match="total_steps: 640 \\(folder\\) vs 480 \\(now\\)"):
        compare.pin_suite(tmp_path, dataclasses.replace(suite, total_steps=480))


def test_cli_bad_input_is_one_error_line(tmp_path: Path) -> None:
    p = _cli(["train.compare", "suite=smoke", "shard=3/2"], tmp_path)
    out, _ = p.communicate(timeout=120)
    assert p.returncode == 2 and "error: shard=3/2: i must lie in 1..n" in out and "Traceback" not in out
    assert not (tmp_path / "results").exists()


def test_shards_partition_the_grid_and_keep_fine_tuning_with_its_source() -> None:
    suite = OmegaConf.to_object(_compose_compare(["suite=transfer"]).suite)
    cells = plan(suite)
    shards = [shard_cells(cells, i, 3) for i in (1, 2, 3)]
    assert sorted(c.id for s in shards for c in s) == sorted(c.id for c in cells)
    for s in shards:
        assert all(c.source is None or c.source in {x.id for x in s} for c in s)


# ------------------------------------------------------------------------------------------- end to end
def test_smoke_suite_writes_tables_curves_configs_and_commands(smoke: Path) -> None:
    rows = _read_csv(smoke / "results.csv", drop=())
    assert [(r["task"], r["algo"], r["model"], r["seeds"], r["metric"]) for r in rows] == [
        ("arena_3v3", "mappo", "hgap", "2", "win_rate"), ("arena_3v3", "mappo", "gru", "2", "win_rate"),
        ("arena_3v3", "maddpg", "hgap", "1", "win_rate")]
    cells = _read_csv(smoke / "cells.csv", drop=())
    assert [c["cell"] for c in cells] == SMOKE_CELLS
    # Rewards come in whole shots, so a near-initial policy's returns can coincide between seeds: the return
    # interval is open where the seeds' final returns differ and a point where they do not; one row at least differs.
    finals: dict[tuple[str, str], set[str]] = {}
    for c in cells:
        finals.setdefault((c["algo"], c["model"]), set()).add(c["final_return"])
    for r in rows:
        assert 0 <= float(r["final_ci_low"]) <= float(r["final_mean"]) <= float(r["final_ci_high"]) <= 1
        assert 0 <= float(r["final_eval_ci_low"]) <= float(r["final_eval_mean"]) <= float(r["final_eval_ci_high"]) <= 1
        assert r["final_eval_episodes"] == "4"
        low, mean, high = (float(r[k]) for k in ("return_ci_low", "return_mean", "return_ci_high"))
        assert (low < mean < high) if len(finals[r["algo"], r["model"]]) > 1 else (low == mean == high)
        assert float(r["wall_s"]) > 0 and float(r["agent_steps_per_s"]) > 0
    assert any(len(v) > 1 for v in finals.values())
    md = (smoke / "results.md").read_text()
    assert "5 of 5 cells finished; budget 640 env steps per cell" in md and "Student-t interval over seeds" in md
    assert "| arena_3v3 | maddpg | hgap | 1 |" in _section(md, "Results") and "![arena_3v3](curves_arena_3v3.png)" in md
    assert (smoke / "curves_arena_3v3.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    commands = [line for line in (smoke / "commands.sh").read_text().splitlines() if line.startswith("python")]
    assert commands == [c["command"] for c in cells]
    for cell, command in zip(cells, commands):
        run = cell_dir(smoke, cell["cell"])
        assert (run / "checkpoints" / "last.pt").is_file() and (run / compare.DONE).is_file()
        final = json.loads((run / compare.FINAL_EVAL).read_text())  # the final policy on its own 4 episodes
        assert final["episodes"] == 4 and final["seed"] == int(cell["seed"]) + compare.FINAL_SEED_OFFSET
        assert int(_read_csv(run / "metrics.csv")[-1]["env_steps"]) == 640
        saved = OmegaConf.to_container(OmegaConf.load(smoke / cell["config"]))
        args = shlex.split(command)
        assert args[:3] == ["python", "-m", f"train.{cell['algo']}"] and f"seed={cell['seed']}" in args
        with initialize_config_dir(version_base=None, config_dir=str(CONF)):  # the command composes the same run
            again = compare.ALGOS[cell["algo"]].config_cls.from_any(compose(cell["algo"], overrides=args[3:]))
        for key in ("total_steps", "seed", "num_envs", "eval", "torch_threads", "tensorboard"):
            assert saved[key] == to_plain(dataclasses.asdict(again))[key], key
        assert saved["task"]["episode_limit"] == again.task["episode_limit"] == 50
        assert {k: saved["model"][k] for k in again.model} == again.model
    multirun = OmegaConf.load(smoke / "logs" / "multirun.yaml").hydra.launcher  # cells ran through joblib
    assert multirun._target_.endswith("JoblibLauncher") and multirun.n_jobs == 2


def test_a_cell_command_from_commands_sh_reproduces_the_cell_bit_for_bit(smoke: Path, tmp_path: Path) -> None:
    """The first MAPPO cell's line of commands.sh, run in a fresh folder as a reader would: every evaluation,
    loss and statistic of its metrics.csv is the cell's (the wall-clock columns aside)."""
    lines = (smoke / "commands.sh").read_text().splitlines()
    command = lines[lines.index(f"# {SMOKE_CELLS[0]}") + 1]
    args = shlex.split(command)
    assert args[:3] == ["python", "-m", "train.mappo"]
    _finish(_cli(args[2:], tmp_path))
    [run] = list((tmp_path / "runs").glob("*/*/*/*"))
    again, cell = _metrics(run), _metrics(cell_dir(smoke, SMOKE_CELLS[0]))
    assert again[0]["eval/win_rate"] != "" and again[0]["eval/return"] == cell[0]["eval/return"]
    assert again == cell


def test_every_cell_records_the_code_it_ran_on_and_mixed_commits_are_refused(smoke: Path, tmp_path: Path) -> None:
    """Each cell's config.yaml holds the checkout's commit, whether it had changes, and the library versions;
    results.md names the commit. A folder whose cells ran on two commits is refused unless allowed."""
    commit = subprocess.run(["git", "-C", str(REPO), "rev-parse", "HEAD"], capture_output=True, text=True).stdout.strip()
    configs = [OmegaConf.to_container(OmegaConf.load(cell_dir(smoke, c) / "config.yaml")) for c in SMOKE_CELLS]
    assert {c["commit"] for c in configs} == {commit if (REPO / ".git").exists() else None}
    assert all(isinstance(c["dirty"], bool) or c["commit"] is None for c in configs)
    assert all(set(c["versions"]) == {"hgap_mj", "python", "torch", "mujoco", "numpy"} for c in configs)
    assert f"Commit(s): `{configs[0]['commit'] or compare.NOT_RECORDED}" in (smoke / "results.md").read_text()
    out = tmp_path / "mixed"
    shutil.copytree(smoke, out)
    other = cell_dir(out, SMOKE_CELLS[0]) / "config.yaml"
    config = OmegaConf.load(other)
    config.commit, config.dirty = "0" * 40, False
    other.write_text(OmegaConf.to_yaml(config))
    suite = compare.load_suite(out)
    with pytest.raises(ValueError, match=f"ran on 2 commits .*{'0' * 40}: {SMOKE_CELLS[0]}.*allow_mixed_commits=true"):
        compare.tabulate(out, suite, plan(suite))
    compare.tabulate(out, suite, plan(suite), allow_mixed_commits=True)
    assert f"`{'0' * 40}` (1 cells)" in (out / "results.md").read_text()


def test_outside_a_git_checkout_no_commit_is_claimed(monkeypatch: pytest.MonkeyPatch, tmp_path: Path) -> None:
    from hgap_mj import provenance

    monkeypatch.setattr(provenance, "CHECKOUT", tmp_path)  # an installed wheel: no .git above the package
    assert provenance.provenance()["commit"] is None and provenance.provenance()["dirty"] is None


def test_the_marl_eval_export_holds_every_run_on_one_schedule_with_its_final_evaluation(smoke: Path) -> None:
    doc = json.loads((smoke / "marl_eval.json").read_text())
    assert list(doc) == ["hgap_mj_arena_3v3"] and list(doc["hgap_mj_arena_3v3"]) == ["arena_3v3"]
    algos = doc["hgap_mj_arena_3v3"]["arena_3v3"]
    assert {a: sorted(runs) for a, runs in algos.items()} == {
        "mappo-hgap": ["seed_0", "seed_1"], "mappo-gru": ["seed_0", "seed_1"], "maddpg-hgap": ["seed_0"]}
    schedules = set()
    for algo, runs in algos.items():
        for seed, run in runs.items():
            cell = f"arena_3v3-{algo}-s{seed.removeprefix('seed_')}"
            curve = results.read_run(cell_dir(smoke, cell))
            steps = [k for k in run if k != "absolute_metrics"]
            assert steps == [f"step_{i}" for i in range(len(curve.steps))] and list(run)[-1] == "absolute_metrics"
            assert [run[k]["step_count"] for k in steps] == list(curve.steps)
            assert [run[k]["win_rate"] for k in steps] == [[r] for r in curve.rate]
            assert [run[k]["return"] for k in steps] == [[g] for g in curve.ret]
            final = json.loads((cell_dir(smoke, cell) / "final_eval.json").read_text())
            assert run["absolute_metrics"] == {"win_rate": [final["win_rate"]], "return": [final["mean_return"]]}
            schedules.add(tuple(curve.steps))
    assert len(schedules) == 1  # marl-eval aggregates runs only on a shared evaluation schedule


def test_two_shards_merged_give_the_tables_of_one_unsharded_run(smoke: Path, tmp_path: Path) -> None:
    shards = [tmp_path / "s1", tmp_path / "s2"]
    first = _cli(["train.compare", "suite=smoke", "shard=1/2", f"out={shards[0]}"], tmp_path)  # as on two machines
    assert compare.run_suite(_smoke_suite(), shards[1], jobs=1, shard="2/2") == []
    _finish(first)
    held = [{p.name for p in (d / "cells").iterdir()} for d in shards]
    assert not held[0] & held[1] and sorted(held[0] | held[1]) == sorted(SMOKE_CELLS)
    merged = tmp_path / "merged"
    compare.run(_compose_compare([f"merge=[{shards[0]},{shards[1]}]", f"out={merged}"]))
    assert _tables(merged) == _tables(smoke)
    assert _tables(shards[0]) != _tables(smoke)  # a shard alone holds only its cells
    with pytest.raises(ValueError, match="cell arena_3v3-mappo-hgap-s0 finished in .*s1 and .*merged; keep one"):
        compare.merge([shards[0], merged], tmp_path / "again")


def test_resuming_a_half_finished_suite_reruns_only_unfinished_cells(smoke: Path, tmp_path: Path,
                                                                     capfd: pytest.CaptureFixture) -> None:
    """Three cells finished, a MAPPO cell interrupted after its first iteration (it resumes, bit-exactly), and a
    MADDPG cell that never wrote done.json (it starts again): the re-run trains those two only."""
    out = tmp_path / "r"
    shutil.copytree(smoke, out)
    suite = compare.load_suite(out)
    cells = {c.id: c for c in plan(suite)}
    interrupted, restarted = "arena_3v3-mappo-hgap-s1", "arena_3v3-maddpg-hgap-s0"
    shutil.rmtree(cell_dir(out, interrupted))

    def stop(iteration: int, metrics: dict) -> None:
        if iteration == 1:
            raise KeyboardInterrupt

    cell = cells[interrupted]
    cfg = compare.compose_cell(cell, [*cell.train_overrides(out), f"run_dir={cell_dir(out, interrupted)}",
                                      "progress=false"])
    with pytest.raises(KeyboardInterrupt):
        train(compare.ALGOS["mappo"], cfg, callback=stop)
    (cell_dir(out, restarted) / compare.DONE).unlink()
    kept = [c for c in SMOKE_CELLS if c not in (interrupted, restarted)]
    files = (compare.DONE, "metrics.csv", "checkpoints/last.pt")
    stamps = {c: [(cell_dir(out, c) / f).stat().st_mtime_ns for f in files] for c in kept}
    capfd.readouterr()

    assert compare.run_suite(suite, out, jobs=1, shard="1/1") == []
    log = capfd.readouterr().out
    assert "5 cells; 3 finished, 2 to run" in log
    assert f"cell {interrupted}: resuming from its last.pt" in log
    assert f"cell {restarted}: restarting from scratch" in log
    for c in kept:  # not re-run: untouched, and their logs hold one run each
        assert [(cell_dir(out, c) / f).stat().st_mtime_ns for f in files] == stamps[c]
        assert (out / "logs" / f"{c}.log").read_text().count("=== ") == 1
    for c in (interrupted, restarted):  # the same numbers as the uninterrupted run
        assert _metrics(cell_dir(out, c)) == _metrics(cell_dir(smoke, c)), c
    assert _tables(out) == _tables(smoke)
    assert compare.run_suite(suite, out, jobs=1, shard="1/1") == []
    assert "5 finished, 0 to run" in capfd.readouterr().out


def test_an_interrupted_suite_still_tabulates_its_finished_cells(smoke: Path, tmp_path: Path,
                                                                monkeypatch: pytest.MonkeyPatch) -> None:
    """Ctrl-C while cells run: the interrupt goes on to the caller, and results.md holds the finished cells."""
    out = tmp_path / "r"
    shutil.copytree(smoke, out)
    for c in SMOKE_CELLS[:2]:
        (cell_dir(out, c) / compare.DONE).unlink()
    (out / "results.md").unlink()

    def interrupted(*_args) -> None:
        raise KeyboardInterrupt

    monkeypatch.setattr(compare, "launch", interrupted)
    with pytest.raises(KeyboardInterrupt):
        compare.run_suite(compare.load_suite(out), out, jobs=1, shard="1/1")
    assert f"3 of {len(SMOKE_CELLS)} cells finished" in (out / "results.md").read_text()


@pytest.mark.parametrize("name", ["smoke", "agents", "algos", "transfer", "fullinfo", "population", "graph", "tasks"])
def test_every_suite_file_plans_and_names_only_existing_tasks_and_models(name: str) -> None:
    suite = OmegaConf.to_object(_compose_compare([f"suite={name}"]).suite)
    cells = plan(suite)
    assert cells and len({c.id for c in cells}) == len(cells)
    if name == "graph":  # the grid's own override reaches its cells only
        complete = [c for c in cells if c.label == "complete"]
        assert len(complete) == 6 and all("model.graph=complete" in c.overrides for c in complete)
        assert not any("model.graph=complete" in c.overrides for c in cells if c.label == "sensed")
    if name == "algos":  # MADDPG's spread settings reach its spread cells only
        spread = {c.id for c in cells if "reward_scale=0.02" in c.overrides}
        assert len(cells) == 24 and spread == {c.id for c in cells if c.task == "spread_6" and c.algo == "maddpg"}
        assert len(spread) == 6
    if name == "tasks":  # a grid's budget replaces the suite's for its cells only
        budgets = {c.task: next(o for o in c.overrides if o.startswith("total_steps=")) for c in cells}
        assert budgets["arena_8v9"] == "total_steps=3072000" and budgets["spread_6"] == "total_steps=2048000"
        assert budgets["arena_5v5"] == "total_steps=1024000" and len(cells) == 27


def _flat(d: dict, prefix: str = "") -> dict:
    """A nested config as ``{"a.b": value}``."""
    out = {}
    for k, v in d.items():
        out.update(_flat(v, f"{prefix}{k}.") if isinstance(v, dict) else {f"{prefix}{k}": v})
    return out


RUNNER_KEYS = ("run_dir", "progress", "resume", "commit", "dirty", "versions")
"""Keys a cell's config holds as its runner set them (and its code's provenance), not as its command composes them."""


def resolved_task(cfg: dict) -> dict:
    """``cfg`` with its task as the full spec it resolves to (older cells spell the scenario keys flat)."""
    return {**cfg, "task": canonical_task(cfg["task"])}


@pytest.mark.parametrize("name", ["agents", "algos", "fullinfo", "graph", "transfer"])
def test_committed_results_ran_what_their_suite_and_commands_compose_today(name: str,
                                                                         monkeypatch: pytest.MonkeyPatch) -> None:
    """Each committed ``results/<suite>``: its pinned suite.yaml is the suite file's (so ``train.compare`` finishes
    or resumes it there), and every cell's recorded config is what its command composes now. Catches a changed
    default that the suite does not pin (the suite must then pin the old value, e.g. ``algo_overrides: {mappo:
    [epochs=5]}``, or its committed results no longer reproduce from commands.sh). Keys added to the trainers
    since a cell ran are absent from its record and skipped; so is ``init_from`` where the record resumed (it is in
    last.pt)."""
    monkeypatch.chdir(REPO)  # the suites ran from the checkout's root: their init_from paths are relative to it
    out = Path("results") / name
    suite = compare.load_suite(out)
    assert as_dict(suite) == as_dict(OmegaConf.to_object(_compose_compare([f"suite={name}"]).suite))
    absent = object()
    for cell in plan(suite):
        composed = _flat(resolved_task(OmegaConf.to_container(compare.compose_cell(cell, cell.train_overrides(out)))))
        ran = _flat(resolved_task(OmegaConf.to_container(OmegaConf.load(cell_dir(out, cell.id) / "config.yaml"))))
        skip = {*RUNNER_KEYS, *(["init_from"] if ran.get("resume") else [])}
        diff = {k: (v, composed.get(k)) for k, v in ran.items() if k not in skip and composed.get(k, absent) != v}
        assert not diff, f"{cell.id}: key: (ran, composed now) {diff}; pin the value in train/conf/suite/{name}.yaml"
