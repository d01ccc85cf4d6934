"""An env whose arrays are torch tensors, on the CPU here: what a GPU world gives the env above it."""

from __future__ import annotations

import pytest
import torch

from hgap_mj.arrays import host


class TorchReadouts:
    """A `mujoco.batch` world whose readouts (poses, velocities, contacts, sensors, rays) are torch tensors on
    `dev`, as a GPU backend's are: the env above it then keeps every array of its own on that device."""

    def __init__(self, world, dev: str):
        self._world, self._dev = world, dev

    def __getattr__(self, name):
        return getattr(self._world, name)

    def _t(self, x):
        return torch.as_tensor(x, device=self._dev)

    def robot_poses(self):
        return self._t(self._world.robot_poses())

    def robot_velocities(self):
        return self._t(self._world.robot_velocities())

    def robot_contacts(self):
        return self._t(self._world.robot_contacts())

    @property
    def disabled_xp(self):
        return self._t(self._world.disabled)

    def line_of_sight(self, observers, targets, ids=None):
        return self._t(self._world.line_of_sight(host(observers), host(targets), ids))

    def line_of_sight_to_points(self, observers, points, ids=None):
        return self._t(self._world.line_of_sight_to_points(observers, points.cpu().numpy(), ids))

    def ray_from_robots(self, robots, vectors, ids=None):
        return self._t(self._world.ray_from_robots(host(robots), vectors.cpu().numpy(), ids))

    def step(self, commands=None):
        assert isinstance(commands, torch.Tensor) and commands.device.type == self._dev  # nothing left the device
        return self._t(self._world.step(commands.cpu().numpy()))


def use_torch_readouts(monkeypatch: pytest.MonkeyPatch, dev: str) -> None:
    """Every VecEnv made after this gets a `TorchReadouts` world on `dev`, so all its arrays are tensors there."""
    import hgap_mj.env.vec_env as vec_env

    world_of = vec_env.make_world
    monkeypatch.setattr(vec_env, "make_world", lambda *a, **k: TorchReadouts(world_of(*a, **k), dev))
