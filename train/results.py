"""A suite's tables and curves, from its cells' ``metrics.csv``: statistics over seeds, steps to a threshold.

* Final score: the last deterministic evaluation of each seed (at the end of the budget): the win rate, or the
  landmark coverage on tasks that log ``eval/coverage`` (spread: no wins); mean and 95% Student-t interval
  over seeds (``hgap_mj.algos.evaluation.t_interval``).
* Env steps to a threshold: the first evaluation at which the mean over seeds is at or above it.
* Cost: wall time per cell (the runner's, evaluations included) and agent steps per second of wall time.
"""

from __future__ import annotations

import csv
import io
import math
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from hgap_mj.algos.evaluation import t_interval
from hgap_mj.algos.runlog import rate_metric
from hgap_mj.atomic import atomic_path, atomic_write_text
from train.suite import Cell

THRESHOLDS = (0.5, 0.8)
"""The win rates (or coverages) whose first crossing the tables report."""
TOLERANCE = 1e-9
"""A mean within this of a threshold counts as reaching it (0.7, 0.9 and 0.8 average to 0.7999...)."""
TIMING_COLUMNS = ("wall_s", "agent_steps_per_s")
"""Columns that measure the machine, not the runs: they differ between two runs of the same suite."""
CI_METHOD = ("mean ± half-width of the 95% Student-t interval over seeds (t_0.975,n-1 · s / √n, s the sample "
             "standard deviation; one seed: no interval)")


@dataclass(frozen=True)
class RunCurve:
    """A finished run's evaluations (``metrics.csv`` rows that evaluated) and cost."""

    metric: str
    """``win_rate``, or ``coverage`` for tasks that log ``eval/coverage`` (they have no wins)."""
    steps: tuple[int, ...]
    """Env steps of each evaluation."""
    rate: tuple[float, ...]
    """The win rate (or coverage) of each evaluation."""
    ret: tuple[float, ...]
    """The mean return of each evaluation."""
    agent_steps: int
    """Agent steps trained (env steps × learners)."""
    wall_s: float
    """Wall time of the run, evaluations included (summed over resumes, as the runner counts it)."""

    @property
    def agent_steps_per_s(self) -> float:
        return self.agent_steps / self.wall_s if self.wall_s > 0 else math.nan


def read_run(run_dir: Path) -> RunCurve:
    """Reads a run directory's ``metrics.csv``.

    Raises:
        ValueError: If it holds no evaluation.
    """
    with (run_dir / "metrics.csv").open(newline="") as f:
        reader = csv.DictReader(f)
        rows = list(reader)
        metric = rate_metric(reader.fieldnames or ())
    evals = [r for r in rows if r.get(f"eval/{metric}", "") != ""]
    if not evals:
        raise ValueError(f"{run_dir / 'metrics.csv'} holds no evaluation")
    last = rows[-1]
    return RunCurve(metric=metric, steps=tuple(int(r["env_steps"]) for r in evals),
                    rate=tuple(float(r[f"eval/{metric}"]) for r in evals),
                    ret=tuple(float(r["eval/return"]) for r in evals), agent_steps=int(last["agent_steps"]),
                    wall_s=float(last["wall_time"]) + float(last.get("perf/eval_s") or 0.0))


def steps_to(steps: Sequence[int], values: Sequence[float], threshold: float) -> int | None:
    """The first of ``steps`` whose value is at or above ``threshold`` (within ``TOLERANCE``); None if none is."""
    return next((s for s, v in zip(steps, values) if v >= threshold - TOLERANCE), None)


def mean_curve(curves: Sequence[RunCurve], key: str = "rate") -> tuple[list[int], np.ndarray, np.ndarray, np.ndarray]:
    """Mean over seeds and its 95% t-interval at each evaluation all ``curves`` share: ``(steps, mean, low, high)``."""
    common = sorted(set.intersection(*(set(c.steps) for c in curves)))
    table = np.array([[dict(zip(c.steps, getattr(c, key)))[s] for s in common] for c in curves])  # (seeds, steps)
    ci = np.array([t_interval(table[:, j]) for j in range(len(common))]).reshape(len(common), 2)
    return common, table.mean(axis=0), ci[:, 0], ci[:, 1]


