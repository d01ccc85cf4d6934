"""A suite's tables and curves, from its cells' ``metrics.csv``: statistics over seeds, steps to a threshold.

* Scores of a run (``train.statistics``): the normalised area under its deterministic evaluation curve (the
  primary metric: sample efficiency) and the mean of its last three evaluations (final performance), each as
  the interquartile mean over seeds with its 95% stratified-bootstrap CI (rliable). The score is the win rate,
  or the landmark coverage on tasks that log ``eval/coverage`` (spread: no wins).
* Final evaluation: the last evaluation of each seed, mean and 95% Student-t interval over seeds
  (``hgap_mj.algos.evaluation.t_interval``), shown beside the bootstrap CIs.
* Comparisons: within a task, the first row of a family (rows that differ in one of grid, algorithm, model)
  against each later one: the probability of improvement of its AUC, its CI, and Holm-corrected p-values.
* Env steps to a threshold: the first evaluation at which the mean over seeds is at or above it.
* Cost: wall time per cell (the runner's, evaluations included) and agent steps per second of wall time.
"""

from __future__ import annotations

import csv
import io
import json
import math
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from hgap_mj.algos.evaluation import t_interval
from hgap_mj.algos.runlog import rate_metric
from hgap_mj.atomic import atomic_path, atomic_write_text
from train import statistics
from train.statistics import Estimate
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
    wall: tuple[float, ...]
    """The runner's wall time (s) when each evaluation began: the time it took to train that far."""
    agent_steps: int
    """Agent steps trained (env steps × learners)."""
    final_eval: tuple[float, int] | None
    """The final policy's score and episodes in its own evaluation (``final_eval.json``; None: not evaluated)."""
    wall_s: float
    """Wall time of the run, evaluations included (summed over resumes, as the runner counts it)."""

    @property
    def agent_steps_per_s(self) -> float:
        return self.agent_steps / self.wall_s if self.wall_s > 0 else math.nan


def read_final_eval(run_dir: Path, metric: str) -> tuple[float, float, int] | None:
    """The final policy's own evaluation (``final_eval.json``): its score (``metric``), mean return and episodes;
    None if it was not evaluated."""
    path = run_dir / "final_eval.json"
    if not path.is_file():
        return None
    d = json.loads(path.read_text())
    score = d["win_rate"] if metric == "win_rate" else d["scenario_info"][metric]
    return float(score), float(d["mean_return"]), int(d["episodes"])


def _final_eval(run_dir: Path, metric: str) -> tuple[float, int] | None:
    final = read_final_eval(run_dir, metric)
    return None if final is None else (final[0], final[2])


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
                    ret=tuple(float(r["eval/return"]) for r in evals), wall=tuple(float(r["wall_time"]) for r in evals),
                    agent_steps=int(last["agent_steps"]), final_eval=_final_eval(run_dir, metric),
                    wall_s=float(last["wall_time"]) + float(last.get("perf/eval_s") or 0.0))


def steps_to(steps: Sequence[int], values: Sequence[float], threshold: float) -> int | None:
    """The first of ``steps`` whose value is at or above ``threshold`` (within ``TOLERANCE``); None if none is."""
    return next((s for s, v in zip(steps, values) if v >= threshold - TOLERANCE), None)


def _table(curves: Sequence[RunCurve], key: str) -> tuple[list[int], np.ndarray]:
    """The evaluations all ``curves`` share, and their values ``key`` as a (seeds, evaluations) table."""
    common = sorted(set.intersection(*(set(c.steps) for c in curves)))
    return common, np.array([[dict(zip(c.steps, getattr(c, key)))[s] for s in common] for c in curves])


def mean_curve(curves: Sequence[RunCurve], key: str = "rate") -> tuple[list[int], np.ndarray, np.ndarray, np.ndarray]:
    """Mean over seeds and its 95% t-interval at each evaluation all ``curves`` share: ``(steps, mean, low, high)``."""
    common, table = _table(curves, key)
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
    auc: Estimate
    """IQM over seeds of the normalised area under the evaluation curve, with its bootstrap CI."""
    final3: Estimate
    """IQM over seeds of the mean of the last three evaluations, with its bootstrap CI."""
    aucs: tuple[float, ...]
    """Each seed's normalised AUC (the comparisons' data)."""
    finals3: tuple[float, ...]
    """Each seed's mean of its last three evaluations."""
    final_eval: tuple[Estimate, int] | None
    """Mean over seeds of the final policy's own evaluation, with its bootstrap CI, and its episodes per seed (None:
    not every seed has one)."""
    reach: tuple[tuple[int | None, int], ...]
    """Per threshold: env steps at which the mean curve first reaches it (None: never), and seeds that reach it."""
    curve: tuple[tuple[int, float, float], ...]
    """At each evaluation all seeds share: env steps, the mean win rate (or coverage), the mean wall time (s)."""
    wall_s: float
    agent_steps_per_s: float

    @property
    def key(self) -> tuple[str, str, str]:
        return self.task, self.algo, self.model


