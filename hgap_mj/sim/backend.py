"""The world interface that `VecEnv` uses: what a physics backend must provide.

Two backends implement it: `BatchedWorld` (`mujoco.batch`, threads on the CPU, the default) and `WarpWorld`
(MuJoCo Warp, on a GPU or the CPU; the `warp` extra). Everything is batched over
B arenas and R robots; a backend owns its model, state and ray casting, and the env above it only sees robots
(poses, velocities, sensors, wrecks) and lines of sight. Readouts, rays and fault flags are numpy arrays from
`BatchedWorld` and torch tensors on the Warp device from `WarpWorld`; ids, wrecks, unit types and reset poses
are numpy on the host for both.
"""

from __future__ import annotations

from typing import Any, Protocol

import numpy as np

from hgap_mj.sim.builder import ArenaModel
from hgap_mj.sim.spec import SimConfig


class World(Protocol):
    """B arenas of one arena model.

    Attributes:
        num_envs: B; num_robots: R.
        team: (R,) team index of each robot (learners are team 0).
        units: (B, R) unit-type index of each robot (into `hgap_mj.sim.UNIT_NAMES`).
        disabled: (B, R) bool, wrecks.
        disabled_xp: `disabled` where the state is (the same array on the host; a tensor on a device), kept up to date.
        sim: physics timing.
    """

    num_envs: int
    num_robots: int
    units: np.ndarray
    disabled: np.ndarray
    disabled_xp: Any
    sim: SimConfig

    @property
    def team(self) -> np.ndarray: ...

    def reset(self, ids: np.ndarray | None = None, poses: np.ndarray | None = None) -> None:
        """Arenas `ids` (all if None) at rest at poses (n, R, 3), every robot alive."""

    def disable(self, mask: np.ndarray) -> None:
        """Turn robots (B, R) bool into wrecks: braked, opaque to sight."""

    def set_units(self, ids: np.ndarray, units: np.ndarray) -> None:
        """Give robots of arenas `ids` the unit types `units` (n, R); call before their reset."""

    def step(self, commands: np.ndarray | None = None) -> np.ndarray:
        """One control step with wheel commands (B, R, 2) in [-1, 1]; returns (B,) bool physics faults."""

    def robot_poses(self) -> np.ndarray:
        """(B, R, 3) x, y, yaw."""

    def robot_velocities(self) -> np.ndarray:
        """(B, R, 3) world-frame vx, vy and yaw rate."""

    def robot_contacts(self) -> np.ndarray:
        """(B, R) int contact points between each robot's chassis and other robots."""

    def sensor_positions(self) -> np.ndarray:
        """(B, R, 3) each robot's sight origin."""

    def ray_from_robots(self, robots: np.ndarray, vectors: np.ndarray,
                        ids: np.ndarray | None = None) -> np.ndarray:
        """Rays (n, K) from the sensors of robots `robots` (n, K) along `vectors` (n, K, 3), each ignoring its
        own robot; returns the distance to the first sight-blocking hit in units of |vector|, -1 for a miss."""

    def line_of_sight(self, observers: np.ndarray, targets: np.ndarray, ids: np.ndarray | None = None) -> np.ndarray:
        """(n, K) bool: nothing opaque between the sensors of robots observers[k] and targets[k]."""

    def line_of_sight_to_points(self, observers: np.ndarray, points: np.ndarray,
                                ids: np.ndarray | None = None) -> np.ndarray:
        """(n, K) bool: nothing opaque between robots' sensors and world points (n, K, 3)."""

    def get_state(self) -> dict[str, np.ndarray]:
        """Everything that determines the future of every arena."""

    def set_state(self, state: dict[str, np.ndarray]) -> None:
        """Restore a `get_state()`: the next steps are bit-identical."""

    def synchronize(self) -> None:
        """Wait for the work queued on the world's device (timing: a GPU world's calls return before it is done)."""


BACKENDS = ("batch", "warp")
"""`batch`: `mujoco.batch` on CPU threads (`BatchedWorld`); `warp`: MuJoCo Warp on a Warp device (`WarpWorld`)."""


def make_world(arena: ArenaModel, num_envs: int, sim: SimConfig, nthread: int = 0, backend: str = "batch",
               device: str = "cpu") -> World:
    """The world of B = num_envs copies of `arena`.

    Args:
        backend: "batch" (`mujoco.batch` on `nthread` threads, 0 = all cores) or "warp" (MuJoCo Warp on
            `device`: "cpu", "cuda" or "cuda:<index>").

    Raises:
        ValueError: an unknown backend, or a device the batch backend cannot use.
    """
    if backend == "batch":
        if device != "cpu":
            raise ValueError(f"the batch backend steps on CPU threads; got device {device!r}: use device 'cpu', "
                             "or backend 'warp' for a GPU")
        from hgap_mj.sim.world import BatchedWorld

        return BatchedWorld(arena, num_envs, sim, nthread)
    if backend == "warp":
        from hgap_mj.sim.warp_world import WarpWorld

        return WarpWorld(arena, num_envs, sim, device)
    raise ValueError(f"unknown physics backend {backend!r}; choose one of: {', '.join(BACKENDS)}")
