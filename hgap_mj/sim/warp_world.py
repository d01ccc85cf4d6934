"""B copies of one compiled arena, stepped by MuJoCo Warp on a Warp device (a CUDA GPU, or the CPU).

The same MJCF arena as `BatchedWorld`, with its per-arena rules expressed through the model fields that
MuJoCo Warp can batch over worlds (`geom_group` and `geom_priority` cannot be):

* Living chassis are transparent to sight: rays take the sight group and the chassis group, and a living
  chassis is invisible to them through a zero alpha in the per-world `geom_rgba` (MuJoCo's rays skip
  invisible geoms). A wreck's chassis is opaque (alpha 1).
* A wreck does not slide when pushed. On the CPU its casters take the floor's friction (three contact
  dimensions, by a lower priority); here contact dimensions and priorities are fixed per model, and frictionless
  casters cannot become three-dimensional ones (at MuJoCo's minimum friction of 1e-5 the pyramidal cone is too
  ill-conditioned for float32 and the solver diverges). So a wreck's free joint gets dry friction instead,
  through the per-world `dof_frictionloss`: WRECK_FRICTION of its weight on its planar translation, that force
  at CASTER_ARM on its yaw. Pushed with 3, 6 or 12 N for a second, a wreck moves as far as on the CPU (1, 2 and
  4 mm). Living robots' physics is the CPU model's, unchanged.
* Wheel brakes, unit types (masses, sizes, gains) and resets are per world, as on the CPU.

State lives on the device in float32; this world mirrors `qpos` and `qvel` on the host after each change, in
float64, for the env above it (`ArenaWorld`'s readout).

Needs the `warp` extra: ``pip install -e ".[warp]"``.
"""

from __future__ import annotations

import mujoco
import numpy as np

from hgap_mj.sim.builder import ArenaModel
from hgap_mj.sim.spec import SimConfig
from hgap_mj.sim.world import LIVE_GROUP, SIGHT_GROUP, UNIT_FIELDS, WRECK_BRAKE, ArenaWorld, check_ids, write_units

try:
    import mujoco_warp as mjw
    import warp as wp
except ImportError as err:  # pragma: no cover - exercised only without the extra
    raise ImportError(
        f"the warp backend needs MuJoCo Warp ({err}); install it with: pip install -e \".[warp]\""
    ) from err

wp.config.quiet = True

WARP_STATE_FIELDS = ("time", "qpos", "qvel", "act", "qacc_warmstart", "ctrl", "qfrc_applied", "xfrc_applied",
                     "eq_active", "mocap_pos", "mocap_quat", "userdata", "history")
"""The Data fields of a Warp world's state (MuJoCo's mjSTATE_INTEGRATION, less plugin state, which no arena has)."""

_DERIVED_FIELDS = ("body_subtreemass", "body_invweight0", "dof_invweight0")
"""Constants that `mjw.set_const` recomputes from the unit fields: batched with them."""

WRECK_FRICTION = 0.5
"""A wreck's dry friction on its planar translation, as a fraction of its weight, and on its yaw, as that force
at the casters' arm (CASTER_ARM)."""
CASTER_ARM = 0.11
"""Metres from a chassis' centre to its casters (robot.xml)."""

RAY_RESUME = 1e-4
"""How far past its own chassis a ray resumes, in units of its vector (the chassis is convex, so once is enough)."""


