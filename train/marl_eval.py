"""A suite's runs in the marl-eval JSON format, so that marl-eval and BenchMARL users plot them with their own tools.

The format (Gorsane et al. 2022, github.com/instadeepai/marl-eval) nests
``environment -> task -> algorithm -> run -> step_<i> | absolute_metrics``. marl-eval asks every task of an
environment for the same algorithms and metrics, which a suite's tasks need not share (a transfer suite pre-trains
on one task only; spread tasks score coverage, battles wins), so each task is its own environment,
``hgap_mj_<task>``: its returns are normalised on their own scale too. Each ``step_<i>`` holds the env steps
of one deterministic evaluation (``step_count``) and one value per metric. A win rate or a coverage is computed
over the evaluation's episodes, so it is a list of one value, as marl-eval asks for such metrics; the return is the
evaluation's mean, also a list of one. ``absolute_metrics`` is the final policy's own evaluation
(``final_eval.json``, many more episodes than a periodic one); a run without one repeats its last evaluation.

marl-eval compares runs only on a shared schedule: every run of an environment needs the same evaluations. A
suite gives them by construction (one budget and ``eval.every`` per task, ``eval.stop_at`` off).
"""

from __future__ import annotations

import json
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from hgap_mj.atomic import atomic_write_text
from train.results import RunCurve, read_final_eval
from train.suite import Cell, cell_dir

ENVIRONMENT = "hgap_mj_{task}"
"""The environment each task is filed under."""
FILE = "marl_eval.json"


def algorithm_name(cell: Cell) -> str:
    """``[<label>-]<algo>-<model>``: the row a cell belongs to, in marl-eval's lower case (it refuses commas)."""
    return "-".join(p for p in (cell.label, cell.algo, cell.model) if p).lower()


def _final_metrics(run_dir: Path, curve: RunCurve) -> dict[str, list[float]]:
    final = read_final_eval(run_dir, curve.metric)
    score, ret = (curve.rate[-1], curve.ret[-1]) if final is None else final[:2]
    return {curve.metric: [score], "return": [ret]}


def run_record(run_dir: Path, curve: RunCurve) -> dict[str, Any]:
    """One run: a ``step_<i>`` per evaluation, then ``absolute_metrics``."""
    steps = {f"step_{i}": {"step_count": s, curve.metric: [r], "return": [g]}
             for i, (s, r, g) in enumerate(zip(curve.steps, curve.rate, curve.ret))}
    return {**steps, "absolute_metrics": _final_metrics(run_dir, curve)}


def export(out: Path, cells: Sequence[Cell], curves: dict[str, RunCurve]) -> dict[str, Any]:
    """The finished ``cells`` of the suite folder ``out`` (``curves`` by cell id) as one marl-eval document."""
    doc: dict[str, dict[str, dict[str, dict[str, Any]]]] = {}
    for c in cells:
        if c.id in curves:
            task = doc.setdefault(ENVIRONMENT.format(task=c.task), {}).setdefault(c.task, {})
            task.setdefault(algorithm_name(c), {})[f"seed_{c.seed}"] = run_record(cell_dir(out, c.id), curves[c.id])
    return doc


def write(out: Path, cells: Sequence[Cell], curves: dict[str, RunCurve]) -> None:
    """Writes :func:`export` to ``<out>/marl_eval.json`` atomically."""
    atomic_write_text(out / FILE, json.dumps(export(out, cells, curves), indent=1))