@dataclass(frozen=True)
class Row:
    """One (grid label, task, algorithm, model) of a suite, over its finished seeds."""

    label: str
    task: str
    algo: str
    model: str
    init_from: str
    """``<task> (<label>)`` of the grid it fine-tunes from, or ``""``."""
    metric: str
    seeds: int
    final: tuple[float, float, float]
    """Mean, CI low, CI high of the final win rate (or coverage)."""
    ret: tuple[float, float, float]
    """The same for the final return."""
    reach: tuple[tuple[int | None, int], ...]
    """Per threshold: env steps at which the mean curve first reaches it (None: never), and seeds that reach it."""
    wall_s: float
    agent_steps_per_s: float

    @property
    def key(self) -> tuple[str, str, str]:
        return self.task, self.algo, self.model


def summarise(cells: Sequence[Cell], curves: dict[str, RunCurve]) -> list[Row]:
    """The table rows of the finished ``cells`` (``curves`` by cell id), in the suite's order."""
    by_id = {c.id: c for c in cells}
    groups: dict[tuple[str, str, str, str], list[Cell]] = {}
    for c in cells:
        if c.id in curves:
            groups.setdefault((c.label, c.task, c.algo, c.model), []).append(c)
    rows = []
    for (label, task, algo, model), members in groups.items():
        runs = [curves[c.id] for c in members]
        src = by_id[members[0].source] if members[0].source else None
        steps, mean, _, _ = mean_curve(runs)
        finals = np.array([r.rate[-1] for r in runs])
        returns = np.array([r.ret[-1] for r in runs])
        rows.append(Row(
            label=label, task=task, algo=algo, model=model,
            init_from=f"{src.task} ({src.label})" if src else "", metric=runs[0].metric, seeds=len(runs),
            final=(float(finals.mean()), *t_interval(finals)), ret=(float(returns.mean()), *t_interval(returns)),
            reach=tuple((steps_to(steps, mean, t), sum(steps_to(r.steps, r.rate, t) is not None for r in runs))
                        for t in THRESHOLDS),
            wall_s=float(np.mean([r.wall_s for r in runs])),
            agent_steps_per_s=float(np.mean([r.agent_steps_per_s for r in runs]))))
    return rows


def saved(fine_tuned: int | None, scratch: int | None) -> float | None:
    """Percentage of the from-scratch env steps to a threshold that fine-tuning saved (None: not defined)."""
    if fine_tuned is None or scratch is None or scratch == 0:
        return None
    return 100.0 * (scratch - fine_tuned) / scratch


def transfer_pairs(rows: Sequence[Row]) -> list[tuple[Row, Row]]:
    """``(fine-tuned, from scratch)`` rows of the same task, algorithm and model."""
    scratch = {r.key: r for r in rows if not r.init_from}
    return [(r, scratch[r.key]) for r in rows if r.init_from and r.key in scratch]


# ------------------------------------------------------------------------------------------------ writing
CSV_COLUMNS = ("label", "task", "algo", "model", "init_from", "seeds", "metric", "final_mean", "final_ci_low",
               "final_ci_high", "return_mean", "return_ci_low", "return_ci_high",
               *(f"{k}_{round(100 * t)}" for t in THRESHOLDS for k in ("steps_to", "seeds_reached", "saved_pct")),
               *TIMING_COLUMNS)
CELL_COLUMNS = ("cell", "label", "task", "algo", "model", "seed", "metric", "final", "final_return", "agent_steps",
                *TIMING_COLUMNS, "config", "command")


def _num(x: float | int | None) -> str:
    if x is None or (isinstance(x, float) and math.isnan(x)):
        return ""
    return str(x) if isinstance(x, int) else f"{x:.6g}"


def csv_rows(rows: Sequence[Row]) -> list[dict[str, str]]:
    """results.csv's rows (numbers as text, empty where undefined)."""
    pairs = {id(f): s for f, s in transfer_pairs(rows)}
    out = []
    for r in rows:
        d = {"label": r.label, "task": r.task, "algo": r.algo, "model": r.model, "init_from": r.init_from,
             "seeds": str(r.seeds), "metric": r.metric, "wall_s": _num(r.wall_s),
             "agent_steps_per_s": _num(r.agent_steps_per_s)}
        d.update(zip(("final_mean", "final_ci_low", "final_ci_high"), map(_num, r.final)))
        d.update(zip(("return_mean", "return_ci_low", "return_ci_high"), map(_num, r.ret)))
        for j, t in enumerate(THRESHOLDS):
            steps, n = r.reach[j]
            base = pairs.get(id(r))
            d[f"steps_to_{round(100 * t)}"] = _num(steps)
            d[f"seeds_reached_{round(100 * t)}"] = str(n)
            d[f"saved_pct_{round(100 * t)}"] = _num(saved(steps, base.reach[j][0])) if base else ""
        out.append(d)
    return out


