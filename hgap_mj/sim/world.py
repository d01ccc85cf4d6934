"""`BatchedWorld`: B copies of one compiled arena, stepped in C on a thread pool by mujoco.batch (the default
backend of `hgap_mj.sim.interface.World`); numpy arrays throughout."""

from __future__ import annotations

import mujoco
import mujoco.batch  # noqa: F401  (the submodule is not imported by `import mujoco`)
import numpy as np

from hgap_mj.sim.interface import LIVE_GROUP, SIGHT_GROUP, UNIT_FIELDS, WRECK_BRAKE, World, check_ids, write_units
from hgap_mj.sim.builder import ArenaModel
from hgap_mj.sim.spec import SimConfig

WRECK_CASTER_PRIORITY = -1  # below the floor's 0: a wreck's casters take the floor's friction and skid


STATE_FIELDS = ("time", "qpos", "qvel", "act", "qacc_warmstart", "ctrl", "qfrc_applied", "xfrc_applied", "eq_active",
                "mocap_pos", "mocap_quat", "userdata", "plugin_state", "history")
"""The MjData fields of a state row (mjSTATE_INTEGRATION): together they determine every future step."""


class BatchedWorld(World):
    """B arenas of one model, stepped by `mujoco.batch` on a thread pool.

    Args:
        arena: the compiled arena.
        num_envs: B, the number of arenas.
        sim: physics timing; `substeps` physics steps per `step()`.
        nthread: threads for mujoco.batch (0: all cores).
    """

    def __init__(self, arena: ArenaModel, num_envs: int, sim: SimConfig | None = None, nthread: int = 0):
        super().__init__(arena, num_envs, sim)
        self.batch = mujoco.batch.Batch(arena.model, num_envs, nthread)
        self._qpos = self.batch.bind("qpos")
        self._qvel = self.batch.bind("qvel")
        self._ctrl = self.batch.bind("ctrl")
        # per-arena model fields that change when a robot becomes a wreck
        self._geom_group = self.batch.expand("geom_group")
        self._wheel_damping = self.batch.expand("dof_damping")
        self._geom_priority = self.batch.expand("geom_priority")
        self._unit_fields: dict[str, np.ndarray] = {}
        self._ray_groups = np.zeros(mujoco.mjNGROUP, np.uint8)
        self._ray_groups[SIGHT_GROUP] = 1
        self._warnings_seen = np.zeros(num_envs, dtype=np.int64)
        self.reset()

    # ------------------------------------------------------------------ state
    def reset(self, ids: np.ndarray | None = None, poses: np.ndarray | None = None) -> None:
        """Reset arenas to rest at spawn poses, bit-exactly (state rows are mjSTATE_INTEGRATION).

        Args:
            ids: arenas to reset, or None for all (the VMAS `env_index` convention).
            poses: (n, R, 3) x, y, yaw for each reset arena, or None for the spec's spawns.
        """
        ids = check_ids(ids, self.num_envs)
        if ids.size == 0:
            return
        poses = self._spawn_poses(ids, poses)
        self.batch.reset(ids, stage=mujoco.mjtStage.mjSTAGE_NONE)
        self._set_disabled(ids, np.zeros((len(ids), self.num_robots), dtype=bool))
        qpos = self._qpos[ids]
        self._place(qpos, poses)
        self._qpos[ids] = qpos
        self.batch.forward(ids)
        self._warnings_seen[ids] = self.batch.warning[ids, :, 1].sum(axis=1)

    def get_state(self) -> dict[str, np.ndarray]:
        """Copies of everything that determines the future of every arena: the state rows
        (``STATE_FIELDS``), the wrecks, the unit types and the warning counters."""
        state = {f"physics/{f}": self.batch.bind(f).copy() for f in STATE_FIELDS}
        state.update(disabled=self.disabled.copy(), units=self.units.copy(), warnings_seen=self._warnings_seen.copy())
        return state

    def _restore_physics(self, state: dict[str, np.ndarray]) -> None:
        for f in STATE_FIELDS:
            self.batch.bind(f)[...] = state[f"physics/{f}"]
        self._warnings_seen = np.array(state["warnings_seen"], dtype=np.int64)

    def _apply_wrecks(self, ids: np.ndarray, disabled: np.ndarray) -> None:
        d = disabled[:, :, None]  # (n, R, 1)
        self._geom_group[np.ix_(ids, self.arena.chassis_geom)] = np.where(disabled, SIGHT_GROUP, LIVE_GROUP)
        dofs = self.arena.wheel_dofs.reshape(-1)
        default = self.arena.model.dof_damping[dofs].reshape(1, -1, 2)
        self._wheel_damping[np.ix_(ids, dofs)] = np.where(d, WRECK_BRAKE, default).reshape(len(ids), -1)
        # Braked wheels alone let a pushed wreck tip onto its frictionless casters and slide; a wreck's
        # casters drag on the floor instead.
        casters = self.arena.caster_geoms.reshape(-1)
        default = self.arena.model.geom_priority[casters].reshape(1, -1, 2)
        self._geom_priority[np.ix_(ids, casters)] = np.where(d, WRECK_CASTER_PRIORITY, default).reshape(len(ids), -1)

    def set_units(self, ids: np.ndarray, units: np.ndarray) -> None:
        """Give robots other unit types in some arenas (per-arena model fields, as SMACv2 redraws unit mixes).

        Chassis size and mass, wheel track, casters and wheel actuator limits change; derived constants are
        recomputed with mj_setConst. Call before `reset` of the same arenas.

        Args:
            ids: (n,) arenas.
            units: (n, R) unit-type indices into `hgap_mj.sim.UNIT_NAMES`.
        """
        ids, units = self._take_units(ids, units)
        if not self._unit_fields:
            self._unit_fields = {f: self.batch.expand(f) for f, _ in UNIT_FIELDS}
        write_units(self._unit_fields, self.arena, ids, units, self.sim)
        self.batch.set_const(ids)

    # --------------------------------------------------------------- stepping
    def set_commands(self, commands: np.ndarray) -> None:
        """Set wheel commands for the next step.

        Args:
            commands: (B, R, 2) left/right wheel velocity as a fraction of each unit's top wheel speed, in [-1, 1].
                Wrecks ignore their commands and brake.

        Raises:
            ValueError: wrong shape, NaN/inf, or outside [-1, 1]; the state is unchanged.
        """
        target = self._wheel_targets(commands)
        self._ctrl[:, self._act] = target

    def step(self, commands: np.ndarray | None = None) -> np.ndarray:
        """Advance every arena by one control step (`substeps` physics steps).

        Args:
            commands: optional (B, R, 2) wheel commands, as set_commands.

        Returns:
            (B,) bool, arenas that blew up in this step (MuJoCo error or warning, or a non-finite state).
            MuJoCo already reset a blown-up simulation's data; the caller should reset it to spawn poses.
        """
        if commands is not None:
            self.set_commands(commands)
        faulted = np.zeros(self.num_envs, dtype=bool)
        try:
            self.batch.step(nstep=self.sim.substeps)
        except mujoco.batch.SimulationError as err:
            faulted[err.ids] = True
        warnings = self.batch.warning[:, :, 1].sum(axis=1)
        faulted |= warnings > self._warnings_seen
        self._warnings_seen = warnings
        faulted |= ~np.isfinite(self._qpos).all(axis=1) | ~np.isfinite(self._qvel).all(axis=1)
        return faulted

    def _sensor_values(self) -> np.ndarray:
        return self.batch.bind("sensordata")

    def _units_were_set(self) -> bool:
        return bool(self._unit_fields)

    def ray(self, origins: np.ndarray, vectors: np.ndarray, exclude_body: np.ndarray,
            ids: np.ndarray | None = None, static: bool = True) -> tuple[np.ndarray, np.ndarray]:
        """Cast rays against sight-blocking geoms (walls, obstacles, wrecks) in every arena, or in arenas `ids`.

        Args:
            origins: (n, K, 3) ray origins, n = B or len(ids).
            vectors: (n, K, 3) ray vectors; distances are returned in units of |vector|.
            exclude_body: (n, K) body id each ray ignores, or -1.
            ids: the arenas, or None for all.
            static: include the static geoms (walls, obstacles): mj_ray's flg_static.

        Returns:
            dist (n, K), -1 for a miss; geom id (n, K), -1 for a miss.
        """
        return self.batch.ray(origins, vectors, self._ray_groups, static, exclude_body, ids=ids)