def _final_evals(runs: Sequence[RunCurve]) -> tuple[Estimate, int] | None:
    finals = [r.final_eval for r in runs]
    if any(f is None for f in finals):
        return None
    return statistics.mean([f[0] for f in finals if f]), min(f[1] for f in finals if f)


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
        _, walls = _table(runs, "wall")
        finals = np.array([r.rate[-1] for r in runs])
        returns = np.array([r.ret[-1] for r in runs])
        aucs = tuple(statistics.normalised_auc(r.steps, r.rate) for r in runs)
        finals3 = tuple(statistics.final_score(r.rate) for r in runs)
        rows.append(Row(
            label=label, task=task, algo=algo, model=model,
            init_from=f"{src.task} ({src.label})" if src else "", metric=runs[0].metric, seeds=len(runs),
            final=(float(finals.mean()), *t_interval(finals)), ret=(float(returns.mean()), *t_interval(returns)),
            auc=statistics.iqm(aucs), final3=statistics.iqm(finals3), aucs=aucs, finals3=finals3,
            final_eval=_final_evals(runs),
            reach=tuple((steps_to(steps, mean, t), sum(steps_to(r.steps, r.rate, t) is not None for r in runs))
                        for t in THRESHOLDS),
            curve=tuple(zip(steps, map(float, mean), map(float, walls.mean(axis=0)))),
            wall_s=float(np.mean([r.wall_s for r in runs])),
            agent_steps_per_s=float(np.mean([r.agent_steps_per_s for r in runs]))))
    return rows


TRANSFER_THRESHOLDS = (0.9, 0.95)
"""The win rates (or coverages) the transfer table counts the cost to: above what a pre-trained policy already
wins zero-shot on the bigger task (84-96% on arena_5v5), so that the fine-tuning has something to do."""


def saved(cost: float | None, scratch: float | None) -> float | None:
    """Percentage of the from-scratch cost to a threshold that the transfer saved (None: not defined; negative:
    it cost more)."""
    if cost is None or scratch is None or scratch == 0:
        return None
    return 100.0 * (scratch - cost) / scratch


def crossing(row: Row, threshold: float) -> tuple[int, float] | None:
    """Env steps and wall time (s) at the first evaluation whose mean over seeds reaches ``threshold``."""
    return next(((step, wall) for step, value, wall in row.curve if value >= threshold - TOLERANCE), None)


@dataclass(frozen=True)
class Transfer:
    """A fine-tuned row against the same task's row from scratch, with the pre-training it started from counted."""

    fine_tuned: Row
    scratch: Row
    pretrain: Row | None
    """The row of the cells it started from (None: not in the suite, so its cost is unknown)."""

    @property
    def pretrain_cost(self) -> tuple[int, float] | None:
        """Env steps and wall time (s, mean over seeds) of the pre-training: its whole budget."""
        p = self.pretrain
        return None if p is None else (p.curve[-1][0], p.wall_s)

    def costs(self, threshold: float) -> tuple[tuple[int, float] | None, tuple[int, float] | None]:
        """(pre-training + fine-tuning, scratch) env steps and wall time to ``threshold``; None where not reached."""
        ft, pre = crossing(self.fine_tuned, threshold), self.pretrain_cost
        total = None if ft is None or pre is None else (pre[0] + ft[0], pre[1] + ft[1])
        return total, crossing(self.scratch, threshold)


def transfers(rows: Sequence[Row]) -> list[Transfer]:
    """Every fine-tuned row with the same task's, algorithm's and model's row from scratch."""
    scratch = {r.key: r for r in rows if not r.init_from}
    sources = {(f"{r.task} ({r.label})", r.algo, r.model): r for r in rows}
    return [Transfer(r, scratch[r.key], sources.get((r.init_from, r.algo, r.model)))
            for r in rows if r.init_from and r.key in scratch]


