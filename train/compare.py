"""``python -m train.compare``: run a suite's grid of training runs in parallel, resume it, and tabulate it.

    python -m train.compare suite=smoke                      # every cell of train/conf/suite/smoke.yaml, one at a time
    python -m train.compare suite=agents jobs=2              # two cells at a time (Hydra's joblib launcher)
    python -m train.compare suite=agents jobs=2              # again after a stop: only unfinished cells run
    python -m train.compare suite=agents shard=1/3 out=results/agents-1     # one slice of the grid (e.g. per machine)
    python -m train.compare merge=[results/agents-1,results/agents-2,results/agents-3] out=results/agents

A suite (``train.suite.SuiteConfig``) is a grid of task × algorithm × model × seed with one budget and one set of
overrides for every cell. Each cell is one ``train.<algo>`` run in ``<out>/cells/<cell>/`` (config.yaml,
metrics.csv, checkpoints; its output in ``<out>/logs/<cell>.log``), and is finished once its ``done.json`` is
written (atomically, after the run). The cells still to run are launched as one Hydra multirun of this app
(``cell=<id>,<id>,...``) through the joblib launcher, ``jobs`` at a time; fine-tuning cells wait for the run
they start from. Then (after a Ctrl-C too) ``<out>`` gets results.md, results.csv, cells.csv, commands.sh, curves_<task>.png
(``train.results``) and marl_eval.json (``train.marl_eval``) of every finished cell. ``out`` defaults to ``results/<suite>`` and is pinned to its suite:
``<out>/suite.yaml`` holds the suite it was run with, and another one is refused there.

An interrupted MAPPO cell resumes from its last.pt (``resume=true``: bit-exact at its thread counts); an
interrupted MADDPG cell starts again from scratch, since its resume loses the replay buffer and would not be
the run its command reproduces.
"""

from __future__ import annotations

import contextlib
import datetime as _dt
import json
import os
import shutil
import subprocess
import sys
import time
import traceback
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Optional

import hydra
from hydra.core.config_store import ConfigStore
from hydra.core.global_hydra import GlobalHydra
from hydra.errors import HydraException
from omegaconf import DictConfig, ListConfig, OmegaConf
from omegaconf.errors import OmegaConfBaseException

from hgap_mj.algos.config import Algorithm

from hgap_mj.algos.experiment import train
from hgap_mj.atomic import atomic_write_text
from hgap_mj.env import TaskSpec
from train import marl_eval, results
from train.config import ALGORITHMS, register_configs
from train.suite import Cell, SuiteConfig, as_dict, cell_dir, parse_shard, plan, shard_cells, suite_names

CONF = Path(__file__).parent / "conf"
DONE = "done.json"
"""A cell's finished marker, in its run directory."""
EXACT_RESUME = ("mappo",)
"""Algorithms whose resume continues a run bit-exactly; an interrupted cell of another starts again."""
ALGOS: dict[str, type[Algorithm]] = {a.name: a for a in ALGORITHMS}


@dataclass
class CompareConfig:
    """``python -m train.compare``: a suite's grid of runs, its tables and curves."""

    suite: Optional[SuiteConfig] = None
    """The suite, a file of ``train/conf/suite`` (``suite=smoke``). Its fields can be overridden too
    (``suite.total_steps=...``, ``suite.grids.0.seeds=[0,1]``): ``<out>/suite.yaml`` keeps what ran."""
    jobs: int = 1
    """Cells run at once, each in its own process (Hydra's joblib launcher)."""
    shard: str = "1/1"
    """``i/n``: run only the i-th of n slices of the grid (1 <= i <= n); the n slices partition it, and a
    fine-tuning cell is in the slice of the run it starts from."""
    out: Optional[str] = None
    """Results folder; None: ``results/<suite name>``. Required with ``merge``."""
    merge: Any = None
    """A results folder or a list of them (``merge=[a,b]``), e.g. the shards of one suite: their finished cells are
    copied into ``out`` and tabulated together. Runs nothing."""
    cell: Optional[str] = None
    """Run this one cell of the suite pinned in ``out`` (what each job of the multirun does)."""
    allow_mixed_commits: bool = False
    """Tabulate cells that ran on different commits (``commit`` in their config.yaml) together; by default a
    folder whose cells ran on more than one is refused, since its rows would compare different code."""


def register_compare_configs() -> None:
    """Registers ``compare_config`` and the trainers' schemas (the cells' configs are composed from them)."""
    register_configs()
    ConfigStore.instance().store(name="compare_config", node=CompareConfig)


