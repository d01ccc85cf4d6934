"""Comparison suites (``train/conf/suite/<name>.yaml``): the grid of cells, their overrides, commands and shards.

A suite states one budget (``total_steps``, which a grid may replace for its tasks), one set of overrides for
every cell, and one or more grids; every combination of a grid's tasks, algorithms, models and seeds is one cell,
i.e. one training run of ``python -m train.<algo>``. A grid with ``init_from: <label>`` fine-tunes: each of its cells starts from the
final ``checkpoints/last.pt`` of the cell of grid ``<label>`` with the same algorithm, model and seed.
"""

from __future__ import annotations

import dataclasses
import itertools
import re
import shlex
from dataclasses import dataclass, field
from pathlib import Path
from typing import Optional

from omegaconf import MISSING

from hgap_mj.env import list_tasks
from hgap_mj.nets import AGENTS
from train.config import ALGORITHMS

SET_PER_CELL = ("task", "model", "seed", "total_steps", "run_dir", "resume", "init_from", "progress")
"""Keys a suite's overrides may not set: the grid sets them per cell, or the cell runner does."""


@dataclass
class GridConfig:
    """One block of a suite: every combination of its tasks, algorithms, models and seeds is a cell."""

    tasks: list[str] = MISSING
    """Task presets (``tasks/*.yaml``)."""
    models: list[str] = MISSING
    """Agent networks (hgap, gru, hpn, updet, deepset)."""
    algos: list[str] = field(default_factory=lambda: ["mappo"])
    """Algorithms (mappo, maddpg)."""
    seeds: list[int] = field(default_factory=lambda: [0, 1, 2])
    """Seeds: the table's mean and confidence interval are over these."""
    label: str = ""
    """Names this grid's rows in the tables and prefixes its cell ids (``<label>-<task>-...``); needed when two
    grids share a task, algorithm and model (transfer: fine-tuned and from scratch)."""
    overrides: list[str] = field(default_factory=list)
    """Overrides for this grid's cells, after the suite's, e.g. a model variant (``model.graph=complete``); give
    the grid a ``label`` so its rows are told apart."""
    init_from: Optional[str] = None
    """Label of an earlier grid with one task: each cell starts from the final ``checkpoints/last.pt`` of that
    grid's cell with the same algorithm, model and seed (``init_from=`` of the runner), after it finished."""
    total_steps: Optional[int] = None
    """This grid's budget in env steps, for tasks that need another than the suite's (None: the suite's)."""


@dataclass
class SuiteConfig:
    """A comparison suite: the grid, and the one budget and set of hyperparameters every cell shares."""

    name: str = MISSING
    """The suite's name: its results go to ``results/<name>`` unless ``out=`` says otherwise."""
    total_steps: int = MISSING
    """The budget of every cell, in env steps."""
    overrides: list[str] = field(default_factory=list)
    """Overrides of ``python -m train.<algo>`` for every cell (``num_envs=32``, ``task.opponent=static``)."""
    algo_overrides: dict[str, list[str]] = field(default_factory=dict)
    """Overrides for the cells of one algorithm (its own hyperparameters), after ``overrides``."""
    model_overrides: dict[str, list[str]] = field(default_factory=dict)
    """Overrides for the cells of one model (its own sizes), after ``algo_overrides``."""
    grids: list[GridConfig] = MISSING
    """The grids, run in this order (a grid named by a later ``init_from`` runs first)."""
    final_episodes: int = 200
    """After a cell trains, its final policy (``last.pt``) is evaluated deterministically on this many episodes,
    other ones than the periodic evaluations' (``final_eval.json``; 0: not): the secondary metric, with far less
    evaluation noise than one periodic evaluation of 50 episodes."""


@dataclass(frozen=True)
class Cell:
    """One training run of a suite."""

    id: str
    """``[<label>-]<task>-<algo>-<model>-s<seed>``: its folder under ``<out>/cells``."""
    label: str
    task: str
    algo: str
    model: str
    seed: int
    overrides: tuple[str, ...]
    """Every override of ``python -m train.<algo>`` but ``init_from`` and ``run_dir``, in command-line order."""
    source: Optional[str] = None
    """Id of the cell whose final checkpoint this one starts from (``init_from``)."""

    def train_overrides(self, out: Path) -> list[str]:
        """The runner's overrides: ``overrides`` plus ``init_from=<source cell's last.pt>``."""
        return [*self.overrides, *([f"init_from={checkpoint_of(out, self.source)}"] if self.source else [])]

    def command(self, out: Path) -> str:
        """The shell command that reproduces this cell (into a new ``runs/`` folder: no ``run_dir``)."""
        return shlex.join(["python", "-m", f"train.{self.algo}", *self.train_overrides(out)])


def cell_dir(out: Path, cell_id: str) -> Path:
    """The run directory of a cell."""
    return out / "cells" / cell_id


def checkpoint_of(out: Path, cell_id: str) -> Path:
    """A cell's final checkpoint (what a fine-tuning cell starts from)."""
    return cell_dir(out, cell_id) / "checkpoints" / "last.pt"


def suite_names() -> list[str]:
    """The suites in ``train/conf/suite``."""
    return sorted(p.stem for p in (Path(__file__).parent / "conf" / "suite").glob("*.yaml"))


def _check_overrides(where: str, overrides: list[str]) -> None:
    for o in overrides:
        key = o.split("=", 1)[0].lstrip("+~")
        if "=" not in o or key in SET_PER_CELL:  # task.<key>= and model.<key>= are fine: the same for every cell
            raise ValueError(f"suite {where}: {o!r} is not a 'key=value' override of a key the suite may set; "
                             f"the grid sets {', '.join(SET_PER_CELL[:4])} per cell (task.<key>= and model.<key>= "
                             "are fine) and the cell runner sets run_dir, resume, init_from and progress")


