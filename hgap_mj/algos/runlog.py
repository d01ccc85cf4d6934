"""Run-directory logging: ``metrics.csv``, TensorBoard event files, and ``curves.png``.

Metric names are ``group/name`` (``train/win_rate``, ``loss/policy``, ``eval/win_rate``...): the
CSV header uses them as columns and TensorBoard as tags, with the env-step count as the step.
On resume the CSV keeps only rows up to the checkpoint's iteration and TensorBoard purges events
after it, so a resumed run's logs read like one uninterrupted run.
"""

from __future__ import annotations

import csv
import math
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from hgap_mj.atomic import atomic_path

INDEX_COLUMNS = ("iteration", "env_steps", "agent_steps", "wall_time")


class RunLogger:
    """Appends one row per iteration to ``metrics.csv`` and TensorBoard, and draws ``curves.png``.

    Args:
        run_dir: The run directory.
        columns: Metric names after the index columns, fixed for the run.
        resume_iteration: If set, existing rows with a larger iteration are dropped (resume).
        tensorboard: Write TensorBoard event files.
    """

    def __init__(self, run_dir: str | Path, columns: Sequence[str], resume_iteration: int | None = None,
                 tensorboard: bool = True) -> None:
        self.run_dir = Path(run_dir)
        self.columns = [*INDEX_COLUMNS, *columns]
        self.csv_path = self.run_dir / "metrics.csv"
        self.rows: list[dict[str, Any]] = []
        if resume_iteration is not None and self.csv_path.is_file():
            with self.csv_path.open(newline="") as f:
                self.rows = [_parse(r) for r in csv.DictReader(f) if int(r["iteration"]) <= resume_iteration]
        # rewrite (atomically: a crash keeps the old file): header plus the kept rows
        with atomic_path(self.csv_path) as tmp, tmp.open("w", newline="") as f:
            writer = csv.DictWriter(f, self.columns)
            writer.writeheader()
            writer.writerows({k: _fmt(r.get(k)) for k in self.columns} for r in self.rows)
        self._file = self.csv_path.open("a", newline="")
        self._writer = csv.DictWriter(self._file, self.columns)
        self.tb = None
        if tensorboard:
            from torch.utils.tensorboard import SummaryWriter

            purge = int(self.rows[-1]["env_steps"]) + 1 if self.rows else None
            self.tb = SummaryWriter(str(self.run_dir), purge_step=purge)

    def log(self, row: dict[str, Any]) -> None:
        """Writes one row (missing metrics are left empty; unknown ones raise ``ValueError``)."""
        unknown = sorted(set(row) - set(self.columns))
        if unknown:
            raise ValueError(f"unknown metric(s) {unknown}; the run's columns are {self.columns}")
        self.rows.append(dict(row))
        self._writer.writerow({k: _fmt(row.get(k)) for k in self.columns})
        self._file.flush()
        if self.tb is not None:
            step = int(row["env_steps"])
            for k, v in row.items():
                if k not in INDEX_COLUMNS and isinstance(v, (int, float)) and not math.isnan(v):
                    self.tb.add_scalar(k, v, step)

    def plot(self) -> Path:
        """Draws win rate (landmark coverage for tasks that log it, which have no wins) and return vs env steps,
        training episodes and evaluations, to ``curves.png``."""
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt

        path = self.run_dir / "curves.png"
        fig, axes = plt.subplots(1, 2, figsize=(10, 3.8))
        rate = ("coverage", "landmark coverage at episode end") if rate_metric(self.columns) == "coverage" else ("win_rate", "win rate")
        for ax, key, label in ((axes[0], *rate), (axes[1], "return", "episode return")):
            for prefix, style, name in (("train", "-", "sampled policy (training episodes)"),
                                        ("eval", "o-", "evaluation")):
                pts = [(r["env_steps"], r.get(f"{prefix}/{key}")) for r in self.rows]
                pts = [(x, y) for x, y in pts if isinstance(y, (int, float)) and not math.isnan(y)]
                if pts:
                    xs, ys = zip(*pts)
                    ax.plot(xs, ys, style, label=name, markersize=3, linewidth=1 if prefix == "train" else 1.5)
            if key == "win_rate":
                lo = [(r["env_steps"], r.get("eval/win_ci_low"), r.get("eval/win_ci_high")) for r in self.rows]
                lo = [t for t in lo if isinstance(t[1], float) and not math.isnan(t[1])]
                if lo:
                    xs, a, b = zip(*lo)
                    ax.fill_between(xs, a, b, alpha=0.2, label="eval 95% CI")
            if key in ("win_rate", "coverage"):
                ax.set_ylim(-0.02, 1.02)
            ax.set_xlabel("env steps")
            ax.set_ylabel(label)
            ax.grid(alpha=0.3)
            ax.legend(loc="best", fontsize=8)
        fig.tight_layout()
        with atomic_path(path) as tmp:
            fig.savefig(tmp, dpi=100, format="png")
        plt.close(fig)
        return path

    def close(self) -> None:
        self._file.close()
        if self.tb is not None:
            self.tb.close()


def rate_metric(columns: Sequence[str]) -> str:
    """The success measure of a run's ``metrics.csv`` columns: ``coverage`` for tasks that log ``eval/coverage``
    (they have no wins), else ``win_rate``."""
    return "coverage" if "eval/coverage" in columns else "win_rate"


def _fmt(v: Any) -> Any:
    if v is None or (isinstance(v, float) and math.isnan(v)):
        return ""
    if isinstance(v, float):
        return repr(v)
    return v


def _parse(row: dict[str, str]) -> dict[str, Any]:
    out: dict[str, Any] = {}
    for k, v in row.items():
        if v == "":
            out[k] = math.nan
            continue
        try:
            out[k] = int(v)
        except ValueError:
            out[k] = float(v)
    return out
