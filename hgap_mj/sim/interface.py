"""The world interface that `VecEnv` uses, written once: `World`, the base class of every physics backend
(`hgap_mj.sim.backend.make_world` picks one).

Two backends implement it: `BatchedWorld` (`mujoco.batch`, threads on the CPU, the default) and `WarpWorld`
(MuJoCo Warp, on a GPU or the CPU; the `warp` extra). Everything is batched over
B arenas and R robots; a backend owns its model, state and ray casting, and the env above it only sees robots
(poses, velocities, sensors, wrecks) and lines of sight. Readouts, rays and fault flags are numpy arrays from
`BatchedWorld` and torch tensors on the Warp device from `WarpWorld`; ids, wrecks, unit types and reset poses
are numpy on the host for both.
"""

from __future__ import annotations

import abc
import functools
from typing import Any

import mujoco
import numpy as np

from hgap_mj.arrays import copy, host, namespace
from hgap_mj.sim.builder import SPAWN_CLEARANCE, WHEEL_RADIUS, ArenaModel, build_arena
from hgap_mj.sim.spec import ArenaSpec, RobotSpec, SimConfig
from hgap_mj.sim.units import SENSOR_HEIGHT, UNIT_NAMES


SIGHT_GROUP = 0  # geom group that blocks sight rays: walls, obstacles, wrecks
LIVE_GROUP = 1  # living chassis: solid, but transparent to sight
WRECK_BRAKE = 1.0  # N·m·s/rad of wheel-joint damping on a wreck (50 made contact-heavy scenes unstable)


def check_ids(ids: np.ndarray | None, num_envs: int) -> np.ndarray:
    if ids is None:
        return np.arange(num_envs)
    ids = np.asarray(ids, dtype=np.int64).reshape(-1)
    if ids.size and (ids.min() < 0 or ids.max() >= num_envs):
        raise ValueError(f"arena ids must be in [0, {num_envs}), got {ids.tolist()}")
    return ids


# Model fields that a unit type sets on one robot, read from a compiled one-robot arena so that they are
# exactly what the builder would have compiled. (field, which index array of ArenaModel selects them)
UNIT_FIELDS = (
    ("geom_size", "chassis_geom"), ("geom_rbound", "chassis_geom"), ("geom_aabb", "chassis_geom"),
    ("body_mass", "chassis_body"), ("body_inertia", "chassis_body"), ("body_ipos", "chassis_body"),
    ("body_pos", "wheel_bodies"), ("geom_pos", "caster_geoms"),
    ("actuator_ctrlrange", "actuators"), ("actuator_forcerange", "actuators"),
)


@functools.cache
def unit_table(sim: SimConfig) -> dict[str, np.ndarray]:
    """Each `UNIT_FIELDS` field of one robot of every unit type, (len(UNIT_NAMES), ...): one small compile per
    unit type, once per process and timing."""
    values = []
    for name in UNIT_NAMES:
        one = build_arena(ArenaSpec(2.0, 2.0, (RobotSpec(0, name, 0.0, 0.0),)), sim)
        values.append({f: getattr(one.model, f)[getattr(one, idx)[0]].copy() for f, idx in UNIT_FIELDS})
    return {f: np.stack([v[f] for v in values]) for f, _ in UNIT_FIELDS}


def write_units(fields: dict[str, np.ndarray], arena: ArenaModel, ids: np.ndarray, units: np.ndarray,
                sim: SimConfig) -> None:
    """Write the unit types `units` (n, R) of arenas `ids` into per-arena model fields `fields` (B, n_f, ...) in
    place."""
    table = unit_table(sim)
    for f, idx in UNIT_FIELDS:
        where = np.ix_(ids, getattr(arena, idx).reshape(-1))  # a robot's one or two entries of the field
        values = table[f][units]  # (n, R, ...) in MuJoCo's layout; a backend may shape an entry otherwise
        fields[f][where] = values.reshape(fields[f][where].shape)


def has_fixed_occluders(arena: ArenaModel) -> bool:
    """Whether sight-blocking geoms other than the wall planes and the chassis (obstacles) are in the model.

    Every sensor and landmark lies inside the walls, and a segment between two points on the inner side of a
    plane never crosses it; so without fixed occluders only wrecks can block a line of sight.
    """
    model = arena.model
    opaque = model.geom_group == SIGHT_GROUP
    opaque[arena.chassis_geom] = False
    return bool((opaque & (model.geom_type != mujoco.mjtGeom.mjGEOM_PLANE)).any())