register_compare_configs()


# ------------------------------------------------------------------------------------------------ cells
def finished(out: Path, cell_id: str) -> bool:
    """Whether the cell's run finished (its ``done.json`` exists)."""
    return (cell_dir(out, cell_id) / DONE).is_file()


def compose_cell(cell: Cell, overrides: list[str]) -> DictConfig:
    """The cell's ``train.<algo>`` config composed from ``overrides``, as its command line would compose it."""
    if GlobalHydra.instance().is_initialized():  # inside this app: its config path is train/conf
        return hydra.compose(config_name=cell.algo, overrides=overrides)
    with hydra.initialize_config_dir(version_base=None, config_dir=str(CONF)):
        return hydra.compose(config_name=cell.algo, overrides=overrides)


def check_cells(cells: list[Cell], out: Path) -> None:
    """Composes and validates every cell's config (and its task), so that a bad key fails before any run.

    A cell must train its whole budget: a stop rule (``eval.stop_at``) would end its curve where it first scores
    well, which biases the areas under the curves and leaves the seeds on different evaluation schedules.

    Raises:
        ValueError: Naming the cell and the problem.
    """
    for cell in cells:
        try:
            cfg = ALGOS[cell.algo].config_cls.from_any(compose_cell(cell, cell.train_overrides(out)))
            TaskSpec.from_config(cfg.task)
            if cfg.eval.stop_at is not None:
                raise ValueError(f"eval.stop_at={cfg.eval.stop_at} would end the run before its budget; a suite's "
                                 "cells train their whole budget: add eval.stop_at=null to the suite's overrides")
        except (HydraException, OmegaConfBaseException, ValueError) as err:
            raise ValueError(f"cell {cell.id} (python -m train.{cell.algo} {' '.join(cell.overrides)}): "
                             f"{err}") from None


def run_cell(out: Path, cell_id: str) -> None:
    """Trains one cell of the suite pinned in ``out`` (a new run, a resumed one, or nothing if it finished).

    Its output goes to ``<out>/logs/<cell>.log``; ``done.json`` is written once the run finished.

    Raises:
        ValueError: No suite in ``out``, or no such cell.
        RuntimeError: The run failed (the traceback is in its log).
    """
    suite = load_suite(out)
    cells = {c.id: c for c in plan(suite)}
    if cell_id not in cells:
        raise ValueError(f"cell={cell_id}: suite {suite.name} has no such cell; its cells: {', '.join(cells)}")
    cell, run_dir = cells[cell_id], cell_dir(out, cell_id)
    if finished(out, cell_id):
        print(f"cell {cell_id}: already finished")
        return
    runner = [f"run_dir={run_dir}", "progress=false"]
    if cell.algo in EXACT_RESUME and (run_dir / "checkpoints" / "last.pt").is_file():
        how, overrides = "resuming from its last.pt", [*cell.overrides, *runner, "resume=true"]  # init_from: in last.pt
    else:
        how = "restarting from scratch" if run_dir.exists() else "starting"
        overrides = [*cell.train_overrides(out), *runner]
        shutil.rmtree(run_dir, ignore_errors=True)  # stopped before its first checkpoint, or without exact resume
    cfg = compose_cell(cell, overrides)
    log = out / "logs" / f"{cell_id}.log"
    log.parent.mkdir(parents=True, exist_ok=True)
    print(f"cell {cell_id}: {how} (log: {log})", flush=True)
    t0 = time.perf_counter()
    with log.open("a") as f, contextlib.redirect_stdout(f), contextlib.redirect_stderr(f):
        print(f"=== {_dt.datetime.now():%Y-%m-%d %H:%M:%S} {how}: {cell.command(out)}", flush=True)
        try:
            recorder = None
            if cfg.record.every:
                from viz.hooks import EvalRecorder

                recorder = EvalRecorder(every=cfg.record.every, episodes=cfg.record.episodes)
            train(ALGOS[cell.algo], cfg, eval_observer=recorder.evaluation if recorder else None)
        except Exception as err:
            traceback.print_exc()
            raise RuntimeError(f"cell {cell_id} failed ({type(err).__name__}: {err}); its log: {log}") from None
    if suite.final_episodes:
        with log.open("a") as f, contextlib.redirect_stdout(f), contextlib.redirect_stderr(f):
            evaluate_final(run_dir, cell.seed, suite.final_episodes)
    curve = results.read_run(run_dir)
    done = {"cell": cell_id, "command": cell.command(out), "agent_steps": curve.agent_steps,
            "finished": f"{_dt.datetime.now():%Y-%m-%d %H:%M:%S}"}
    atomic_write_text(run_dir / DONE, json.dumps(done, indent=1) + "\n")
    print(f"cell {cell_id}: finished in {time.perf_counter() - t0:.0f} s, final {curve.metric} "
          f"{100 * curve.rate[-1]:.1f}%, return {curve.ret[-1]:.2f}", flush=True)


