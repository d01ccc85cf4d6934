"""Can each preset be won? The built-in controllers on the learners' side, for docs/solvability.md:

    python docs/solvability.py [--episodes 200] [--seed 0] [--tasks arena_3v3 spread_3 ...]

Battle and hill presets: the scripted battle AI plays the learners (`team_actions(0, "scripted")`) against the
preset's opponents, scripted at each difficulty: win, loss and draw rates and the mean episode length. Spread
presets: the greedy controller's coverage at the end of its episodes. Each arena plays one episode; a table row per
preset and difficulty is printed as Markdown.
"""

from __future__ import annotations

import argparse

import numpy as np

from hgap_mj.env import VecEnv, list_tasks, load_task
from hgap_mj.env.scenarios import scenario_class


def first_episodes(env: VecEnv, seed: int) -> dict[str, np.ndarray]:
    """Steps every arena with the learners' scripted controller until each has ended one episode; the outcome of
    that first episode per arena."""
    env.reset(seed)
    B = env.num_envs
    out = {k: np.full(B, np.nan) for k in ("won", "lost", "length", "coverage")}
    while np.isnan(out["won"]).any():
        _, _, terminated, _, info = env.step(*env.team_actions(0, "scripted"))
        first = info["episode_done"] & np.isnan(out["won"])
        out["won"][first] = info["battle_won"][first]
        out["lost"][first] = terminated[first, 0] & ~info["battle_won"][first]  # ended before the limit, not won
        out["length"][first] = info["episode_length"][first]
        if "coverage" in info:
            out["coverage"][first] = info["coverage"][first]
    return out


def main() -> None:
    parser = argparse.ArgumentParser(prog="python docs/solvability.py", description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--episodes", type=int, default=200)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--tasks", nargs="*", default=list_tasks())
    args = parser.parse_args()
    print("| preset | opponent | win | loss | draw (time limit) | mean length / limit | coverage |")
    print("|---|---|---|---|---|---|---|")
    for name in args.tasks:
        task = load_task(name)
        if not scenario_class(task.scenario).has_opponents:
            r = first_episodes(VecEnv(task, args.episodes, 1, seed=args.seed), args.seed)
            print(f"| {name} | none | | | | {r['length'].mean():.0f} / {task.episode_limit} | "
                  f"{r['coverage'].mean():.3f} |", flush=True)
            continue
        for difficulty in ("easy", "normal", "hard"):
            spec = load_task(name, opponent="scripted", opponent_difficulty=difficulty)
            r = first_episodes(VecEnv(spec, args.episodes, 1, seed=args.seed), args.seed)
            draw = np.mean((r["won"] == 0) & (r["lost"] == 0))  # ran to the time limit
            print(f"| {name} | scripted, {difficulty} | {r['won'].mean():.3f} | {r['lost'].mean():.3f} | {draw:.3f} | "
                  f"{r['length'].mean():.0f} / {task.episode_limit} | |", flush=True)


if __name__ == "__main__":
    main()