def _write_csv(path: Path, columns: Sequence[str], rows: Sequence[dict[str, str]]) -> None:
    buf = io.StringIO()
    writer = csv.DictWriter(buf, columns, lineterminator="\n")
    writer.writeheader()
    writer.writerows(rows)
    atomic_write_text(path, buf.getvalue())


def _pm(value: tuple[float, float, float], seeds: int, pct: bool) -> str:
    """``mean ± half-width`` (no interval for one seed)."""
    mean, low, high = (100 * v for v in value) if pct else value
    text = f"{mean:.1f}%" if pct else f"{mean:.2f}"
    return text + (f" ± {(high - low) / 2:.{1 if pct else 2}f}" if seeds > 1 else "")


def _reach(steps: int | None, n: int, seeds: int) -> str:
    return ("not reached" if steps is None else f"{steps:,}") + f" ({n}/{seeds} seeds)"


def _duration(s: float) -> str:
    return f"{s:.0f} s" if s < 120 else f"{s / 60:.1f} min"


def _md_table(header: Sequence[str], lines: Sequence[Sequence[str]]) -> str:
    return "\n".join(["", "| " + " | ".join(header) + " |", "|" + "---|" * len(header),
                      *("| " + " | ".join(line) + " |" for line in lines)]) + "\n"


def _lead(rows: Sequence[Row]) -> tuple[list[str], list[list[str]]]:
    """The header and values of the columns that name each row (the grid column only if a grid has a label)."""
    labelled = any(r.label for r in rows)
    return ([*(["grid"] if labelled else []), "task", "algo", "model"],
            [[*([r.label or "-"] if labelled else []), r.task, r.algo, r.model] for r in rows])


def _results_section(rows: Sequence[Row]) -> str:
    head, names = _lead(rows)
    pct = [f"{round(100 * t)}%" for t in THRESHOLDS]
    lines = [[*name, str(r.seeds), ("coverage " if r.metric == "coverage" else "") + _pm(r.final, r.seeds, True),
              _pm(r.ret, r.seeds, False), *(_reach(steps, n, r.seeds) for steps, n in r.reach)]
             for name, r in zip(names, rows)]
    return ("## Results\n"
            "Final deterministic evaluation at the end of the budget: win rate (coverage: the landmark coverage of a "
            f"spread task, which has no wins) and return, as {CI_METHOD}. Env steps to {' / '.join(pct)}: the first "
            "evaluation at which the mean over seeds is at or above it, \"not reached\" if none within the budget; in "
            "brackets, the seeds that reached it on their own.\n"
            + _md_table([*head, "seeds", "final win rate / coverage", "final return",
                         *(f"env steps to {p}" for p in pct)], lines))


def _transfer_section(pairs: Sequence[tuple[Row, Row]]) -> str:
    def compared(f: Row, s: Row, j: int) -> str:
        p = saved(f.reach[j][0], s.reach[j][0])
        return (f"{_reach(*f.reach[j], f.seeds)} / {_reach(*s.reach[j], s.seeds)} / "
                + ("n/a" if p is None else f"{p:.0f}%"))

    return ("\n## Transfer\n"
            "Env steps saved: 100 · (scratch − fine-tuned) / scratch, of the env steps each needs to reach the "
            "threshold (mean curves, as above); the pre-training's own env steps are not counted.\n"
            + _md_table(["task", "algo", "model", "fine-tuned from",
                         *(f"to {round(100 * t)}%: fine-tuned / scratch / saved" for t in THRESHOLDS)],
                        [[f.task, f.algo, f.model, f.init_from, *(compared(f, s, j) for j in range(len(THRESHOLDS)))]
                         for f, s in pairs]))


def _cost_section(rows: Sequence[Row]) -> str:
    head, names = _lead(rows)
    return ("\n## Cost\n"
            "Wall time per cell: the runner's (metrics.csv), evaluations included, mean over seeds; agent-steps/s: "
            "agent steps trained / that wall time. They measure the machine and what else ran on it.\n"
            + _md_table([*head, "wall time per cell", "agent-steps/s"],
                        [[*name, _duration(r.wall_s), f"{r.agent_steps_per_s:,.0f}"] for name, r in zip(names, rows)]))


def _cells_section(cells: Sequence[Cell], curves: dict[str, RunCurve]) -> str:
    return ("\n## Cells\n"
            "Each cell's resolved config is `cells/<cell>/config.yaml` (with its metrics.csv and checkpoints); "
            "`commands.sh` holds the command that reproduces it.\n"
            + _md_table(["cell", "final win rate / coverage", "final return", "wall time", "config"],
                        [[c.id, f"{100 * curves[c.id].rate[-1]:.1f}%", f"{curves[c.id].ret[-1]:.2f}",
                          _duration(curves[c.id].wall_s), f"[config.yaml](cells/{c.id}/config.yaml)"]
                         for c in cells if c.id in curves]))