FINAL_EVAL = "final_eval.json"
FINAL_SEED_OFFSET = 2_000_000
"""The final evaluation's episodes are seeded ``seed + FINAL_SEED_OFFSET``: other than the periodic evaluations'
(``seed + 1_000_000``)."""


def evaluate_final(run_dir: Path, seed: int, episodes: int) -> None:
    """Evaluates a finished run's last.pt on ``episodes`` deterministic episodes into ``<run_dir>/final_eval.json``."""
    from train import evaluate

    evaluate.run({"checkpoint": str(run_dir / "checkpoints" / "last.pt"),
                  "eval": {"episodes": episodes, "num_envs": min(50, episodes), "seed": seed + FINAL_SEED_OFFSET},
                  "torch_threads": 1, "env_threads": 1, "output": str(run_dir / FINAL_EVAL)})


# ------------------------------------------------------------------------------------------------ suites
def load_suite(out: Path) -> SuiteConfig:
    """The suite pinned in ``<out>/suite.yaml``.

    Raises:
        ValueError: If there is none.
    """
    path = out / "suite.yaml"
    if not path.is_file():
        raise ValueError(f"{str(out)!r} holds no suite.yaml: it is not the results folder of a suite "
                         "(python -m train.compare suite=<name> out=<folder> makes one)")
    return OmegaConf.to_object(OmegaConf.merge(OmegaConf.structured(SuiteConfig), OmegaConf.load(path)))


def pin_suite(out: Path, suite: SuiteConfig) -> None:
    """Writes ``<out>/suite.yaml``, or checks that the one there is ``suite``.

    Raises:
        ValueError: ``out`` was run with another suite config (the differing keys are named).
    """
    path = out / "suite.yaml"
    now = as_dict(suite)
    if path.is_file():
        before = as_dict(load_suite(out))
        diff = [f"{k}: {before[k]!r} (folder) vs {now[k]!r} (now)" for k in now if before[k] != now[k]]
        if diff:
            raise ValueError(f"{str(out)!r} holds the results of another suite config:\n  " + "\n  ".join(diff)
                             + "\nEvery cell of a folder shares one budget and config: choose another out=<folder>, "
                             "or drop the overrides")
        return
    out.mkdir(parents=True, exist_ok=True)
    atomic_write_text(path, OmegaConf.to_yaml(OmegaConf.create(now)))


NOT_RECORDED = "not recorded"
"""The commit of a cell whose config predates provenance records."""


def cell_commits(out: Path, cells: list[Cell]) -> dict[str, list[str]]:
    """The finished ``cells`` of ``out`` by the commit their config.yaml records (``<commit>+changes`` for a tree
    with uncommitted changes, ``NOT_RECORDED`` for a cell run before configs held one)."""
    commits: dict[str, list[str]] = {}
    for c in cells:
        if finished(out, c.id):
            config = OmegaConf.to_container(OmegaConf.load(cell_dir(out, c.id) / "config.yaml"))
            commit = config.get("commit") or NOT_RECORDED
            commits.setdefault(commit + ("+changes" if config.get("dirty") else ""), []).append(c.id)
    return commits


def tabulate(out: Path, suite: SuiteConfig, cells: list[Cell], allow_mixed_commits: bool = False) -> list[results.Row]:
    """Writes the tables and curves of every finished cell of ``out``; returns the table rows.

    Raises:
        ValueError: the finished cells ran on more than one commit, unless ``allow_mixed_commits``.
    """
    commits = cell_commits(out, cells)
    if len(commits) > 1 and not allow_mixed_commits:
        raise ValueError(f"{str(out)!r}: its cells ran on {len(commits)} commits ("
                         + "; ".join(f"{k}: {', '.join(v)}" for k, v in commits.items())
                         + "): rerun the odd ones on one commit, or pass allow_mixed_commits=true to tabulate them "
                           "together")
    curves = {c.id: results.read_run(cell_dir(out, c.id)) for c in cells if finished(out, c.id)}
    ran_on = "; ".join(f"`{k}` ({len(v)} cells)" for k, v in commits.items()) or "none yet"
    budgets = sorted({suite.total_steps if g.total_steps is None else g.total_steps for g in suite.grids})
    budget = (f"budget {budgets[0]:,} env steps per cell" if len(budgets) == 1 else
              f"budgets {', '.join(f'{b:,}' for b in budgets)} env steps per cell (by grid, `suite.yaml`)")
    lines = [f"{len(curves)} of {len(cells)} cells finished; {budget}. "
             f"Commit(s): {ran_on}. "
             "Every cell's overrides (`suite.yaml`; per algorithm and model after the common ones):\n\n",
             f"- all: `{' '.join(suite.overrides) or '(none)'}`\n",
             *(f"- {k}: `{' '.join(v)}`\n" for k, v in {**suite.algo_overrides, **suite.model_overrides}.items()), "\n"]
    rows = results.write_all(out, f"Suite `{suite.name}`", "".join(lines), cells, curves)
    marl_eval.write(out, cells, curves)
    return rows


