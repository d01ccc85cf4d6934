"""Sight-limited sensing: who sees whom, and the normalised feature rows an observer receives.

Everything is vectorised over arenas (B), observers (R) and entities; the only loop-free ray work is
one `mujoco.batch` ray query for all robot pairs. The functions take numpy arrays or torch tensors (on any
device) and compute in their namespace (`hgap_mj.arrays`).
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from hgap_mj.arrays import device, namespace
from hgap_mj.sim import UNIT_NAMES

SPEED_SCALE = 1.0  # m/s: relative speeds are divided by this
YAW_RATE_SCALE = 6.0  # rad/s

ENTITY_FEATURES: tuple[str, ...] = (
    "rel_x", "rel_y", "dist", "rel_vx", "rel_vy", "rel_sin_heading", "rel_cos_heading", "health", "cooldown",
    "team_ally", "team_enemy", "team_landmark", *(f"unit_{u}" for u in UNIT_NAMES), "alive",
)
_COLUMN = {name: k for k, name in enumerate(ENTITY_FEATURES)}
OWN_FEATURES: tuple[str, ...] = (
    "health", "cooldown", "vx", "vy", "yaw_rate", "sin_yaw", "cos_yaw", "x", "y",
    *(f"unit_{u}" for u in UNIT_NAMES), "weapon_range", "sight_radius",
)


def wrap_angle(a: np.ndarray) -> np.ndarray:
    return (a + np.pi) % (2 * np.pi) - np.pi


def body_frame_xy(yaw: np.ndarray, x: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """World-frame vector components x, y rotated into the frame of observers heading `yaw` (broadcast)."""
    xp = namespace(yaw)
    return rotate(xp.cos(yaw), xp.sin(yaw), x, y)


def rotate(cos_yaw: np.ndarray, sin_yaw: np.ndarray, x: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """`body_frame_xy` with the observers' cos and sin of yaw given, for callers that rotate several vectors."""
    return cos_yaw * x + sin_yaw * y, -sin_yaw * x + cos_yaw * y


def body_frame(poses: np.ndarray, vectors: np.ndarray) -> np.ndarray:
    """Rotate world-frame (B, R, K, 2) vectors into each observer's body frame; poses (B, R, 3)."""
    return namespace(poses).stack(body_frame_xy(poses[..., 2][..., None], vectors[..., 0], vectors[..., 1]), axis=-1)


class PairGeometry(NamedTuple):
    """Where every robot lies as seen from every other, computed once per observation for sensing and the
    engage mask: dist (B, i, j) metres from robot i to robot j, bearing (B, i, j) the direction of j in i's
    body frame (radians in [-pi, pi))."""

    dist: np.ndarray
    bearing: np.ndarray


def pair_geometry(poses: np.ndarray) -> PairGeometry:
    """The PairGeometry of robots at poses (B, R, 3) x, y, yaw."""
    x, y = poses[..., 0], poses[..., 1]
    return PairGeometry(*_range_bearing(x[:, None, :] - x[:, :, None], y[:, None, :] - y[:, :, None], poses[..., 2]))