FAMILY_FIELDS = ("label", "algo", "model")
"""What a comparison varies, one at a time: the grid, the algorithm or the model."""


@dataclass(frozen=True)
class Comparison:
    """The reference row of a family against one other row of the same task."""

    reference: Row
    other: Row
    varies: str
    """The field in which they differ (``FAMILY_FIELDS``)."""
    auc: statistics.Improvement
    final: statistics.Improvement
    holm_p: float
    """The AUC comparison's p-value, Holm-corrected over its family (the reference against every other row)."""


def comparisons(rows: Sequence[Row]) -> list[Comparison]:
    """Within each task, every family of rows that differ in one of ``FAMILY_FIELDS`` and agree on the others:
    its first row (in the suite's order: e.g. HGAP before the baselines) against each later one."""
    out = []
    for varies in FAMILY_FIELDS:
        fixed = [f for f in FAMILY_FIELDS if f != varies]
        families: dict[tuple, list[Row]] = {}
        for r in rows:
            families.setdefault((r.task, *(getattr(r, f) for f in fixed)), []).append(r)
        for members in families.values():
            ref, others = members[0], members[1:]
            tests = [(o, statistics.probability_of_improvement(ref.aucs, o.aucs),
                      statistics.probability_of_improvement(ref.finals3, o.finals3)) for o in others]
            for (o, auc, final), p in zip(tests, statistics.holm([t[1].p_value for t in tests])):
                out.append(Comparison(ref, o, varies, auc, final, p))
    return out


# ------------------------------------------------------------------------------------------------ writing
CSV_COLUMNS = ("label", "task", "algo", "model", "init_from", "seeds", "metric", "auc_iqm", "auc_ci_low", "auc_ci_high",
               "final3_iqm", "final3_ci_low", "final3_ci_high", "final_eval_mean", "final_eval_ci_low",
               "final_eval_ci_high", "final_eval_episodes", "final_mean", "final_ci_low",
               "final_ci_high", "return_mean", "return_ci_low", "return_ci_high",
               *(f"{k}_{round(100 * t)}" for t in THRESHOLDS for k in ("steps_to", "seeds_reached")),
               *TIMING_COLUMNS)
CELL_COLUMNS = ("cell", "label", "task", "algo", "model", "seed", "metric", "final", "final_return", "agent_steps",
                *TIMING_COLUMNS, "config", "command")
TRANSFER_COLUMNS = ("task", "algo", "model", "fine_tuned_from", "seeds", "zero_shot", "scratch_at_start",
                    "pretrain_env_steps", "pretrain_wall_s",
                    *(f"{k}_{round(100 * t)}" for t in TRANSFER_THRESHOLDS
                      for k in ("fine_tuned_env_steps", "total_env_steps", "scratch_env_steps", "saved_env_steps_pct",
                                "total_wall_s", "scratch_wall_s", "saved_wall_pct")))
COMPARISON_COLUMNS = ("task", "varies", "reference", "other", "seeds_reference", "seeds_other", "auc_poi",
                      "auc_poi_ci_low", "auc_poi_ci_high", "auc_p", "auc_p_holm", "final3_poi", "final3_poi_ci_low",
                      "final3_poi_ci_high", "final3_p")


def _num(x: float | int | None) -> str:
    if x is None or (isinstance(x, float) and math.isnan(x)):
        return ""
    return str(x) if isinstance(x, int) else f"{x:.6g}"


def csv_rows(rows: Sequence[Row]) -> list[dict[str, str]]:
    """results.csv's rows (numbers as text, empty where undefined)."""
    out = []
    for r in rows:
        d = {"label": r.label, "task": r.task, "algo": r.algo, "model": r.model, "init_from": r.init_from,
             "seeds": str(r.seeds), "metric": r.metric, "wall_s": _num(r.wall_s),
             "agent_steps_per_s": _num(r.agent_steps_per_s)}
        d.update(zip(("auc_iqm", "auc_ci_low", "auc_ci_high"), map(_num, (r.auc.value, r.auc.low, r.auc.high))))
        d.update(zip(("final3_iqm", "final3_ci_low", "final3_ci_high"),
                     map(_num, (r.final3.value, r.final3.low, r.final3.high))))
        fe = r.final_eval
        d.update(zip(("final_eval_mean", "final_eval_ci_low", "final_eval_ci_high", "final_eval_episodes"),
                     map(_num, (fe[0].value, fe[0].low, fe[0].high, fe[1]) if fe else (None,) * 4)))
        d.update(zip(("final_mean", "final_ci_low", "final_ci_high"), map(_num, r.final)))
        d.update(zip(("return_mean", "return_ci_low", "return_ci_high"), map(_num, r.ret)))
        for j, t in enumerate(THRESHOLDS):
            steps, n = r.reach[j]
            d[f"steps_to_{round(100 * t)}"] = _num(steps)
            d[f"seeds_reached_{round(100 * t)}"] = str(n)
        out.append(d)
    return out


