"""Helpers of the tests that train: interrupting a run, and reading its metrics without the timings."""

from __future__ import annotations

import csv
from collections.abc import Callable
from pathlib import Path

from hgap_mj.algos import experiment


def interrupt_at(iteration: int) -> Callable[[int, dict], None]:
    """A ``train`` callback that stops the run like Ctrl-C after ``iteration`` (its last.pt is then written)."""

    def callback(i: int, _metrics: dict) -> None:
        if i == iteration:
            raise KeyboardInterrupt

    return callback


def metric_rows(run_dir: Path | str) -> list[dict[str, str]]:
    """A run's metrics.csv rows without the columns that depend on the machine's speed."""
    with (Path(run_dir) / "metrics.csv").open() as f:
        return [{k: v for k, v in r.items() if k not in experiment.TIMING_COLUMNS} for r in csv.DictReader(f)]