def yaw_from_quat(quat: np.ndarray) -> np.ndarray:
    """Yaw (radians) of (..., 4) unit quaternions in MuJoCo's (w, x, y, z) order."""
    w, x, y, z = quat[..., 0], quat[..., 1], quat[..., 2], quat[..., 3]
    return namespace(quat).atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))


class World(abc.ABC):
    """B arenas of one arena model: the world interface `VecEnv` uses, and what every backend derives from its
    state rows (poses, velocities, sensor positions and lines of sight through the backend's `ray`). A backend keeps (B, nq) / (B, nv) float64 arrays `_qpos` / `_qvel` of the
    current state, numpy arrays or tensors on its device; the readouts compute where they are, in namespace
    `xp`, and `_put` brings the host's index and flag arrays there. Wrecks, unit types and resets stay on the host;
    `disabled_xp` and the wheel speeds are their copies where the state is, refreshed whenever they change, so that
    a step copies no flags to the device.

    Attributes:
        num_envs: B; num_robots: R.
        units: (B, R) unit-type index of each robot (into `hgap_mj.sim.UNIT_NAMES`).
        disabled: (B, R) bool, wrecks.
        disabled_xp: `disabled` where the state is (the same array on the host; a tensor on a device), kept up to date.
        sim: physics timing.

    Args: as `BatchedWorld`'s first three.
    """

    num_envs: int
    num_robots: int
    units: np.ndarray
    disabled: np.ndarray
    disabled_xp: Any
    sim: SimConfig
    _qpos: np.ndarray
    _qvel: np.ndarray

    def __init__(self, arena: ArenaModel, num_envs: int, sim: SimConfig | None = None):
        if num_envs < 1:
            raise ValueError(f"num_envs must be >= 1, got {num_envs}")
        self.arena = arena
        self.sim = sim or SimConfig()
        if not np.isclose(arena.model.opt.timestep, self.sim.timestep):
            raise ValueError(
                f"model timestep {arena.model.opt.timestep} differs from SimConfig.timestep {self.sim.timestep}; "
                "build the arena with the same SimConfig"
            )
        self.num_envs = num_envs
        self.num_robots = arena.num_robots
        self.units = np.array([[UNIT_NAMES.index(u.name) for u in arena.units]] * num_envs)  # (B, R)
        self.disabled = np.zeros((num_envs, self.num_robots), dtype=bool)
        self._act = arena.actuators  # (R, 2)
        self._root_pos = np.stack([arena.qpos_adr + k for k in range(3)], axis=-1)  # (R, 3)
        self._root_quat = np.stack([arena.qpos_adr + 3 + k for k in range(4)], axis=-1)  # (R, 4)
        self._root_vel = np.stack([arena.qvel_adr + k for k in range(6)], axis=-1)  # (R, 6)
        self._wheel_speed_b = np.array([[u.top_wheel_speed for u in arena.units]] * num_envs)  # (B, R)
        self._fixed_occluders = has_fixed_occluders(arena)
        self.xp, self._device = np, "cpu"
        self._geom_body, self._chassis_body = arena.model.geom_bodyid, arena.chassis_body
        self._mirror_flags()

    def _put(self, x: np.ndarray) -> np.ndarray:
        """Array `x` where this world's state is (for a world on the host, as a numpy array)."""
        return np.asarray(x)

    def _mirror_flags(self) -> None:
        """Puts the wreck flags (`disabled_xp`) and the top wheel speeds where the state is; on the host they are
        the arrays themselves."""
        self.disabled_xp = self._put(self.disabled)
        self._wheel_speed_xp = self._put(self._wheel_speed_b)

    @property
    def team(self) -> np.ndarray:
        """(R,) team index of each robot."""
        return self.arena.team

    def _spawn_poses(self, ids: np.ndarray, poses: np.ndarray | None) -> np.ndarray:
        """(n, R, 3) x, y, yaw of every robot of arenas `ids` at reset: `poses`, or the spec's spawns if None.

        Raises:
            ValueError: poses of the wrong shape or not finite.
        """
        if poses is None:
            poses = np.array([[r.x, r.y, r.yaw] for r in self.arena.spec.robots])[None].repeat(len(ids), 0)
        poses = np.asarray(poses, dtype=np.float64)
        if poses.shape != (len(ids), self.num_robots, 3) or not np.isfinite(poses).all():
            raise ValueError(f"poses must be finite with shape {(len(ids), self.num_robots, 3)}, got {poses.shape}")
        return poses

    def _place(self, qpos: np.ndarray, poses: np.ndarray) -> None:
        """Write poses (n, R, 3) into state rows qpos (n, nq): every free joint upright, just above the floor."""
        qpos[:, self._root_pos] = np.concatenate(
            [poses[..., :2], np.full((*poses.shape[:2], 1), WHEEL_RADIUS + SPAWN_CLEARANCE)], axis=-1
        )
        half = poses[..., 2] / 2
        quat = np.zeros((*poses.shape[:2], 4))
        quat[..., 0], quat[..., 3] = np.cos(half), np.sin(half)
        qpos[:, self._root_quat] = quat

    def _take_units(self, ids: np.ndarray | None, units: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Checked (ids, units) of a `set_units` call, recorded in `units` and the top wheel speeds.

        Raises:
            ValueError: an arena id out of range, or units that are not (n, R) indices into UNIT_NAMES.
        """
        ids = check_ids(ids, self.num_envs)
        units = np.asarray(units, dtype=np.int64)
        if units.shape != (len(ids), self.num_robots) or units.min(initial=0) < 0 or units.max(initial=0) >= len(UNIT_NAMES):
            raise ValueError(f"units must be indices into {UNIT_NAMES} with shape {(len(ids), self.num_robots)}")
        self.units[ids] = units
        self._wheel_speed_b[ids] = unit_table(self.sim)["actuator_ctrlrange"][units][..., 0, 1]
        self._mirror_flags()
        return ids, units

    def _wheel_targets(self, commands: np.ndarray) -> np.ndarray:
        """(B, R, 2) wheel velocity targets (rad/s) of commands, as `BatchedWorld.set_commands` documents.

        Raises:
            ValueError: wrong shape, NaN/inf, or outside [-1, 1].
        """
        xp = self.xp
        commands = xp.astype(self._put(commands), xp.float64)
        expected = (self.num_envs, self.num_robots, 2)
        if tuple(commands.shape) != expected:
            raise ValueError(f"wheel commands: expected shape {expected} (arenas, robots, wheels), got {tuple(commands.shape)}")
        if not (xp.all(xp.isfinite(commands)) and xp.all(xp.abs(commands) <= 1.0 + 1e-6)):
            commands = host(commands)  # the checks on the host name the problem
            if not np.isfinite(commands).all():
                bad = tuple(int(i) for i in np.argwhere(~np.isfinite(commands))[0])
                raise ValueError(f"wheel commands must be finite; got {commands[bad]} at index {bad}")
            raise ValueError(f"wheel commands must lie in [-1, 1]; got max |command| {np.abs(commands).max():.4g}")
        return xp.where(self.disabled_xp[..., None], 0.0, commands) * self._wheel_speed_xp[..., None]

    # ------------------------------------------------------------------ state
    def set_state(self, state: dict[str, np.ndarray]) -> None:
        """Restores a ``get_state()`` of a world of the same arena and size; the next steps are bit-identical.

        Raises:
            ValueError: If a key is missing or an array has the wrong shape.
        """
        for key, now in self.get_state().items():
            if key not in state or np.shape(state[key]) != now.shape:
                raise ValueError(f"world state {key!r}: expected shape {now.shape}, got "
                                 f"{np.shape(state[key]) if key in state else 'nothing'}")
        ids = np.arange(self.num_envs)
        if self._units_were_set() or not np.array_equal(state["units"], self.units):
            self.set_units(ids, state["units"])
        self._set_disabled(ids, np.asarray(state["disabled"], dtype=bool))
        self._restore_physics(state)

    def disable(self, mask: np.ndarray) -> None:
        """Turn robots into wrecks: wheels braked, casters dragging, chassis opaque to sight.

        Args:
            mask: (B, R) bool, robots to disable (already-disabled ones stay so).
        """
        mask = np.asarray(mask, dtype=bool)
        if mask.shape != self.disabled.shape:
            raise ValueError(f"mask shape: expected {self.disabled.shape}, got {mask.shape}")
        ids = np.flatnonzero((mask & ~self.disabled).any(axis=1))
        if ids.size:
            self._set_disabled(ids, self.disabled[ids] | mask[ids])

    @abc.abstractmethod
    def reset(self, ids: np.ndarray | None = None, poses: np.ndarray | None = None) -> None:
        """Arenas `ids` (all if None) at rest at poses (n, R, 3), every robot alive."""

    @abc.abstractmethod
    def step(self, commands: np.ndarray | None = None) -> np.ndarray:
        """One control step with wheel commands (B, R, 2) in [-1, 1]; returns (B,) bool physics faults."""

    @abc.abstractmethod
    def get_state(self) -> dict[str, np.ndarray]:
        """Copies of everything that determines the future of every arena."""

    @abc.abstractmethod
    def set_units(self, ids: np.ndarray, units: np.ndarray) -> None:
        """Give robots of arenas `ids` the unit types `units` (n, R); call before their reset."""

    def _set_disabled(self, ids: np.ndarray, disabled: np.ndarray) -> None:
        """Make robots of arenas `ids` wrecks where `disabled` (n, R), alive elsewhere."""
        self.disabled[ids] = disabled
        self._apply_wrecks(ids, disabled)
        self._mirror_flags()

    @abc.abstractmethod
    def _apply_wrecks(self, ids: np.ndarray, disabled: np.ndarray) -> None:
        """The engine's part of `_set_disabled`: wreck or revive robots of arenas `ids` as `disabled` (n, R) says."""

    @abc.abstractmethod
    def _restore_physics(self, state: dict[str, np.ndarray]) -> None:
        """The engine's part of `set_state`, after units and wrecks."""

    def _units_were_set(self) -> bool:
        """Whether `set_units` may have left per-arena fields that `set_state` must rewrite even for equal units."""
        return False

    def synchronize(self) -> None:
        """Wait for the world's queued work: nothing to wait for on the host."""

    # ---------------------------------------------------------------- readout
    def robot_poses(self) -> np.ndarray:
        """(B, R, 3): x, y (metres) and yaw (radians) of every robot."""
        pos = self._qpos[:, self._root_pos[:, :2]]
        yaw = yaw_from_quat(self._qpos[:, self._root_quat])
        return self.xp.concat([pos, yaw[..., None]], axis=-1)

    def robot_heights(self) -> np.ndarray:
        """(B, R): chassis body origin height (metres)."""
        return self._qpos[:, self._root_pos[:, 2]]

    def robot_up(self) -> np.ndarray:
        """(B, R): z component of each chassis' up axis (1 upright, 0 on its side)."""
        q = self._qpos[:, self._root_quat]
        return 1.0 - 2.0 * (q[..., 1] ** 2 + q[..., 2] ** 2)

    def robot_velocities(self) -> np.ndarray:
        """(B, R, 3): world-frame vx, vy (m/s) and yaw rate (rad/s) of every robot."""
        v = self._qvel[:, self._root_vel]
        return v[..., [0, 1, 5]]  # free joint: linear velocity in world frame, angular in body frame

    def sensor_positions(self) -> np.ndarray:
        """(B, R, 3): each robot's sight origin in world coordinates."""
        pos = copy(self._qpos[:, self._root_pos])
        pos[..., 2] += SENSOR_HEIGHT
        return pos

    # ------------------------------------------------------------------- rays
    def robot_contacts(self) -> np.ndarray:
        """(B, R) int: contact points between each robot's chassis and other robots, at the last physics step.

        Read from the arena's contact sensors (build with ``ArenaSpec(robot_contacts=True)``).

        Raises:
            RuntimeError: the arena was built without them.
        """
        adr = self.arena.contact_sensors
        if adr is None:
            raise RuntimeError("this arena has no contact sensors; build it with ArenaSpec(robot_contacts=True)")
        xp, data = self.xp, self._sensor_values()
        return xp.astype(xp.round(data[:, adr[:, 0]] - data[:, adr[:, 1]]), xp.int64)

    @abc.abstractmethod
    def _sensor_values(self) -> np.ndarray:
        """(B, nsensordata) sensor readings of the last physics step."""

    @abc.abstractmethod
    def ray(self, origins: np.ndarray, vectors: np.ndarray, exclude_body: np.ndarray,
            ids: np.ndarray | None = None, static: bool = True) -> tuple[np.ndarray, np.ndarray]:
        """Rays (n, K) from origins (n, K, 3) along vectors (n, K, 3) against sight-blocking geoms (walls,
        obstacles, wrecks) of arenas `ids` (all if None), each ignoring body exclude_body[n, k] (-1: none).
        With `static` False the static geoms (walls, obstacles) may be skipped: a caller whose segments cannot
        cross them says so to save the work. Returns distance in units of |vector| and geom id, both -1 for a
        miss."""

    def ray_from_robots(self, robots: np.ndarray, vectors: np.ndarray,
                        ids: np.ndarray | None = None) -> np.ndarray:
        """Rays from robots' sensors (lidar), each ignoring its own chassis.

        Args:
            robots: (n, K) robot index of each ray, on the host or where the state is.
            vectors: (n, K, 3) ray vectors.
            ids: the n arenas, or None for all B.

        Returns:
            (n, K) distance to the first sight-blocking hit in units of |vector|, -1 for a miss.
        """
        robots = self._put(robots)
        dist, _ = self.ray(self._sensors_of(robots, ids), vectors, self._chassis_body[robots], ids)
        return dist

    def _sensors_of(self, robots: np.ndarray, ids: np.ndarray | None) -> np.ndarray:
        """(n, K, 3) sensor positions of robots `robots` (n, K; an array where the state is) in arenas `ids`
        (all if None)."""
        sensors = self.sensor_positions() if ids is None else self.sensor_positions()[ids]
        return sensors[self.xp.arange(robots.shape[0], device=self._device)[:, None], robots]

    def line_of_sight_to_points(self, observers: np.ndarray, points: np.ndarray,
                                ids: np.ndarray | None = None) -> np.ndarray:
        """Whether nothing opaque lies between robots' sensors and fixed points (landmarks).

        Args:
            observers: (n, K) or (K,) robot index of each ray.
            points: (n, K, 3) world point of each ray.
            ids: the n arenas, or None for all B.

        Returns:
            (n, K) bool: true where the segment from the observer's sensor to the point is clear of walls,
            obstacles and wrecks.
        """
        xp = self.xp
        observers = np.broadcast_to(host(observers), points.shape[:2])
        clear = xp.ones(tuple(points.shape[:2]), dtype=xp.bool, device=self._device)
        rows, cast = self._occludable(ids)
        if rows is None:
            return clear
        observers, points = self._put(observers[rows]), points[rows]
        origins = self._sensors_of(observers, cast)
        dist, _ = self.ray(origins, points - origins, self._chassis_body[observers], cast, self._fixed_occluders)
        clear[rows] = ~((dist >= 0) & (dist < 1))
        return clear

    def line_of_sight(self, observers: np.ndarray, targets: np.ndarray, ids: np.ndarray | None = None) -> np.ndarray:
        """Whether nothing opaque lies between robots' sensors.

        Args:
            observers: (K,) robot indices, on the host or where the state is (the env's, put there once).
            targets: (K,) robot indices, likewise.
            ids: the n arenas, or None for all B.

        Returns:
            (n, K) bool: true where the segment from observer k's sensor to target k's sensor is clear
            of walls, obstacles and wrecks other than the target itself.
        """
        xp = self.xp
        clear = xp.ones((self.num_envs if ids is None else len(ids), len(observers)), dtype=xp.bool, device=self._device)
        rows, cast = self._occludable(ids)
        if rows is None:
            return clear
        sensors = self.sensor_positions() if cast is None else self.sensor_positions()[cast]
        origins = sensors[:, observers]
        vectors = sensors[:, targets] - origins
        exclude = xp.broadcast_to(self._chassis_body[observers], tuple(origins.shape[:2]))
        # between two sensors, the walls never block (has_fixed_occluders): without obstacles only wrecks can
        dist, geom = self.ray(origins, vectors, exclude, cast, self._fixed_occluders)
        hit_body = self._geom_body[xp.where(geom >= 0, geom, 0)]  # a miss (-1) is masked by its distance
        clear[rows] = ~((dist >= 0) & (dist < 1) & (hit_body != self._chassis_body[targets]))
        return clear

    def _occludable(self, ids: np.ndarray | None) -> tuple[np.ndarray | slice | None, np.ndarray | None]:
        """Which of arenas `ids` (all if None) need sight rays: all with fixed occluders, else those with a wreck.

        Returns (rows, arenas): rows of the caller's (n, ...) arrays (a slice for all, None for none) and the
        arena ids to cast in (None for all B)."""
        if self._fixed_occluders:
            return slice(None), ids
        wrecked = self.disabled.any(axis=1) if ids is None else self.disabled[ids].any(axis=1)
        if wrecked.all():
            return slice(None), ids
        rows = np.flatnonzero(wrecked)
        if rows.size == 0:
            return None, None
        return rows, rows if ids is None else ids[rows]