def _name(r: Row) -> str:
    return " ".join(filter(None, (r.label, r.algo, r.model)))


def comparison_rows(comps: Sequence[Comparison]) -> list[dict[str, str]]:
    """comparisons.csv's rows."""
    return [{"task": c.reference.task, "varies": c.varies, "reference": _name(c.reference), "other": _name(c.other),
             "seeds_reference": str(c.auc.seeds[0]), "seeds_other": str(c.auc.seeds[1]),
             "auc_poi": _num(c.auc.probability.value), "auc_poi_ci_low": _num(c.auc.probability.low),
             "auc_poi_ci_high": _num(c.auc.probability.high), "auc_p": _num(c.auc.p_value),
             "auc_p_holm": _num(c.holm_p), "final3_poi": _num(c.final.probability.value),
             "final3_poi_ci_low": _num(c.final.probability.low), "final3_poi_ci_high": _num(c.final.probability.high),
             "final3_p": _num(c.final.p_value)} for c in comps]


def _at_start(row: Row) -> float | None:
    """The mean of the seeds' evaluations at env step 0 (zero-shot, for a fine-tuned row)."""
    step, value, _ = row.curve[0]
    return value if step == 0 else None


def transfer_rows(ts: Sequence[Transfer]) -> list[dict[str, str]]:
    """transfer.csv's rows."""
    out = []
    for t in ts:
        f, pre = t.fine_tuned, t.pretrain_cost
        d = {"task": f.task, "algo": f.algo, "model": f.model, "fine_tuned_from": f.init_from, "seeds": str(f.seeds),
             "zero_shot": _num(_at_start(f)), "scratch_at_start": _num(_at_start(t.scratch)),
             "pretrain_env_steps": _num(pre[0] if pre else None), "pretrain_wall_s": _num(pre[1] if pre else None)}
        for th in TRANSFER_THRESHOLDS:
            pct, (total, scratch), ft = round(100 * th), t.costs(th), crossing(f, th)
            d.update({f"fine_tuned_env_steps_{pct}": _num(ft[0] if ft else None),
                      f"total_env_steps_{pct}": _num(total[0] if total else None),
                      f"scratch_env_steps_{pct}": _num(scratch[0] if scratch else None),
                      f"saved_env_steps_pct_{pct}": _num(saved(total and total[0], scratch and scratch[0])),
                      f"total_wall_s_{pct}": _num(total[1] if total else None),
                      f"scratch_wall_s_{pct}": _num(scratch[1] if scratch else None),
                      f"saved_wall_pct_{pct}": _num(saved(total and total[1], scratch and scratch[1]))})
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


def _estimate(e: Estimate, seeds: int, pct: bool) -> str:
    """``value [low, high]`` (no interval for one seed)."""
    f = (lambda v: f"{100 * v:.1f}") if pct else (lambda v: f"{v:.2f}")
    return f(e.value) + (f" [{f(e.low)}, {f(e.high)}]" if seeds > 1 else "")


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
    lines = [[*name, str(r.seeds), _estimate(r.auc, r.seeds, True), _estimate(r.final3, r.seeds, True),
              _estimate(r.final_eval[0], r.seeds, True) + f" ({r.final_eval[1]})" if r.final_eval else "-",
              ("coverage " if r.metric == "coverage" else "") + _pm(r.final, r.seeds, True),
              _pm(r.ret, r.seeds, False), *(_reach(steps, n, r.seeds) for steps, n in r.reach)]
             for name, r in zip(names, rows)]
    return ("## Results\n"
            "Scores of the deterministic evaluations: win rate (coverage: the landmark coverage of a spread task, "
            "which has no wins), in %. AUC: the area under a seed's evaluation curve over the budget, normalised "
            "(100: the best score from the start), the primary metric; last 3: the mean of a seed's last three "
            "evaluations. Both as the interquartile mean over seeds [95% stratified-bootstrap CI] (rliable). Final "
            "policy: its own deterministic evaluation after training (in brackets, episodes per seed; other episodes "
            "than the periodic ones), mean over seeds [bootstrap CI]. The last "
            f"evaluation's win rate and return, as {CI_METHOD}. Env steps to {' / '.join(pct)}: the first "
            "evaluation at which the mean over seeds is at or above it, \"not reached\" if none within the budget; in "
            "brackets, the seeds that reached it on their own.\n"
            + _md_table([*head, "seeds", "AUC, IQM [CI]", "last 3, IQM [CI]", "final policy, mean [CI]",
                         "final win rate / coverage",
                         "final return", *(f"env steps to {p}" for p in pct)], lines))