def _require_known(where: str, names: list[str], known: list[str], what: str) -> None:
    unknown = [n for n in names if n not in known]
    if unknown:
        raise ValueError(f"suite {where}: unknown {what} {', '.join(map(repr, unknown))}; choose from "
                         f"{', '.join(known)}")


def _check_grid(where: str, grid: GridConfig, earlier: dict[str, GridConfig], algos: list[str]) -> GridConfig | None:
    """Checks a grid's names; returns the grid it fine-tunes from (``init_from``), if any."""
    if not re.fullmatch(r"[A-Za-z0-9_]*", grid.label):
        raise ValueError(f"suite {where}: label {grid.label!r} may hold only letters, digits and '_' (it names "
                         "folders and Hydra override values)")
    _require_known(where, list(grid.tasks), list_tasks(), "task")
    _require_known(where, list(grid.models), list(AGENTS), "model")
    _require_known(where, list(grid.algos), algos, "algorithm")
    if not (grid.tasks and grid.models and grid.algos and grid.seeds):
        raise ValueError(f"suite {where}: tasks, models, algos and seeds must each name at least one")
    if grid.init_from is None:
        return None
    source = earlier.get(grid.init_from)
    if source is None or len(source.tasks) != 1:
        raise ValueError(f"suite {where}: init_from={grid.init_from!r} must be the label of an earlier grid with "
                         f"one task; earlier labels: {', '.join(repr(k) for k in earlier) or 'none'}")
    return source


def plan(suite: SuiteConfig) -> list[Cell]:
    """Every cell of ``suite``, grid by grid (tasks, then algorithms, models and seeds), sources before users.

    Raises:
        ValueError: An unknown task, model or algorithm, an override of a per-cell key, an ``init_from`` that
            names no earlier grid (or one with several tasks, or without the cell's algorithm, model and seed),
            or two cells with the same id (give the grids distinct labels).
    """
    algos = [a.name for a in ALGORITHMS]
    if suite.total_steps < 1:
        raise ValueError(f"suite {suite.name}: total_steps must be >= 1, got {suite.total_steps}")
    if suite.final_episodes < 0:
        raise ValueError(f"suite {suite.name}: final_episodes must be >= 0 (0: no final evaluation), got "
                         f"{suite.final_episodes}")
    _check_overrides("overrides", list(suite.overrides))
    for where, table, known, what in (("algo_overrides", suite.algo_overrides, algos, "algorithm"),
                                      ("model_overrides", suite.model_overrides, list(AGENTS), "model")):
        _require_known(where, list(table), known, what)
        for name, overrides in table.items():
            _check_overrides(f"{where}.{name}", list(overrides))
    cells: dict[str, Cell] = {}
    grids: dict[str, GridConfig] = {}  # the labelled grids so far
    for g, grid in enumerate(suite.grids):
        where = f"grids[{g}]" + (f" ({grid.label})" if grid.label else "")
        source = _check_grid(where, grid, grids, algos)
        _check_overrides(f"{where}.overrides", list(grid.overrides))
        budget = suite.total_steps if grid.total_steps is None else grid.total_steps
        if budget < 1:
            raise ValueError(f"suite {where}: total_steps must be >= 1, got {budget}")
        for task, algo, model, seed in itertools.product(grid.tasks, grid.algos, grid.models, grid.seeds):
            base = f"{task}-{algo}-{model}-s{seed}"
            cell_id = f"{grid.label}-{base}" if grid.label else base
            src = None
            if source is not None:
                src = f"{source.label}-{source.tasks[0]}-{algo}-{model}-s{seed}"
                if src not in cells:
                    raise ValueError(f"suite {where}: cell {cell_id} needs {src} (init_from={grid.init_from!r}), which "
                                     f"grid {grid.init_from!r} does not hold")
            if cell_id in cells:
                raise ValueError(f"suite {where}: cell {cell_id} appears twice; give the grids distinct labels")
            overrides = (f"task={task}", f"model={model}", f"seed={seed}", f"total_steps={budget}",
                         *suite.overrides, *suite.algo_overrides.get(algo, ()), *suite.model_overrides.get(model, ()),
                         *grid.overrides)
            cells[cell_id] = Cell(cell_id, grid.label, task, algo, model, seed, overrides, src)
        if grid.label:
            grids[grid.label] = grid
    return list(cells.values())


def parse_shard(shard: str) -> tuple[int, int]:
    """``"i/n"`` (1 <= i <= n) as ``(i, n)``.

    Raises:
        ValueError: Naming the bad value and the form it must take.
    """
    try:
        i, n = (int(s) for s in str(shard).split("/"))
    except ValueError:
        raise ValueError(f"shard={shard}: expected i/n with whole numbers, e.g. shard=1/2 and shard=2/2") from None
    if not 1 <= i <= n:
        raise ValueError(f"shard={shard}: i must lie in 1..n (n = {n} shards: shard=1/{n} ... shard={n}/{n})")
    return i, n


def shard_cells(cells: list[Cell], i: int, n: int) -> list[Cell]:
    """Shard ``i`` of ``n`` (1-based): the cells without a source dealt out in turn, each fine-tuning cell with its
    source's shard (so a shard never waits for another). The shards partition ``cells`` and keep their order."""
    home: dict[str, int] = {}
    roots = 0
    for c in cells:
        if c.source is None:
            home[c.id], roots = roots % n, roots + 1
        else:
            home[c.id] = home[c.source]
    return [c for c in cells if home[c.id] == i - 1]


def as_dict(suite: SuiteConfig) -> dict:
    """The suite as plain data (what ``<out>/suite.yaml`` holds)."""
    return dataclasses.asdict(suite)
