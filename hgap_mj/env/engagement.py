"""Engagement rules: which targets each robot may attack or heal, and the outcome of a step's engagements.

An engagement is instantaneous. Target j is engageable by shooter i only when all hold:
the shooter is alive, its cooldown is ready, the target is alive and sensed, within weapon range, inside
the firing arc around the shooter's heading, nothing opaque blocks the line, and the target is an enemy
for an attacker or a damaged ally for a healer.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from hgap_mj.arrays import add_at, device, namespace
from hgap_mj.env.sensing import PairGeometry


@dataclasses.dataclass
class UnitStats:
    """Per-robot game parameters, (B, R) each (they change with unit mixes): numpy arrays or torch tensors."""

    max_health: np.ndarray
    weapon_range: np.ndarray
    damage: np.ndarray
    cooldown: np.ndarray
    firing_arc: np.ndarray
    sight: np.ndarray
    fov: np.ndarray
    heals: np.ndarray

    def take(self, arenas: np.ndarray | slice) -> "UnitStats":
        """The stats of some arenas (an index array or a slice)."""
        return UnitStats(*(getattr(self, f.name)[arenas] for f in dataclasses.fields(self)))


def engage_mask(
    pairs: PairGeometry,
    alive: np.ndarray,
    health: np.ndarray,
    cooldown_left: np.ndarray,
    seen: np.ndarray,
    clear: np.ndarray,
    stats: UnitStats,
    team: np.ndarray,
    slots: np.ndarray,
) -> np.ndarray:
    """(B, R, M+1) bool: column 0 ("none") is always allowed, column k+1 targets robot slots[i, k].

    Args:
        pairs: the robots' distances and bearings (`sensing.pair_geometry`).
        alive: (B, R) bool; health, cooldown_left: (B, R).
        seen, clear: (B, R, R) bool sensed and line-of-sight.
        stats: unit stats; team: (R,); slots: (R, M) robot index of each entity slot.
    """
    xp, dev = namespace(alive), device(alive)
    team, slots = xp.asarray(team, device=dev), xp.asarray(slots, device=dev)
    B, R = alive.shape
    rows = xp.arange(R, device=dev)[:, None]
    ally = (team[slots] == team[:, None])[None]  # (1, R, M)
    heals = stats.heals[..., None]
    wanted = xp.where(heals, ally & (health[:, slots] < stats.max_health[:, slots]), ~ally)
    # the pair conditions over all (B, R, R) pairs, then one gather into slot order (four gathers cost more)
    in_reach = (seen & clear & (pairs.dist <= stats.weapon_range[..., None])
                & (xp.abs(pairs.bearing) <= stats.firing_arc[..., None] / 2) & alive[:, None, :])
    ok = in_reach[:, rows, slots] & (alive & (cooldown_left <= 0))[..., None] & wanted
    return xp.concat([xp.ones((B, R, 1), dtype=xp.bool, device=dev), ok], axis=-1)


def resolve(
    engage: np.ndarray, mask: np.ndarray, health: np.ndarray, stats: UnitStats, slots: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Apply one step's engagements simultaneously.

    Args:
        engage: (B, R) chosen column of each robot's mask (0 = none).
        mask: (B, R, M+1) engage_mask at decision time.
        health: (B, R) current health.
        stats: unit stats; slots: (R, M).

    Returns:
        new health (B, R); fired (B, R) bool (valid, non-zero engagements); invalid (B, R) bool (forbidden ones, ignored).
    """
    xp, dev = namespace(engage), device(engage)
    slots = xp.asarray(slots, device=dev)
    B, R = engage.shape
    allowed = xp.take_along_axis(mask, engage[..., None], axis=-1)[..., 0]
    fired = allowed & (engage > 0)
    invalid = ~allowed
    target = slots[xp.arange(R, device=dev)[None, :], xp.clip(engage - 1, 0, None)]  # (B, R)
    amount = xp.where(fired, xp.where(stats.heals, -stats.damage, stats.damage), 0.0)
    change = xp.zeros((B, R), dtype=health.dtype, device=dev)
    add_at(xp, change, (xp.broadcast_to(xp.arange(B, device=dev)[:, None], (B, R)), target), amount)
    return xp.clip(health - change, 0.0, stats.max_health), fired, invalid