def _comparisons_section(comps: Sequence[Comparison]) -> str:
    def poi(i: statistics.Improvement) -> str:
        e = i.probability
        return f"{e.value:.2f} [{e.low:.2f}, {e.high:.2f}]"

    return ("\n## Comparisons\n"
            "P(A > B): the probability that a seed of A scores above a seed of B (ties count ½), over every pair of "
            "seeds, with its 95% stratified-bootstrap CI (rliable); p: the one-sided Mann–Whitney test of P > ½; Holm: "
            "that p corrected over the comparisons of A with every row of its family. A family is the rows of one "
            "task that differ only in the field named. With 3 seeds against 3, p cannot go below 0.05.\n"
            + _md_table(["task", "varies", "A", "B", "seeds", "AUC: P(A > B) [CI]", "p", "Holm p",
                         "last 3: P(A > B) [CI]", "p"],
                        [[c.reference.task, c.varies, _name(c.reference), _name(c.other),
                          f"{c.auc.seeds[0]} / {c.auc.seeds[1]}", poi(c.auc), f"{c.auc.p_value:.3f}",
                          f"{c.holm_p:.3f}", poi(c.final), f"{c.final.p_value:.3f}"] for c in comps]))


def _transfer_section(ts: Sequence[Transfer]) -> str:
    def cost(c: tuple[int, float] | None) -> str:
        return "not reached" if c is None else f"{c[0]:,} ({_duration(c[1])})"

    def compared(t: Transfer, th: float) -> str:
        total, scratch = t.costs(th)
        steps = saved(total and total[0], scratch and scratch[0])
        wall = saved(total and total[1], scratch and scratch[1])
        return (f"{cost(total)} / {cost(scratch)} / "
                + ("n/a" if steps is None else f"{steps:.0f}% ({wall:.0f}% of the wall time)"))

    def pct(v: float | None) -> str:
        return "-" if v is None else f"{100 * v:.1f}%"

    return ("\n## Transfer\n"
            "Zero-shot: the fine-tuned cells' evaluation before any fine-tuning (env step 0), mean over seeds, beside "
            "the scratch cells' first. Cost to a threshold: env steps (and wall time) until the mean curve over seeds "
            "first reaches it, the pre-training's whole budget included for the fine-tuned row; saved: 100 · "
            "(scratch − pre-training − fine-tuning) / scratch (negative: the transfer cost more).\n"
            + _md_table(["task", "algo", "model", "fine-tuned from", "zero-shot", "scratch at 0", "pre-training",
                         *(f"to {round(100 * th)}%: pre-training + fine-tuning / scratch / saved"
                           for th in TRANSFER_THRESHOLDS)],
                        [[t.fine_tuned.task, t.fine_tuned.algo, t.fine_tuned.model, t.fine_tuned.init_from,
                          pct(_at_start(t.fine_tuned)), pct(_at_start(t.scratch)), cost(t.pretrain_cost),
                          *(compared(t, th) for th in TRANSFER_THRESHOLDS)] for t in ts]))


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
             tasks_plotted: Sequence[str], comps: Sequence[Comparison] | None = None) -> str:
    """results.md: results, comparisons, transfer (if a grid fine-tunes), curves, cost, and every finished cell
    (``comps``: ``comparisons(rows)``, computed if not given)."""
    ts, comps = transfers(rows), comparisons(rows) if comps is None else comps
    return "".join([f"# {title}\n\n", preamble, _results_section(rows),
                    _comparisons_section(comps) if comps else "", _transfer_section(ts) if ts else "",
                    "\n## Curves\n", "Sample efficiency: the interquartile mean of the deterministic evaluations over "
                    "seeds at each evaluation, with its 95% stratified-bootstrap band (rliable); the return's mean; "
                    "and the performance profile of the normalised AUC (the fraction of seeds scoring above each "
                    "level, with its band).\n",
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
    """``curves_<task>.png``: per (grid, algorithm, model), the IQM over seeds of the evaluations with its bootstrap
    band, the mean return, and the performance profile of the normalised AUC."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    groups: dict[str, list[RunCurve]] = {}
    for c in cells:
        if c.task == task and c.id in curves:
            groups.setdefault(" ".join(filter(None, (c.label, c.algo, c.model))), []).append(curves[c.id])
    metric = next(iter(groups.values()))[0].metric
    score = "landmark coverage" if metric == "coverage" else "win rate"
    fig, axes = plt.subplots(1, 3, figsize=(16, 4))
    taus = np.linspace(0.0, 1.0, 41)
    profiles, bands = statistics.performance_profile(
        {name: [statistics.normalised_auc(r.steps, r.rate) for r in runs] for name, runs in groups.items()}, taus)
    for name, runs in groups.items():
        label = f"{name} ({len(runs)} seed{'s' * (len(runs) > 1)})"
        steps, table = _table(runs, "rate")
        mid, low, high = statistics.iqm_curve(table)
        line, = axes[0].plot(steps, mid, "o-", markersize=3, label=label)
        color = line.get_color()
        steps, mean, ret_low, ret_high = mean_curve(runs, "ret")
        axes[1].plot(steps, mean, "o-", markersize=3, color=color, label=label)
        axes[2].plot(taus, profiles[name], color=color, label=label)
        if len(runs) > 1:
            axes[0].fill_between(steps, low, high, color=color, alpha=0.2)
            axes[1].fill_between(steps, ret_low, ret_high, color=color, alpha=0.2)
            axes[2].fill_between(taus, bands[name][0], bands[name][1], color=color, alpha=0.2)
    for ax, xlabel, ylabel in ((axes[0], "env steps", f"{score}, IQM over seeds"),
                               (axes[1], "env steps", "return, mean over seeds"),
                               (axes[2], f"normalised AUC of the {score} (τ)", "fraction of seeds with AUC > τ")):
        ax.set_xlabel(xlabel)
        ax.set_ylabel(ylabel)
        ax.grid(alpha=0.3)
        ax.legend(loc="best", fontsize=8)
    axes[0].set_ylim(-0.02, 1.02)
    axes[2].set_ylim(-0.02, 1.02)
    fig.suptitle(f"{task}: deterministic evaluations; bands: 95% bootstrap CI (IQM, profile), t-interval (return)")
    fig.tight_layout()
    with atomic_path(path) as tmp:
        fig.savefig(tmp, dpi=100, format="png")
    plt.close(fig)


def write_all(out: Path, title: str, preamble: str, cells: Sequence[Cell], curves: dict[str, RunCurve]) -> list[Row]:
    """Writes results.md, results.csv, cells.csv, comparisons.csv, transfer.csv (if a grid fine-tunes), commands.sh
    and curves_<task>.png under ``out``; returns the rows."""
    rows = summarise(cells, curves)
    tasks = list(dict.fromkeys(c.task for c in cells if c.id in curves))
    for task in tasks:
        plot_task(out / f"curves_{task}.png", task, cells, curves)
    _write_csv(out / "results.csv", CSV_COLUMNS, csv_rows(rows))
    _write_csv(out / "cells.csv", CELL_COLUMNS, cell_rows(cells, curves, out))
    comps, ts = comparisons(rows), transfers(rows)
    _write_csv(out / "comparisons.csv", COMPARISON_COLUMNS, comparison_rows(comps))
    if ts:
        _write_csv(out / "transfer.csv", TRANSFER_COLUMNS, transfer_rows(ts))
    atomic_write_text(out / "commands.sh", "# The command that reproduces each cell; run from the folder that "
                      "train.compare ran in (each makes a new runs/<task>/<algo>/<model>/<seed>-<time>).\n"
                      + "".join(f"# {c.id}\n{c.command(out)}\n" for c in cells))
    atomic_write_text(out / "results.md", markdown(title, preamble, rows, cells, curves, tasks, comps))
    return rows
