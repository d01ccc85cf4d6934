"""Spawn layouts: facing lines for the fixed presets; SMACv2-style "reflect" and "surround"; "scatter" (uniformly
random, apart from each other and clear of walls and obstacles) for navigation tasks, and its point sampler."""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:
    from hgap_mj.env.task import TaskSpec

SPACING = 0.75  # metres between neighbours in a group: clears two tanks plus jitter
SCATTER_GAP = 0.45  # metres between scattered robots' centres: two of the largest chassis (tanks) and a margin
SCATTER_CLEARANCE = 0.3  # metres from a scattered robot's centre to any wall or obstacle
_SCATTER_TRIES = 64  # candidate points drawn per point wanted


def _clearance(task: "TaskSpec", xy: np.ndarray) -> np.ndarray:
    """(K,) distance from points (K, 2) to the nearest obstacle outline (inf without obstacles)."""
    out = np.full(len(xy), np.inf)
    for o in task.obstacles:  # a few per task; vectorised over the points
        dx, dy = xy[:, 0] - o["x"], xy[:, 1] - o["y"]
        if o["kind"] == "cylinder":
            d = np.hypot(dx, dy) - o["size"][0]
        else:
            yaw = o.get("yaw", 0.0)
            c, s = math.cos(yaw), math.sin(yaw)
            lx, ly = np.abs(c * dx + s * dy) - o["size"][0], np.abs(-s * dx + c * dy) - o["size"][1]
            d = np.hypot(np.maximum(lx, 0.0), np.maximum(ly, 0.0)) + np.minimum(np.maximum(lx, ly), 0.0)
        out = np.minimum(out, d)
    return out


def scatter_points(task: "TaskSpec", n: int, gap: float, clearance: float, rng: np.random.Generator) -> np.ndarray:
    """(n, 2) uniformly random points at least `gap` apart and `clearance` from walls and obstacles.

    Raises:
        ValueError: the arena has no room for them (naming the task and the counts).
    """
    hw, hh = task.arena_width / 2 - clearance, task.arena_height / 2 - clearance
    if n == 0:
        return np.zeros((0, 2))
    cand = rng.uniform((-max(hw, 0.0), -max(hh, 0.0)), (max(hw, 0.0), max(hh, 0.0)), (n * _SCATTER_TRIES, 2))
    cand = cand[_clearance(task, cand) >= clearance]
    chosen = np.empty((n, 2))
    k = 0
    for p in cand:  # greedy in draw order: a reset-time loop over candidates, cheap next to a physics step
        if k == 0 or np.min(np.sum((chosen[:k] - p) ** 2, axis=1)) >= gap * gap:
            chosen[k] = p
            k += 1
            if k == n:
                return chosen
    raise ValueError(f"task {task.name!r}: could not scatter {n} points {gap} m apart and {clearance} m clear of "
                     f"walls and obstacles in a {task.arena_width} x {task.arena_height} m arena; make it larger")


def _column(n: int, x: float, y: float, yaw: float) -> np.ndarray:
    """n robots in a column (two columns past 6) centred at (x, y), facing yaw."""
    cols = 1 if n <= 6 else 2
    rows = math.ceil(n / cols)
    k = np.arange(n)
    dx = (k // rows - (cols - 1) / 2) * SPACING * -math.cos(yaw)
    dy = (k % rows - (rows - 1) / 2) * SPACING
    return np.stack([x + dx, y + dy, np.full(n, yaw)], axis=1)


def formation_poses(task: "TaskSpec", formation: str, rng: np.random.Generator | None) -> np.ndarray:
    """(R, 3) spawn poses x, y, yaw, learners first. rng None gives the layout without randomness."""
    n, e = task.num_agents, task.num_opponents
    hw, hh = task.arena_width / 2, task.arena_height / 2
    if formation == "lines":
        x = min(0.4 * hw, 1.4)  # teams start just beyond sight of each other's flanks
        poses = np.concatenate([_column(n, -x, 0.0, 0.0), _column(e, x, 0.0, math.pi)])
    elif formation == "reflect":
        cx = -0.6 * hw if rng is None else rng.uniform(-0.7 * hw, -0.4 * hw)
        cy = 0.0 if rng is None else rng.uniform(-0.3 * hh, 0.3 * hh)
        ours = _column(n, cx, cy, 0.0)
        theirs = _column(e, -cx, -cy, math.pi)
        poses = np.concatenate([ours, theirs])
    elif formation == "surround":
        ours = _column(n, 0.0, 0.0, 0.0 if rng is None else rng.uniform(-math.pi, math.pi))
        half = e // 2
        corner = np.array([0.75 * hw, 0.55 * hh])
        a = _column(half, -corner[0], corner[1], math.atan2(-corner[1], corner[0]))  # faces the centre
        b = _column(e - half, corner[0], -corner[1], math.atan2(corner[1], -corner[0]))
        poses = np.concatenate([ours, a, b])
    elif formation == "scatter":
        rng_or_fixed = np.random.default_rng(0) if rng is None else rng  # rng None: a fixed valid layout
        xy = scatter_points(task, n + e, SCATTER_GAP, SCATTER_CLEARANCE, rng_or_fixed)
        return np.concatenate([xy, rng_or_fixed.uniform(-math.pi, math.pi, (n + e, 1))], axis=1)
    else:
        raise ValueError(f"unknown formation {formation!r}")
    if rng is not None and task.spawn_jitter > 0:
        jitter = min(task.spawn_jitter, 0.1)
        poses[:, :2] += rng.uniform(-jitter, jitter, (len(poses), 2))
        poses[:, 2] += rng.uniform(-0.3, 0.3, len(poses))
    margin = 0.25
    poses[:, 0] = np.clip(poses[:, 0], -hw + margin, hw - margin)
    poses[:, 1] = np.clip(poses[:, 1], -hh + margin, hh - margin)
    return poses


def draw_layout(task: "TaskSpec", rng: np.random.Generator) -> np.ndarray:
    """(R, 3) poses for a new episode."""
    formation = task.formation
    if formation == "random":
        formation = "reflect" if rng.random() < 0.5 else "surround"
    return formation_poses(task, formation, rng)