def _hydra_value(s: str) -> str:
    """``s`` as a quoted Hydra override value (any path)."""
    return "'" + s.replace("\\", "\\\\").replace("'", "\\'") + "'"


def launch(out: Path, cells: list[Cell], jobs: int) -> None:
    """Runs ``cells`` as one Hydra multirun of this app (``cell=<id>,...``), ``jobs`` at a time (joblib launcher)."""
    cmd = [sys.executable, "-m", "train.compare", "--multirun", f"out={_hydra_value(str(out))}",
           "cell=" + ",".join(c.id for c in cells), f"hydra.launcher.n_jobs={min(jobs, len(cells))}",
           f"hydra.sweep.dir={_hydra_value(str(out / 'logs'))}"]
    subprocess.run(cmd, check=False)  # a failed cell fails the multirun once all ran; the caller counts done.json


def run_suite(suite: SuiteConfig, out: Path, jobs: int, shard: str, allow_mixed_commits: bool = False) -> list[str]:
    """Runs the unfinished cells of ``suite``'s shard in ``out``, then tabulates ``out``; returns the cells that failed.

    Raises:
        ValueError: A bad suite, shard, jobs or cell config, or ``out`` pinned to another suite (before any run).
    """
    i, n = parse_shard(shard)
    if jobs < 1:
        raise ValueError(f"jobs={jobs}: must be >= 1 (cells run at once)")
    cells = plan(suite)
    check_cells(cells, out)
    pin_suite(out, suite)
    mine = shard_cells(cells, i, n)
    done = {c.id for c in cells if finished(out, c.id)}
    pending = [c for c in mine if c.id not in done]
    part = f", shard {i}/{n}: {len(mine)}" if n > 1 else ""
    print(f"suite {suite.name}: {len(cells)} cells{part}; {len(mine) - len(pending)} finished, {len(pending)} to run, "
          f"{jobs} at a time, in {out}", flush=True)
    try:
        while pending:  # waves: a fine-tuning cell runs once the cell it starts from has finished
            ready = [c for c in pending if c.source is None or c.source in done]
            if not ready:
                break
            launch(out, ready, jobs)
            done |= {c.id for c in ready if finished(out, c.id)}
            pending = [c for c in pending if c not in ready]
    finally:  # after Ctrl-C too: the tables of the cells finished so far
        tabulate(out, suite, cells, allow_mixed_commits)
        print(f"tables: {out / 'results.md'}, {out / 'results.csv'}", flush=True)
    return [c.id for c in mine if c.id not in done]


def merge(folders: list[Path], out: Path, allow_mixed_commits: bool = False) -> None:
    """Copies the finished cells of ``folders`` (results of one suite, e.g. its shards) into ``out`` and tabulates it.

    Raises:
        ValueError: A folder without suite.yaml, folders of different suite configs, a cell finished in two, or
            cells of several commits (unless ``allow_mixed_commits``).
    """
    suites = [load_suite(f) for f in folders]
    for f, s in zip(folders[1:], suites[1:]):
        if as_dict(s) != as_dict(suites[0]):
            raise ValueError(f"merge: {str(f)!r} holds another suite config than {str(folders[0])!r} "
                             "(compare their suite.yaml); only results of one suite config merge")
    suite = suites[0]
    pin_suite(out, suite)
    cells = plan(suite)
    for cell in cells:
        if finished(out, cell.id):
            continue
        holders = [f for f in folders if finished(f, cell.id)]
        if len(holders) > 1:
            raise ValueError(f"merge: cell {cell.id} finished in {' and '.join(map(str, holders))}; keep one of them")
        if holders:
            dst = cell_dir(out, cell.id)
            tmp = dst.with_name(f".{cell.id}.merge.tmp")  # copied whole, then renamed: never half a cell
            shutil.rmtree(tmp, ignore_errors=True)
            shutil.copytree(cell_dir(holders[0], cell.id), tmp)
            shutil.rmtree(dst, ignore_errors=True)
            os.replace(tmp, dst)
            log = holders[0] / "logs" / f"{cell.id}.log"
            if log.is_file():
                (out / "logs").mkdir(exist_ok=True)
                shutil.copy2(log, out / "logs" / log.name)
    tabulate(out, suite, cells, allow_mixed_commits)
    print(f"merged {len(folders)} folders into {out}: {sum(finished(out, c.id) for c in cells)} of {len(cells)} "
          f"cells finished; tables: {out / 'results.md'}")