class WarpWorld(ArenaWorld):
    """B arenas of one model on a Warp device.

    Args:
        arena: the compiled arena.
        num_envs: B, the number of worlds.
        sim: physics timing; `substeps` physics steps per `step()`.
        device: the Warp device: "cpu", "cuda" or "cuda:<index>".
    """

    def __init__(self, arena: ArenaModel, num_envs: int, sim: SimConfig | None = None, device: str = "cpu"):
        super().__init__(arena, num_envs, sim)
        try:
            self.device = wp.get_device(device)
        except (RuntimeError, ValueError) as err:
            raise ValueError(f"warp device {device!r} is not available ({err}); use 'cpu' or a CUDA device "
                             f"such as 'cuda:0'") from None
        self.mjmodel = arena.model
        R = self.num_robots
        self._njmax = 64 + 48 * R  # constraint rows per world: 4 per contact, about 10 contacts per robot
        with wp.ScopedDevice(self.device):
            batched = ("geom_rgba", "dof_damping", "dof_frictionloss", *(f for f, _ in UNIT_FIELDS), *_DERIVED_FIELDS)
            self.model = mjw.put_model(self.mjmodel, batch_sizes={f: num_envs for f in batched})
            self.data = mjw.put_data(self.mjmodel, mujoco.MjData(self.mjmodel), nworld=num_envs,
                                     nconmax=16 + 8 * R, njmax=self._njmax)
        # host versions of the per-world fields this world edits, written back whole after each edit (on the CPU
        # device, views of the model's own arrays)
        self._fields = {f: getattr(self.model, f).numpy() for f in batched if f not in _DERIVED_FIELDS}
        # a free joint's dofs: x, y, z in the world frame, then rotations about the body's x, y, z
        self._drag_dofs = np.stack([arena.qvel_adr, arena.qvel_adr + 1, arena.qvel_adr + 5], axis=-1)  # (R, 3)
        self._ray_groups = tuple(int(g in (SIGHT_GROUP, LIVE_GROUP)) for g in range(6))
        self.reset()

    # ------------------------------------------------------------------ helpers
    def _sync(self) -> None:
        """Refresh the host mirrors of the state after the device changed it."""
        self._qpos = self.data.qpos.numpy().astype(np.float64)
        self._qvel = self.data.qvel.numpy().astype(np.float64)

    def _push(self, *fields: str) -> None:
        """Copy the host versions of per-world model fields to the device."""
        for f in fields:
            getattr(self.model, f).assign(self._fields[f])

    def _mask(self, ids: np.ndarray) -> wp.array:
        mask = np.zeros(self.num_envs, dtype=bool)
        mask[ids] = True
        return wp.array(mask, dtype=bool, device=self.device)

    # ------------------------------------------------------------------ state
    def reset(self, ids: np.ndarray | None = None, poses: np.ndarray | None = None) -> None:
        """Reset worlds `ids` (all if None) to rest at poses (n, R, 3), or the spec's spawns; every robot alive."""
        ids = check_ids(ids, self.num_envs)
        if ids.size == 0:
            return
        poses = self._spawn_poses(ids, poses)
        self._set_disabled(ids, np.zeros((len(ids), self.num_robots), dtype=bool))
        with wp.ScopedDevice(self.device):
            mjw.reset_data(self.model, self.data, reset=self._mask(ids))
            qpos = self.data.qpos.numpy()
            rows = qpos[ids].astype(np.float64)
            self._place(rows, poses)
            qpos[ids] = rows
            self.data.qpos.assign(qpos)
            mjw.forward(self.model, self.data)  # forward leaves every other world's state as it was
        self._sync()

    def get_state(self) -> dict[str, np.ndarray]:
        """Copies of everything that determines the future of every world: the state (``WARP_STATE_FIELDS``),
        the wrecks and the unit types."""
        state = {f"physics/{f}": getattr(self.data, f).numpy().copy() for f in WARP_STATE_FIELDS}
        state.update(disabled=self.disabled.copy(), units=self.units.copy())
        return state

    def _restore_physics(self, state: dict[str, np.ndarray]) -> None:
        with wp.ScopedDevice(self.device):
            for f in WARP_STATE_FIELDS:
                getattr(self.data, f).assign(state[f"physics/{f}"])
            mjw.forward(self.model, self.data)
        self._sync()

    def _set_disabled(self, ids: np.ndarray, disabled: np.ndarray) -> None:
        self.disabled[ids] = disabled
        d = disabled[:, :, None]  # (n, R, 1)
        arena, f = self.arena, self._fields
        f["geom_rgba"][ids[:, None], arena.chassis_geom, 3] = np.where(disabled, 1.0, 0.0)
        dofs = arena.wheel_dofs.reshape(-1)
        default = self.mjmodel.dof_damping[dofs].reshape(1, -1, 2)
        f["dof_damping"][np.ix_(ids, dofs)] = np.where(d, WRECK_BRAKE, default).reshape(len(ids), -1)
        mass = self.model.body_subtreemass.numpy()[ids[:, None], arena.chassis_body]  # set_const's, on the device
        weight = mass * -self.mjmodel.opt.gravity[2]  # (n, R)
        drag = np.where(d, WRECK_FRICTION * weight[..., None] * [1.0, 1.0, CASTER_ARM], 0.0)  # (n, R, 3)
        f["dof_frictionloss"][ids[:, None], self._drag_dofs.reshape(-1)] = drag.reshape(len(ids), -1)
        self._push("geom_rgba", "dof_damping", "dof_frictionloss")

    def set_units(self, ids: np.ndarray, units: np.ndarray) -> None:
        """Give robots of worlds `ids` the unit types `units` (n, R), as `BatchedWorld.set_units`; call before
        their reset. Derived constants are recomputed with `mjw.set_const`."""
        ids, units = self._take_units(ids, units)
        write_units(self._fields, self.arena, ids, units, self.sim)
        self._push(*(f for f, _ in UNIT_FIELDS))
        with wp.ScopedDevice(self.device):
            mjw.set_const(self.model, self.data)

    # --------------------------------------------------------------- stepping
    def step(self, commands: np.ndarray | None = None) -> np.ndarray:
        """Advance every world by one control step (`substeps` physics steps).

        Args:
            commands: optional (B, R, 2) wheel commands in [-1, 1], as `BatchedWorld.set_commands`.

        Returns:
            (B,) bool, worlds whose state is not finite or whose constraints overflowed the buffers; the caller
            resets them to spawn poses.

        Raises:
            ValueError: commands of the wrong shape, NaN/inf, or outside [-1, 1]; the state is unchanged.
        """
        with wp.ScopedDevice(self.device):
            if commands is not None:
                ctrl = self.data.ctrl.numpy()
                ctrl[:, self._act] = self._wheel_targets(commands)
                self.data.ctrl.assign(ctrl)
            for _ in range(self.sim.substeps):
                mjw.step(self.model, self.data)
        self._sync()
        faulted = ~np.isfinite(self._qpos).all(axis=1) | ~np.isfinite(self._qvel).all(axis=1)
        return faulted | (self.data.nefc.numpy() > self._njmax)

    # ---------------------------------------------------------------- readout
    def _sensor_values(self) -> np.ndarray:
        return self.data.sensordata.numpy()

    # ------------------------------------------------------------------- rays
    def _cast(self, origins: np.ndarray, vectors: np.ndarray, ids: np.ndarray | None) -> tuple[np.ndarray, np.ndarray]:
        """One batched ray query, rows (n, K, 3) for worlds `ids` (all if None); no body excluded."""
        if ids is not None:  # Warp casts in every world: the others get rays that hit nothing, then are dropped
            full_o = np.zeros((self.num_envs, *origins.shape[1:]))
            full_v = np.zeros_like(full_o)
            full_v[..., 2] = 1e-3
            full_o[ids], full_v[ids] = origins, vectors
            dist, geom = self._cast(full_o, full_v, None)
            return dist[ids], geom[ids]
        B, K = origins.shape[:2]
        with wp.ScopedDevice(self.device):
            dist = wp.empty((B, K), dtype=float)
            geom = wp.empty((B, K), dtype=int)
            normal = wp.empty((B, K), dtype=wp.vec3)
            mjw.rays(self.model, self.data, wp.array(origins.astype(np.float32), dtype=wp.vec3),
                     wp.array(vectors.astype(np.float32), dtype=wp.vec3), self._ray_groups, True,
                     wp.full(K, -1, dtype=int), dist, geom, normal)
            return dist.numpy().astype(np.float64), geom.numpy()

    def ray(self, origins: np.ndarray, vectors: np.ndarray, exclude_body: np.ndarray,
            ids: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
        """Rays against sight-blocking geoms (walls, obstacles, wrecks), as `BatchedWorld.ray`.

        Warp excludes one body per ray for all worlds, and these exclusions differ per world; so a ray that
        hits the body it excludes (its robot's own wrecked chassis, which it starts inside; a living chassis
        is invisible anyway) resumes just past that hit, once, the chassis being convex.
        """
        ids = None if ids is None else check_ids(ids, self.num_envs)
        dist, geom = self._cast(origins, vectors, ids)
        own = (geom >= 0) & (self.mjmodel.geom_bodyid[geom] == exclude_body)
        if not own.any():
            return dist, geom
        skip = np.where(own, dist + RAY_RESUME, 0.0)[..., None]
        more, geom2 = self._cast(origins + skip * vectors, vectors, ids)
        dist = np.where(own, np.where(more >= 0, skip[..., 0] + more, -1.0), dist)
        return dist, np.where(own, geom2, geom)
