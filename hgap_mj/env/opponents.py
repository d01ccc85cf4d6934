"""Built-in controllers, like SMAC's built-in AI: scripted, random and static.

The scripted controller attack-moves toward the nearest known enemy (or the enemy's spawn when it knows
none), turns to face its chosen target, fires or heals when the rules allow, and focuses fire on the
lowest health. Difficulty sets its reaction delay (decisions held for several steps), aim noise and
trigger discipline. Everything is vectorised over arenas and team members.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from hgap_mj.env.sensing import wrap_angle


@dataclasses.dataclass(frozen=True)
class Difficulty:
    reaction_steps: int  # a decision is held for this many control steps
    aim_noise: float  # std of heading error added to the steering target (radians)
    fire_prob: float  # chance to pull the trigger when a shot is allowed
    focus_fire: bool  # pick the lowest-health known enemy (else the nearest)


DIFFICULTIES = {
    "easy": Difficulty(4, 0.5, 0.5, False),
    "normal": Difficulty(2, 0.15, 0.9, True),
    "hard": Difficulty(1, 0.0, 1.0, True),
}


@dataclasses.dataclass
class TeamView:
    """What a team's controller is given, for robots `members` (K,) of one team, over B arenas.

    Attributes:
        poses: (B, R, 3) all robots; alive: (B, R); health_frac: (B, R).
        known: (B, K, R) bool, which robots each member knows about (its sight, or everything with full info).
        mask: (B, K, M+1) engage mask of each member; slots: (K, M) robot index per engage column - 1.
        enemy: (R,) bool, robots of the other team; heals: (B, K) bool healers.
        weapon_range: (B, K); rally: (B, 2) where to go when no enemy is known.
    """

    members: np.ndarray
    poses: np.ndarray
    alive: np.ndarray
    health_frac: np.ndarray
    known: np.ndarray
    mask: np.ndarray
    slots: np.ndarray
    enemy: np.ndarray
    heals: np.ndarray
    weapon_range: np.ndarray
    rally: np.ndarray


def steer(poses: np.ndarray, goal: np.ndarray, stop_at: np.ndarray, aim_noise: np.ndarray) -> np.ndarray:
    """Wheel commands (..., 2) that turn toward `goal` (..., 2) and drive until `stop_at` metres away."""
    delta = goal - poses[..., :2]
    dist = np.linalg.norm(delta, axis=-1)
    err = wrap_angle(np.arctan2(delta[..., 1], delta[..., 0]) - poses[..., 2] + aim_noise)
    forward = np.clip(2.0 * (dist - stop_at), -0.5, 1.0) * np.clip(np.cos(err), 0.0, 1.0)
    turn = np.clip(2.5 * err, -1.0, 1.0)
    cmd = np.stack([forward - turn, forward + turn], axis=-1)
    return cmd / np.maximum(np.abs(cmd).max(axis=-1, keepdims=True), 1.0)


def scripted(view: TeamView, difficulty: Difficulty, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """Scripted moves (B, K, 2) and engagements (B, K) for one team."""
    B, K = view.known.shape[:2]
    me = view.poses[:, view.members]  # (B, K, 3)
    dist = np.linalg.norm(view.poses[:, None, :, :2] - me[:, :, None, :2], axis=-1)  # (B, K, R)
    live = view.alive[:, None, :] & view.known
    is_self = np.arange(view.alive.shape[1])[None, None, :] == view.members[None, :, None]
    enemies = live & view.enemy[None, None, :]
    hurt_allies = live & ~view.enemy[None, None, :] & ~is_self & (view.health_frac[:, None, :] < 1.0)
    allies = live & ~view.enemy[None, None, :] & ~is_self
    heals = view.heals[..., None]
    # whom to approach: attackers the weakest (or nearest) known enemy; healers the weakest hurt ally
    key = view.health_frac[:, None, :] + 1e-3 * dist if difficulty.focus_fire else dist
    candidates = np.where(heals, hurt_allies, enemies)
    fallback = np.where(heals, allies, False)  # healers without patients follow the nearest ally
    score = np.where(candidates, key, np.where(fallback, 10.0 + dist, np.inf))
    target = score.argmin(axis=-1)  # (B, K)
    has = np.isfinite(np.take_along_axis(score, target[..., None], axis=-1)[..., 0])
    goal = np.where(has[..., None], view.poses[np.arange(B)[:, None], target, :2], view.rally[:, None, :])
    stop = np.where(has, 0.7 * view.weapon_range, 0.0)
    noise = rng.normal(0.0, difficulty.aim_noise, (B, K)) if difficulty.aim_noise > 0 else np.zeros((B, K))
    move = steer(me, goal, stop, noise)
    # fire at the chosen target if allowed, else at the weakest engageable one
    col_target = (view.slots[None] == target[..., None]).argmax(axis=-1) + 1  # (B, K)
    allowed = view.mask[..., 1:]
    weakest = np.where(allowed, view.health_frac[:, view.slots], np.inf).argmin(axis=-1) + 1
    on_target = np.take_along_axis(view.mask, col_target[..., None], axis=-1)[..., 0] & has
    engage = np.where(on_target, col_target, np.where(allowed.any(axis=-1), weakest, 0))
    engage = np.where(rng.random((B, K)) < difficulty.fire_prob, engage, 0)
    return move, engage


def random_policy(view: TeamView, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """Uniform wheel commands and a uniformly chosen allowed engagement (including none)."""
    B, K = view.mask.shape[:2]
    move = rng.uniform(-1.0, 1.0, (B, K, 2))
    weights = view.mask * rng.random(view.mask.shape)
    return move, weights.argmax(axis=-1)


def static_policy(view: TeamView, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """Stand still and never engage."""
    B, K = view.mask.shape[:2]
    return np.zeros((B, K, 2)), np.zeros((B, K), dtype=np.int64)
