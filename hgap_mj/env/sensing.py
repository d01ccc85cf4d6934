"""Sight-limited sensing: who sees whom, and the normalised feature rows an observer receives.

Everything is vectorised over arenas (B), observers (R) and entities; the only loop-free ray work is
one `mujoco.batch` ray query for all robot pairs.
"""

from __future__ import annotations

import numpy as np

from hgap_mj.sim import UNIT_NAMES

SPEED_SCALE = 1.0  # m/s: relative speeds are divided by this
YAW_RATE_SCALE = 6.0  # rad/s

ENTITY_FEATURES: tuple[str, ...] = (
    "rel_x", "rel_y", "dist", "rel_vx", "rel_vy", "rel_sin_heading", "rel_cos_heading", "health", "cooldown",
    "team_ally", "team_enemy", "team_landmark", *(f"unit_{u}" for u in UNIT_NAMES), "alive",
)
OWN_FEATURES: tuple[str, ...] = (
    "health", "cooldown", "vx", "vy", "yaw_rate", "sin_yaw", "cos_yaw", "x", "y",
    *(f"unit_{u}" for u in UNIT_NAMES), "weapon_range", "sight_radius",
)


def wrap_angle(a: np.ndarray) -> np.ndarray:
    return (a + np.pi) % (2 * np.pi) - np.pi


def body_frame(poses: np.ndarray, vectors: np.ndarray) -> np.ndarray:
    """Rotate world-frame (B, R, K, 2) vectors into each observer's body frame; poses (B, R, 3)."""
    c, s = np.cos(poses[..., 2])[..., None], np.sin(poses[..., 2])[..., None]
    x, y = vectors[..., 0], vectors[..., 1]
    return np.stack([c * x + s * y, -s * x + c * y], axis=-1)


def visibility(
    poses: np.ndarray, alive: np.ndarray, sight: np.ndarray, fov: np.ndarray, clear: np.ndarray
) -> np.ndarray:
    """(B, R, R) bool: observer i senses robot j.

    Args:
        poses: (B, R, 3) x, y, yaw.
        alive: (B, R) bool; dead observers sense nothing (wrecks are still seen by others).
        sight: (B, R) sight radius per observer.
        fov: (B, R) full field of view per observer (radians).
        clear: (B, R, R) bool line of sight (symmetric), from the world's ray query.
    """
    delta = poses[:, None, :, :2] - poses[:, :, None, :2]  # (B, i, j, 2)
    dist = np.linalg.norm(delta, axis=-1)
    bearing = wrap_angle(np.arctan2(delta[..., 1], delta[..., 0]) - poses[:, :, None, 2])
    seen = (dist <= sight[..., None]) & (np.abs(bearing) <= fov[..., None] / 2) & clear & alive[..., None]
    n = poses.shape[1]
    seen[:, np.arange(n), np.arange(n)] = False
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
    delta = points[:, None, :, :] - poses[:, :, None, :2]  # (B, n, L, 2)
    dist = np.linalg.norm(delta, axis=-1)
    bearing = wrap_angle(np.arctan2(delta[..., 1], delta[..., 0]) - poses[:, :, None, 2])
    return (dist <= sight[..., None]) & (np.abs(bearing) <= fov[..., None] / 2) & clear & alive[..., None]


def point_rows(poses: np.ndarray, vel: np.ndarray, points: np.ndarray, scale: np.ndarray) -> np.ndarray:
    """Feature rows (B, n, L, len(ENTITY_FEATURES)) of static points (landmarks) as seen by n observers.

    Position, distance and relative velocity as for robots; no heading (sin and cos 0), health and cooldown 0,
    `team_landmark` 1, no unit type, `alive` 1.

    Args:
        poses, vel: (B, n, 3) observers' pose and (vx, vy, yaw rate).
        points: (B, L, 2) world positions.
        scale: (B, n) distance scale per observer (its sight radius).
    """
    B, n, L = poses.shape[0], poses.shape[1], points.shape[1]
    rel = body_frame(poses, points[:, None] - poses[:, :, None, :2]) / scale[..., None, None]
    rel_v = body_frame(poses, np.broadcast_to(-vel[:, :, None, :2], (B, n, L, 2))) / SPEED_SCALE
    fixed = np.zeros(len(ENTITY_FEATURES) - 5)
    fixed[ENTITY_FEATURES.index("team_landmark") - 5] = 1.0
    fixed[ENTITY_FEATURES.index("alive") - 5] = 1.0
    return np.concatenate([rel, np.linalg.norm(rel, axis=-1, keepdims=True), np.clip(rel_v, -2.0, 2.0),
                           np.broadcast_to(fixed, (B, n, L, len(fixed)))], axis=-1)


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
    """Feature rows (B, n, M, len(ENTITY_FEATURES)) of robots `entities[k]` as seen by `observers[k]`.

    Args:
        poses, vel: (B, R, 3) world pose and (vx, vy, yaw rate).
        health_frac, cooldown_frac: (B, R) in [0, 1].
        team: (R,) team index; units: (B, R) unit-type index; alive: (B, R) bool.
        scale: (B, R) distance scale per observer (its sight radius).
        observers: (n,) robot index of each observer.
        entities: (n, M) robot index of each entity slot of each observer.
    """
    B = poses.shape[0]
    obs_pose = poses[:, observers]  # (B, n, 3)
    ent_pose = poses[:, entities]  # (B, n, M, 3)
    sc = scale[:, observers][..., None]  # (B, n, 1)
    rel = body_frame(obs_pose, ent_pose[..., :2] - obs_pose[:, :, None, :2]) / sc[..., None]
    rel_v = body_frame(obs_pose, vel[:, entities, :2] - vel[:, observers, None, :2]) / SPEED_SCALE
    heading = ent_pose[..., 2] - obs_pose[:, :, None, 2]
    same = team[entities] == team[observers][:, None]  # (n, M)
    team_cols = np.stack([same, ~same, np.zeros_like(same)], axis=-1).astype(np.float64)
    unit_cols = np.eye(len(UNIT_NAMES))[units[:, entities]]  # (B, n, M, U)
    return np.concatenate(
        [
            rel,
            np.linalg.norm(rel, axis=-1, keepdims=True),
            np.clip(rel_v, -2.0, 2.0),
            np.sin(heading)[..., None],
            np.cos(heading)[..., None],
            health_frac[:, entities][..., None],
            cooldown_frac[:, entities][..., None],
            np.broadcast_to(team_cols, (B, *team_cols.shape)),
            unit_cols,
            alive[:, entities][..., None].astype(np.float64),
        ],
        axis=-1,
    )


def lidar_directions(num_rays: int) -> np.ndarray:
    """(num_rays,) body-frame ray angles, evenly spread over the full circle starting straight ahead."""
    return np.arange(num_rays) * (2 * np.pi / max(num_rays, 1))
