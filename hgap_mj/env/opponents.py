"""Built-in controllers, like SMAC's built-in AI: scripted, random and static.

The scripted controller attack-moves toward the nearest known enemy (or the enemy's spawn when it knows
none), turns to face its chosen target, fires or heals when the rules allow, and focuses fire on the
lowest health. Difficulty sets its reaction delay (decisions held for several steps), aim noise and
trigger discipline. Everything is vectorised over arenas and team members, on numpy arrays or torch tensors
(`hgap_mj.arrays`); the random draws come from a numpy Generator either way, so one seed gives one stream.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from hgap_mj.arrays import device, namespace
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
    xp = namespace(poses)
    dx, dy = goal[..., 0] - poses[..., 0], goal[..., 1] - poses[..., 1]
    dist = xp.sqrt(dx * dx + dy * dy)
    err = wrap_angle(xp.atan2(dy, dx) - poses[..., 2] + aim_noise)
    forward = xp.clip(2.0 * (dist - stop_at), -0.5, 1.0) * xp.clip(xp.cos(err), 0.0, 1.0)
    turn = xp.clip(2.5 * err, -1.0, 1.0)
    left, right = forward - turn, forward + turn
    scale = xp.maximum(xp.maximum(xp.abs(left), xp.abs(right)), 1.0)  # keep both wheels within [-1, 1]
    return xp.stack([left / scale, right / scale], axis=-1)


def scripted(view: TeamView, difficulty: Difficulty, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """Scripted moves (B, K, 2) and engagements (B, K) for one team."""
    xp, dev = namespace(view.poses), device(view.poses)
    members, slots, enemy = (xp.asarray(a, device=dev) for a in (view.members, view.slots, view.enemy))
    B, K = view.known.shape[:2]
    me = view.poses[:, members]  # (B, K, 3)
    dx, dy = view.poses[:, None, :, 0] - me[:, :, None, 0], view.poses[:, None, :, 1] - me[:, :, None, 1]
    dist = xp.sqrt(dx * dx + dy * dy)  # (B, K, R)
    live = view.alive[:, None, :] & view.known
    is_self = xp.arange(view.alive.shape[1], device=dev)[None, None, :] == members[None, :, None]
    enemies = live & enemy[None, None, :]
    hurt_allies = live & ~enemy[None, None, :] & ~is_self & (view.health_frac[:, None, :] < 1.0)
    allies = live & ~enemy[None, None, :] & ~is_self
    heals = view.heals[..., None]
    # whom to approach: attackers the weakest (or nearest) known enemy; healers the weakest hurt ally
    key = view.health_frac[:, None, :] + 1e-3 * dist if difficulty.focus_fire else dist
    candidates = xp.where(heals, hurt_allies, enemies)
    fallback = heals & allies  # healers without patients follow the nearest ally
    score = xp.where(candidates, key, xp.where(fallback, 10.0 + dist, xp.inf))
    target = xp.argmin(score, axis=-1)  # (B, K)
    has = xp.isfinite(xp.min(score, axis=-1))  # the score at target
    goal = xp.where(has[..., None], view.poses[xp.arange(B, device=dev)[:, None], target, :2], view.rally[:, None, :])
    stop = xp.where(has, 0.7 * view.weapon_range, 0.0)
    noise = rng.normal(0.0, difficulty.aim_noise, (B, K)) if difficulty.aim_noise > 0 else np.zeros((B, K))
    move = steer(me, goal, stop, xp.asarray(noise, device=dev))
    # fire at the chosen target if allowed, else at the weakest engageable one
    col_target = xp.argmax(xp.astype(slots[None] == target[..., None], xp.int8), axis=-1) + 1  # (B, K)
    allowed = view.mask[..., 1:]
    weakest = xp.argmin(xp.where(allowed, view.health_frac[:, slots], xp.inf), axis=-1) + 1
    on_target = xp.take_along_axis(view.mask, col_target[..., None], axis=-1)[..., 0] & has
    engage = xp.where(on_target, col_target, xp.where(xp.any(allowed, axis=-1), weakest, 0))
    pull = xp.asarray(rng.random((B, K)) < difficulty.fire_prob, device=dev)
    return move, xp.where(pull, engage, 0)


def random_policy(view: TeamView, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """Uniform wheel commands and a uniformly chosen allowed engagement (including none)."""
    xp, dev = namespace(view.mask), device(view.mask)
    B, K = view.mask.shape[:2]
    move = xp.asarray(rng.uniform(-1.0, 1.0, (B, K, 2)), device=dev)
    weights = view.mask * xp.asarray(rng.random(tuple(view.mask.shape)), device=dev)
    return move, xp.argmax(weights, axis=-1)


def static_policy(view: TeamView, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """Stand still and never engage."""
    xp, dev = namespace(view.mask), device(view.mask)
    B, K = view.mask.shape[:2]
    return xp.zeros((B, K, 2), dtype=xp.float64, device=dev), xp.zeros((B, K), dtype=xp.int64, device=dev)
