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

State lives on the device in float32. The readouts are torch tensors on that device (`wp.to_torch` of the
state, widened to float64 there, so the env's maths is the CPU backend's), and so are the rays' inputs and
outputs (`wp.from_torch`), the wheel commands (written into a torch view of `ctrl`) and the fault flags: the env
above computes on the device and nothing crosses to the host in a step but the checks' single flags. Resets,
wrecks and unit types are written from the host, as the env's random draws are.

Needs the `warp` extra: ``pip install -e ".[warp]"``.
"""

from __future__ import annotations

import array_api_compat.torch as torch_xp
import mujoco
import numpy as np
import torch

from hgap_mj.sim.builder import ArenaModel
from hgap_mj.sim.spec import SimConfig
from hgap_mj.sim.interface import LIVE_GROUP, SIGHT_GROUP, UNIT_FIELDS, WRECK_BRAKE, World, check_ids, write_units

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


class WarpWorld(World):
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
        self.xp, self._device = torch_xp, wp.device_to_torch(self.device)
        self._geom_body, self._chassis_body = self._put(self.mjmodel.geom_bodyid), self._put(arena.chassis_body)
        self._ctrl = wp.to_torch(self.data.ctrl)  # a view: writing it sets the device's controls
        self.reset()

    # ------------------------------------------------------------------ helpers
    def _put(self, x: np.ndarray) -> torch.Tensor:
        if isinstance(x, np.ndarray) and not x.flags.writeable:  # a broadcast view: torch wants its own memory
            x = x.copy()
        return torch.as_tensor(x, device=self._device)

    def _sync(self) -> None:
        """Refresh the float64 readouts of the state after the device changed it (on the device)."""
        self._qpos = wp.to_torch(self.data.qpos).to(torch.float64)
        self._qvel = wp.to_torch(self.data.qvel).to(torch.float64)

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

    def _apply_wrecks(self, ids: np.ndarray, disabled: np.ndarray) -> None:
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
    def step(self, commands: np.ndarray | torch.Tensor | None = None) -> torch.Tensor:
        """Advance every world by one control step (`substeps` physics steps).

        Args:
            commands: optional (B, R, 2) wheel commands in [-1, 1], as `BatchedWorld.set_commands` (an array or
                a tensor on any device).

        Returns:
            (B,) bool tensor on the device: worlds whose state is not finite or whose constraints overflowed the
            buffers; the caller resets them to spawn poses.

        Raises:
            ValueError: commands of the wrong shape, NaN/inf, or outside [-1, 1]; the state is unchanged.
        """
        if commands is not None:
            self._ctrl[:, self._act] = self._wheel_targets(commands).to(self._ctrl.dtype)
        with wp.ScopedDevice(self.device):
            for _ in range(self.sim.substeps):
                mjw.step(self.model, self.data)
        self._sync()
        finite = torch.isfinite(self._qpos).all(dim=1) & torch.isfinite(self._qvel).all(dim=1)
        return ~finite | (wp.to_torch(self.data.nefc) > self._njmax)

    def synchronize(self) -> None:
        wp.synchronize_device(self.device)

    # ---------------------------------------------------------------- readout
    def _sensor_values(self) -> torch.Tensor:
        return wp.to_torch(self.data.sensordata)

    # ------------------------------------------------------------------- rays
    def _cast(self, origins: torch.Tensor, vectors: torch.Tensor,
              ids: np.ndarray | None) -> tuple[torch.Tensor, torch.Tensor]:
        """One batched ray query, rows (n, K, 3) for worlds `ids` (all if None); no body excluded."""
        if ids is not None:  # Warp casts in every world: the others get rays that hit nothing, then are dropped
            full_o = origins.new_zeros((self.num_envs, *origins.shape[1:]))
            full_v = torch.zeros_like(full_o)
            full_v[..., 2] = 1e-3
            full_o[ids], full_v[ids] = origins, vectors
            dist, geom = self._cast(full_o, full_v, None)
            return dist[ids], geom[ids]
        B, K = origins.shape[:2]
        with wp.ScopedDevice(self.device):
            dist = wp.empty((B, K), dtype=float)
            geom = wp.empty((B, K), dtype=int)
            normal = wp.empty((B, K), dtype=wp.vec3)
            mjw.rays(self.model, self.data, wp.from_torch(origins.to(torch.float32).contiguous(), dtype=wp.vec3),
                     wp.from_torch(vectors.to(torch.float32).contiguous(), dtype=wp.vec3), self._ray_groups, True,
                     wp.full(K, -1, dtype=int), dist, geom, normal)
            return wp.to_torch(dist).to(torch.float64), wp.to_torch(geom).to(torch.int64)

    def ray(self, origins: torch.Tensor, vectors: torch.Tensor, exclude_body: np.ndarray,
            ids: np.ndarray | None = None, static: bool = True) -> tuple[torch.Tensor, torch.Tensor]:
        """Rays against sight-blocking geoms (walls, obstacles, wrecks), as `BatchedWorld.ray`; the static geoms are
        always cast against (`static` only allows skipping them).

        Warp excludes one body per ray for all worlds, and these exclusions differ per world; so a ray that
        hits the body it excludes (its robot's own wrecked chassis, which it starts inside; a living chassis
        is invisible anyway) resumes just past that hit, once, the chassis being convex.
        """
        ids = None if ids is None else check_ids(ids, self.num_envs)
        origins, vectors = self._put(origins), self._put(vectors)
        dist, geom = self._cast(origins, vectors, ids)
        own = (geom >= 0) & (self._geom_body[geom.clamp(min=0)] == self._put(exclude_body))
        if not own.any():
            return dist, geom
        skip = torch.where(own, dist + RAY_RESUME, 0.0)[..., None]
        more, geom2 = self._cast(origins + skip * vectors, vectors, ids)
        dist = torch.where(own, torch.where(more >= 0, skip[..., 0] + more, -1.0), dist)
        return dist, torch.where(own, geom2, geom)
