"""Physics layer: arena composition (dm_control.mjcf) and the batched MuJoCo worlds (`mujoco.batch`, MuJoCo Warp)."""

from hgap_mj.sim.backend import make_world
from hgap_mj.sim.interface import World
from hgap_mj.sim.builder import ArenaModel, build_arena
from hgap_mj.sim.spec import ArenaSpec, BackendConfig, Obstacle, RobotSpec, SimConfig
from hgap_mj.sim.units import SIGHT_HEIGHT, UNIT_NAMES, UNIT_TYPES, UnitType, get_unit
from hgap_mj.sim.world import BatchedWorld

__all__ = [
    "ArenaModel", "ArenaSpec", "BackendConfig", "BatchedWorld", "Obstacle", "RobotSpec", "SIGHT_HEIGHT", "SimConfig",
    "UNIT_NAMES", "UNIT_TYPES", "UnitType", "World", "build_arena", "get_unit", "make_world",
]