def _range_bearing(dx: np.ndarray, dy: np.ndarray, yaw: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Distance and body-frame bearing of world offsets dx, dy (B, n, K) from observers heading yaw (B, n).

    The offsets come as separate contiguous arrays, not a trailing (..., 2) axis: strided views made atan2 twice as
    slow. sqrt(dx·dx + dy·dy) is the sum `vector_norm` forms, so the distances are the same bits."""
    xp = namespace(dx)
    return xp.sqrt(dx * dx + dy * dy), wrap_angle(xp.atan2(dy, dx) - yaw[..., None])


def visibility(
    pairs: PairGeometry, alive: np.ndarray, sight: np.ndarray, fov: np.ndarray, clear: np.ndarray
) -> np.ndarray:
    """(B, R, R) bool: observer i senses robot j.

    Args:
        pairs: the robots' PairGeometry.
        alive: (B, R) bool; dead observers sense nothing (wrecks are still seen by others).
        sight: (B, R) sight radius per observer.
        fov: (B, R) full field of view per observer (radians).
        clear: (B, R, R) bool line of sight (symmetric), from the world's ray query.
    """
    xp = namespace(pairs.dist)
    seen = (pairs.dist <= sight[..., None]) & (xp.abs(pairs.bearing) <= fov[..., None] / 2) & clear & alive[..., None]
    self_pairs = xp.arange(alive.shape[1], device=device(seen))
    seen[:, self_pairs, self_pairs] = False
    return seen


def point_visibility(
    poses: np.ndarray, alive: np.ndarray, sight: np.ndarray, fov: np.ndarray, points: np.ndarray, clear: np.ndarray
) -> np.ndarray:
    """(B, n, L) bool: observer k senses point l (a landmark), by the same sight, FOV and occlusion rules as robots.

    Args:
        poses: (B, n, 3) observers' x, y, yaw; alive: (B, n) bool.
        sight, fov: (B, n) sight radius and full field of view (radians) per observer.
        points: (B, L, 2) world positions.
        clear: (B, n, L) bool line of sight from each observer's sensor to each point.
    """
    xp = namespace(poses)
    dx, dy = points[:, None, :, 0] - poses[:, :, None, 0], points[:, None, :, 1] - poses[:, :, None, 1]  # (B, n, L)
    dist, bearing = _range_bearing(dx, dy, poses[..., 2])
    return (dist <= sight[..., None]) & (xp.abs(bearing) <= fov[..., None] / 2) & clear & alive[..., None]


def point_rows(poses: np.ndarray, vel: np.ndarray, points: np.ndarray, scale: np.ndarray) -> np.ndarray:
    """Feature rows (B, n, L, len(ENTITY_FEATURES)) of static points (landmarks) as seen by n observers.

    Position, distance and relative velocity as for robots; no heading (sin and cos 0), health and cooldown 0,
    `team_landmark` 1, no unit type, `alive` 1.

    Args:
        poses, vel: (B, n, 3) observers' pose and (vx, vy, yaw rate).
        points: (B, L, 2) world positions.
        scale: (B, n) distance scale per observer (its sight radius).
    """
    xp = namespace(poses)
    B, n, L = poses.shape[0], poses.shape[1], points.shape[1]
    rel = body_frame(poses, points[:, None] - poses[:, :, None, :2]) / scale[..., None, None]
    rel_v = body_frame(poses, xp.broadcast_to(-vel[:, :, None, :2], (B, n, L, 2))) / SPEED_SCALE
    fixed = xp.zeros(len(ENTITY_FEATURES) - 5, dtype=poses.dtype, device=device(poses))
    fixed[ENTITY_FEATURES.index("team_landmark") - 5] = 1.0
    fixed[ENTITY_FEATURES.index("alive") - 5] = 1.0
    return xp.concat([rel, xp.linalg.vector_norm(rel, axis=-1, keepdims=True), xp.clip(rel_v, -2.0, 2.0),
                      xp.broadcast_to(fixed, (B, n, L, fixed.shape[0]))], axis=-1)


def entity_rows(
    poses: np.ndarray,
    vel: np.ndarray,
    health_frac: np.ndarray,
    cooldown_frac: np.ndarray,
    team: np.ndarray,
    units: np.ndarray,
    alive: np.ndarray,
    scale: np.ndarray,
    observers: np.ndarray,
    entities: np.ndarray,
) -> np.ndarray:
    """Feature rows (B, n, M, len(ENTITY_FEATURES)), float32, of robots `entities[k]` as seen by `observers[k]`.

    Computed in float64 and written column by column into the float32 result (no float64 row array).

    Args:
        poses, vel: (B, R, 3) world pose and (vx, vy, yaw rate).
        health_frac, cooldown_frac: (B, R) in [0, 1].
        team: (R,) team index; units: (B, R) unit-type index; alive: (B, R) bool.
        scale: (B, R) distance scale per observer (its sight radius).
        observers: (n,) robot index of each observer.
        entities: (n, M) robot index of each entity slot of each observer.
    """
    xp, dev = namespace(poses), device(poses)
    team, units, observers, entities = (xp.asarray(a, device=dev) for a in (team, units, observers, entities))
    out = xp.empty((poses.shape[0], *entities.shape, len(ENTITY_FEATURES)), dtype=xp.float32, device=dev)
    col = _COLUMN
    yaw = poses[:, observers, 2][..., None]  # (B, n, 1)
    cos_yaw, sin_yaw = xp.cos(yaw), xp.sin(yaw)  # once for both rotations
    sc = scale[:, observers][..., None]
    dx = poses[:, entities, 0] - poses[:, observers, 0][..., None]
    dy = poses[:, entities, 1] - poses[:, observers, 1][..., None]
    rel_x, rel_y = rotate(cos_yaw, sin_yaw, dx, dy)
    rel_x, rel_y = rel_x / sc, rel_y / sc
    out[..., col["rel_x"]], out[..., col["rel_y"]] = rel_x, rel_y
    out[..., col["dist"]] = xp.sqrt(rel_x * rel_x + rel_y * rel_y)
    dvx = vel[:, entities, 0] - vel[:, observers, 0][..., None]
    dvy = vel[:, entities, 1] - vel[:, observers, 1][..., None]
    rel_vx, rel_vy = rotate(cos_yaw, sin_yaw, dvx, dvy)
    out[..., col["rel_vx"]] = xp.clip(rel_vx / SPEED_SCALE, -2.0, 2.0)
    out[..., col["rel_vy"]] = xp.clip(rel_vy / SPEED_SCALE, -2.0, 2.0)
    heading = poses[:, entities, 2] - yaw
    out[..., col["rel_sin_heading"]], out[..., col["rel_cos_heading"]] = xp.sin(heading), xp.cos(heading)
    out[..., col["health"]] = health_frac[:, entities]
    out[..., col["cooldown"]] = cooldown_frac[:, entities]
    same = team[entities] == team[observers][:, None]  # (n, M)
    out[..., col["team_ally"]], out[..., col["team_enemy"]], out[..., col["team_landmark"]] = same, ~same, 0.0
    unit = units[:, entities]
    for k, name in enumerate(UNIT_NAMES):  # one column at a time: a (..., 4) one-hot write ran 3x slower
        out[..., col[f"unit_{name}"]] = unit == k
    out[..., col["alive"]] = alive[:, entities]
    return out


def lidar_directions(num_rays: int) -> np.ndarray:
    """(num_rays,) body-frame ray angles, evenly spread over the full circle starting straight ahead."""
    return np.arange(num_rays) * (2 * np.pi / max(num_rays, 1))
