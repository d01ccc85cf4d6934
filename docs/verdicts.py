"""The verdict on each of the paper's claims, from the suites' comparisons.csv and transfer.csv, and the cell-hours
each suite spent (cells.csv): ``python docs/verdicts.py`` prints the tables of results/README.md.

A claim "A beats B" is **supported** when the 95% bootstrap CI of P(A > B) on the primary metric (normalised AUC)
lies above ½ and its Holm-corrected one-sided p is below 0.05, **contradicted** when the CI lies below ½, and
**inconclusive** otherwise. With 3 seeds against 3 the smallest p is 0.05, so nothing can be supported.
"""

from __future__ import annotations

import csv
from pathlib import Path

RESULTS = Path(__file__).resolve().parents[1] / "results"

CLAIMS = [  # (claim, suite, task, A, B): "A beats B", the names of comparisons.csv
    ("HGAP ≥ HPN in sample efficiency", "agents", "arena_5v5", "mappo hgap", "mappo hpn"),
    ("HGAP > UPDeT", "agents", "arena_5v5", "mappo hgap", "mappo updet"),
    ("HGAP > DeepSet", "agents", "arena_5v5", "mappo hgap", "mappo deepset"),
    ("HGAP > GRU", "agents", "arena_5v5", "mappo hgap", "mappo gru"),
    ("HGAP helps within MAPPO (vs GRU)", "algos", "arena_5v5", "mappo hgap", "mappo gru"),
    ("HGAP helps within MADDPG (vs GRU)", "algos", "arena_5v5", "maddpg hgap", "maddpg gru"),
    ("HGAP is better against fully informed opponents (vs HPN)", "fullinfo", "arena_5v5_fullinfo", "mappo hgap",
     "mappo hpn"),
    ("HGAP is better against fully informed opponents (vs UPDeT)", "fullinfo", "arena_5v5_fullinfo", "mappo hgap",
     "mappo updet"),
    ("HGAP is better against fully informed opponents (vs GRU)", "fullinfo", "arena_5v5_fullinfo", "mappo hgap",
     "mappo gru"),
    ("The complete graph beats the sensed graph (fully informed opponents)", "graph", "arena_5v5_fullinfo",
     "complete mappo hgap", "sensed mappo hgap"),
    ("The complete graph beats the sensed graph", "graph", "arena_5v5", "complete mappo hgap", "sensed mappo hgap"),
]


def _rows(path: Path) -> list[dict[str, str]]:
    with path.open(newline="") as f:
        return list(csv.DictReader(f))


def verdict(low: float, high: float, p_holm: float | None) -> str:
    if low > 0.5 and p_holm is not None and p_holm < 0.05:
        return "supported"
    return "contradicted" if high < 0.5 else "inconclusive"


def claim_line(claim: str, suite: str, task: str, a: str, b: str) -> str:
    for r in _rows(RESULTS / suite / "comparisons.csv"):
        if r["task"] != task:
            continue
        if (r["reference"], r["other"]) == (a, b):
            poi, low, high = float(r["auc_poi"]), float(r["auc_poi_ci_low"]), float(r["auc_poi_ci_high"])
            p: float | None = float(r["auc_p_holm"])
        elif (r["reference"], r["other"]) == (b, a):  # the table holds B against A: P(A > B) = 1 - P(B > A)
            poi, low, high = 1 - float(r["auc_poi"]), 1 - float(r["auc_poi_ci_high"]), 1 - float(r["auc_poi_ci_low"])
            p = None  # the one-sided test was of the other direction
        else:
            continue
        seeds = f"{r['seeds_reference']} / {r['seeds_other']}"
        return (f"| {claim} | `{suite}` {task} | {poi:.2f} [{low:.2f}, {high:.2f}] | "
                f"{'-' if p is None else f'{p:.3f}'} | {seeds} | **{verdict(low, high, p)}** |")
    raise ValueError(f"results/{suite}/comparisons.csv holds no {a} against {b} on {task}")


def transfer_line() -> str:
    rows = {r["task"]: r for r in _rows(RESULTS / "transfer" / "transfer.csv")}
    r = rows["arena_5v5"]
    total, scratch = r["total_env_steps_90"], r["scratch_env_steps_90"]
    if total and scratch:
        saved = float(r["saved_env_steps_pct_90"])
        word = "supported" if saved > 0 else "contradicted"
        return f"| Transfer saves training (to 90%, pre-training counted) | `transfer` arena_5v5 | saved {saved:.0f}% | - | {r['seeds']} / {r['seeds']} | **{word}** (one mean curve each; no CI) |"
    return (f"| Transfer saves training (to 90%, pre-training counted) | `transfer` arena_5v5 | pre-training + "
            f"fine-tuning: {int(total):,} env steps; scratch: {'not within the budget' if not scratch else scratch} | "
            f"- | {r['seeds']} / {r['seeds']} | **inconclusive** (zero-shot {100 * float(r['zero_shot']):.0f}%) |")


def cell_hours() -> list[str]:
    lines = ["| suite | cells | seeds per row | cell-hours (sum of the cells' wall time) |", "|---|---|---|---|"]
    for suite in sorted(p.name for p in RESULTS.iterdir() if (p / "cells.csv").is_file()):
        cells = _rows(RESULTS / suite / "cells.csv")
        seeds = sorted({int(c["seed"]) for c in cells})
        hours = sum(float(c["wall_s"]) for c in cells) / 3600
        lines.append(f"| `{suite}` | {len(cells)} | {len(seeds)} | {hours:.1f} |")
    return lines


def main() -> None:
    print("| claim | suite, task | P(A > B), AUC [95% CI] | Holm p | seeds | verdict |")
    print("|---|---|---|---|---|---|")
    for claim in CLAIMS:
        print(claim_line(*claim))
    print(transfer_line())
    print()
    print("\n".join(cell_hours()))


if __name__ == "__main__":
    main()