def markdown(title: str, preamble: str, rows: Sequence[Row], cells: Sequence[Cell], curves: dict[str, RunCurve],
             tasks_plotted: Sequence[str]) -> str:
    """results.md: results, transfer (if a grid fine-tunes), curves, cost, and every finished cell."""
    pairs = transfer_pairs(rows)
    return "".join([f"# {title}\n\n", preamble, _results_section(rows), _transfer_section(pairs) if pairs else "",
                    "\n## Curves\n", "Mean deterministic evaluation over seeds, with the 95% t-interval band.\n",
                    *(f"\n![{task}](curves_{task}.png)\n" for task in tasks_plotted),
                    _cost_section(rows), _cells_section(cells, curves)])


def cell_rows(cells: Sequence[Cell], curves: dict[str, RunCurve], out: Path) -> list[dict[str, str]]:
    """cells.csv's rows: one per finished cell."""
    rows = []
    for c in (c for c in cells if c.id in curves):
        run = curves[c.id]
        rows.append({"cell": c.id, "label": c.label, "task": c.task, "algo": c.algo, "model": c.model,
                     "seed": str(c.seed), "metric": run.metric, "final": _num(run.rate[-1]),
                     "final_return": _num(run.ret[-1]), "agent_steps": str(run.agent_steps), "wall_s": _num(run.wall_s),
                     "agent_steps_per_s": _num(run.agent_steps_per_s), "config": f"cells/{c.id}/config.yaml",
                     "command": c.command(out)})
    return rows


def plot_task(path: Path, task: str, cells: Sequence[Cell], curves: dict[str, RunCurve]) -> None:
    """``curves_<task>.png``: one line per (grid, algorithm, model), the mean over seeds with its t-interval band."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    groups: dict[str, list[RunCurve]] = {}
    for c in cells:
        if c.task == task and c.id in curves:
            groups.setdefault(" ".join(filter(None, (c.label, c.algo, c.model))), []).append(curves[c.id])
    metric = next(iter(groups.values()))[0].metric
    fig, axes = plt.subplots(1, 2, figsize=(11, 4))
    for ax, key, ylabel in ((axes[0], "rate", "landmark coverage" if metric == "coverage" else "win rate"),
                            (axes[1], "ret", "return")):
        for name, runs in groups.items():
            steps, mean, low, high = mean_curve(runs, key)
            line, = ax.plot(steps, mean, "o-", markersize=3, label=f"{name} ({len(runs)} seed{'s' * (len(runs) > 1)})")
            if len(runs) > 1:
                ax.fill_between(steps, low, high, color=line.get_color(), alpha=0.2)
        if key == "rate":
            ax.set_ylim(-0.02, 1.02)
        ax.set_xlabel("env steps")
        ax.set_ylabel(f"{ylabel} (deterministic evaluation)")
        ax.grid(alpha=0.3)
        ax.legend(loc="best", fontsize=8)
    fig.suptitle(f"{task}: mean over seeds, 95% t-interval band")
    fig.tight_layout()
    with atomic_path(path) as tmp:
        fig.savefig(tmp, dpi=100, format="png")
    plt.close(fig)


def write_all(out: Path, title: str, preamble: str, cells: Sequence[Cell], curves: dict[str, RunCurve]) -> list[Row]:
    """Writes results.md, results.csv, cells.csv, commands.sh and curves_<task>.png under ``out``; returns the rows."""
    rows = summarise(cells, curves)
    tasks = list(dict.fromkeys(c.task for c in cells if c.id in curves))
    for task in tasks:
        plot_task(out / f"curves_{task}.png", task, cells, curves)
    _write_csv(out / "results.csv", CSV_COLUMNS, csv_rows(rows))
    _write_csv(out / "cells.csv", CELL_COLUMNS, cell_rows(cells, curves, out))
    atomic_write_text(out / "commands.sh", "# The command that reproduces each cell; run from the folder that "
                      "train.compare ran in (each makes a new runs/<task>/<algo>/<model>/<seed>-<time>).\n"
                      + "".join(f"# {c.id}\n{c.command(out)}\n" for c in cells))
    atomic_write_text(out / "results.md", markdown(title, preamble, rows, cells, curves, tasks))
    return rows
