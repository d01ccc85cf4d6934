"""Every spawn formation's geometry: where each team starts and which way it faces (hgap_mj/env/spawns.py).

A formation facing the wrong way, a team on the wrong side or a column spaced wrongly changes what every task
teaches without failing a shape check; these tests pin the layouts themselves.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from hgap_mj.env import load_task
from hgap_mj.env.spawns import SCATTER_CLEARANCE, SCATTER_GAP, SPACING, draw_layout, formation_poses

EDGE_MARGIN = 0.25  # metres: every spawn is clipped this far inside the walls


def _heading(poses: np.ndarray) -> np.ndarray:
    return np.stack([np.cos(poses[:, 2]), np.sin(poses[:, 2])], axis=1)


def _faces(poses: np.ndarray, target: np.ndarray) -> np.ndarray:
    """Cosine between each robot's heading and its direction to ``target`` (2,)."""
    to = target - poses[:, :2]
    return np.sum(_heading(poses) * to, axis=1) / np.linalg.norm(to, axis=1)


def _split(task, poses):
    return poses[:task.num_agents], poses[task.num_agents:]


def test_lines_face_each_other_across_the_centre_in_evenly_spaced_columns() -> None:
    task = load_task("arena_5v5")
    ours, theirs = _split(task, formation_poses(task, "lines", None))
    x = min(0.4 * task.arena_width / 2, 1.4)
    np.testing.assert_allclose(ours[:, 0], -x)
    np.testing.assert_allclose(theirs[:, 0], x)
    np.testing.assert_allclose(ours[:, 2], 0.0)  # +x: towards the opponents
    np.testing.assert_allclose(theirs[:, 2], math.pi)
    for team in (ours, theirs):
        np.testing.assert_allclose(np.diff(np.sort(team[:, 1])), SPACING)
        assert abs(team[:, 1].mean()) < 1e-12  # centred on the arena's axis
    # each robot faces the other team: within 30 degrees of its centre
    assert np.all(_faces(ours, theirs[:, :2].mean(0)) > math.cos(math.radians(30)))
    assert np.all(_faces(theirs, ours[:, :2].mean(0)) > math.cos(math.radians(30)))


def test_a_team_past_six_stands_in_two_columns_the_second_behind_the_first() -> None:
    task = load_task("arena_8v9")
    ours, theirs = _split(task, formation_poses(task, "lines", None))
    for team, away in ((ours, -1.0), (theirs, 1.0)):  # "behind": further from the other team
        xs = np.unique(np.round(team[:, 0], 9))
        assert len(xs) == 2 and math.isclose(abs(xs[1] - xs[0]), SPACING)
        front, back = sorted(xs, key=lambda v: away * v)
        assert np.sum(np.isclose(team[:, 0], front)) >= np.sum(np.isclose(team[:, 0], back))


@pytest.mark.parametrize("seed", range(5))
def test_reflect_puts_the_opponents_at_the_point_reflection_of_the_learners(seed: int) -> None:
    task = load_task("arena_5v5", spawn_jitter=0.0)
    hw, hh = task.arena_width / 2, task.arena_height / 2
    ours, theirs = _split(task, formation_poses(task, "reflect", np.random.default_rng(seed)))
    centre_ours, centre_theirs = ours[:, :2].mean(0), theirs[:, :2].mean(0)
    np.testing.assert_allclose(centre_theirs, -centre_ours, atol=1e-12)
    assert -0.7 * hw <= centre_ours[0] <= -0.4 * hw and abs(centre_ours[1]) <= 0.3 * hh
    np.testing.assert_allclose(ours[:, 2], 0.0)
    np.testing.assert_allclose(theirs[:, 2], math.pi)


@pytest.mark.parametrize("seed", range(5))
def test_surround_puts_the_learners_in_the_centre_and_two_groups_in_opposite_corners_facing_it(seed: int) -> None:
    task = load_task("arena_5v5", spawn_jitter=0.0)
    hw, hh = task.arena_width / 2, task.arena_height / 2
    ours, theirs = _split(task, formation_poses(task, "surround", np.random.default_rng(seed)))
    np.testing.assert_allclose(ours[:, :2].mean(0), 0.0, atol=1e-12)
    half = task.num_opponents // 2
    a, b = theirs[:half], theirs[half:]
    np.testing.assert_allclose(a[:, :2].mean(0), [-0.75 * hw, 0.55 * hh], atol=1e-12)
    np.testing.assert_allclose(b[:, :2].mean(0), [0.75 * hw, -0.55 * hh], atol=1e-12)
    centre = np.zeros(2)
    for group in (a, b):  # the group's heading points at the centre (its members are offset along the column)
        assert np.all(np.sum(_heading(group) * (centre - group[:, :2].mean(0)), axis=1)
                      / np.linalg.norm(group[:, :2].mean(0)) > 0.999)


def test_random_draws_reflect_and_surround() -> None:
    task = load_task("arena_5v5", formation="random", spawn_jitter=0.0)
    kinds = set()
    for seed in range(20):
        ours = draw_layout(task, np.random.default_rng(seed))[:task.num_agents]
        kinds.add("surround" if np.allclose(ours[:, :2].mean(0), 0.0, atol=1e-9) else "reflect")
    assert kinds == {"reflect", "surround"}


@pytest.mark.parametrize("seed", range(5))
def test_scatter_keeps_robots_apart_and_clear_of_walls_and_obstacles(seed: int) -> None:
    task = load_task("spread_6")
    poses = draw_layout(task, np.random.default_rng(seed))
    xy = poses[:, :2]
    gaps = np.linalg.norm(xy[:, None] - xy[None], axis=-1)[np.triu_indices(len(xy), 1)]
    assert gaps.min() >= SCATTER_GAP
    assert np.all(np.abs(xy[:, 0]) <= task.arena_width / 2 - SCATTER_CLEARANCE)
    assert np.all(np.abs(xy[:, 1]) <= task.arena_height / 2 - SCATTER_CLEARANCE)
    for o in task.obstacles:
        if o["kind"] == "cylinder":
            assert np.all(np.hypot(xy[:, 0] - o["x"], xy[:, 1] - o["y"]) - o["size"][0] >= SCATTER_CLEARANCE)
    assert np.unique(np.round(poses[:, 2], 6)).size == len(poses)  # headings drawn, not fixed


@pytest.mark.parametrize("formation", ["lines", "reflect", "surround"])
def test_jitter_stays_within_its_bounds_and_inside_the_walls(formation: str) -> None:
    task = load_task("arena_5v5", spawn_jitter=0.15)
    fixed = load_task("arena_5v5", spawn_jitter=0.0)
    for seed in range(10):
        rng_a, rng_b = np.random.default_rng(seed), np.random.default_rng(seed)
        base = formation_poses(fixed, formation, rng_a)
        jittered = formation_poses(task, formation, rng_b)
        assert np.abs(jittered[:, :2] - base[:, :2]).max() <= 0.1 + 1e-12  # capped at 0.1 m
        assert np.abs(jittered[:, 2] - base[:, 2]).max() <= 0.3 + 1e-12
        assert not np.allclose(jittered, base)
        assert np.all(np.abs(jittered[:, 0]) <= task.arena_width / 2 - EDGE_MARGIN)
        assert np.all(np.abs(jittered[:, 1]) <= task.arena_height / 2 - EDGE_MARGIN)
