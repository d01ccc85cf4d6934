"""The physics backends and the factory that picks one; `World` (`hgap_mj.sim.interface`) is what each provides."""

from __future__ import annotations

from hgap_mj.sim.builder import ArenaModel
from hgap_mj.sim.interface import World
from hgap_mj.sim.spec import SimConfig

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
