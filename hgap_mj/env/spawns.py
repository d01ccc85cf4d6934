"""Spawn layouts: facing lines for the fixed presets; SMACv2-style "reflect" and "surround"."""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:
    from hgap_mj.env.task import TaskSpec

SPACING = 0.75  # metres between neighbours in a group: clears two tanks plus jitter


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