# ------------------------------------------------------------------------------------------------ entry point
def run(cfg: DictConfig) -> list[str]:
    """Dispatches on ``cell``, ``merge`` or ``suite``; returns the cells that failed (suite runs).

    Raises:
        ValueError: Bad input, with what to pass instead.
    """
    if cfg.cell is not None:
        if cfg.out is None:
            raise ValueError("cell= needs out=<the suite's results folder>")
        run_cell(Path(cfg.out), cfg.cell)
        return []
    if cfg.merge is not None:
        if cfg.suite is not None or cfg.out is None:
            raise ValueError("merge= takes the suite from each folder's suite.yaml: drop suite= and pass "
                             "out=<folder for the merged tables>")
        folders = list(cfg.merge) if isinstance(cfg.merge, ListConfig) else [cfg.merge]
        if not all(isinstance(f, str) for f in folders) or not folders:
            raise ValueError(f"merge={cfg.merge}: expected a folder or a list of folders, e.g. "
                             "merge=[results/a,results/b]")
        merge([Path(f) for f in folders], Path(cfg.out), cfg.allow_mixed_commits)
        return []
    if cfg.suite is None:
        raise ValueError(f"pass suite=<name> (one of {', '.join(suite_names())}) or merge=[<folder>,...] out=<folder>")
    suite: SuiteConfig = OmegaConf.to_object(cfg.suite)
    added = _extra_keys(OmegaConf.to_container(cfg.suite), as_dict(suite), "suite")
    if added:  # `+suite.<key>=` gets past the schema, and the dataclass would drop it
        raise ValueError(f"unknown suite key(s) {', '.join(added)}; a suite's keys are the fields of "
                         "train.suite.SuiteConfig")
    return run_suite(suite, Path(cfg.out or f"results/{suite.name}"), cfg.jobs, cfg.shard, cfg.allow_mixed_commits)


def _extra_keys(given: Any, known: Any, path: str) -> list[str]:
    """Keys of ``given`` (nested dicts and lists) that ``known`` lacks."""
    if isinstance(given, dict) and isinstance(known, dict):
        return [k for key, v in given.items()
                for k in ([f"{path}.{key}"] if key not in known else _extra_keys(v, known[key], f"{path}.{key}"))]
    if isinstance(given, list) and isinstance(known, list):
        return [k for i, (a, b) in enumerate(zip(given, known)) for k in _extra_keys(a, b, f"{path}.{i}")]
    return []


@hydra.main(version_base=None, config_path=str(CONF), config_name="compare")  # absolute: see __main__ below
def main(cfg: DictConfig) -> None:
    """Hydra entry point. Bad input ends with one ``error:`` line (exit 2), failed cells with exit 1, Ctrl-C
    with 130."""
    if cfg.cell is not None:  # a job of the multirun: let Hydra record a failure (the others still run)
        run(cfg)
        return
    try:
        failed = run(cfg)
    except ValueError as err:
        print(f"error: {err}", file=sys.stderr)
        sys.exit(2)
    except KeyboardInterrupt:  # the cells saved their last.pt
        print("\ninterrupted: run the same command again to go on (finished cells are kept)", file=sys.stderr)
        sys.exit(130)
    if failed:
        print(f"error: {len(failed)} cell(s) did not finish: {', '.join(failed)}; their logs are in "
              f"{Path(cfg.out or 'results/' + cfg.suite.name) / 'logs'}. Run the same command again to retry them",
              file=sys.stderr)
        sys.exit(1)


if __name__ == "__main__":
    from train.compare import main as compare_main  # by module name: joblib's workers unpickle the job by reference

    compare_main()
