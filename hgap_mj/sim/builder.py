"""Compose an arena MJCF from an ArenaSpec with dm_control.mjcf, and compile it once.

Robots are attached under name prefixes `r0/`, `r1/`, ...; the builder adds each
robot's free joint on its attachment frame (dm_control's convention) and applies
the unit type's physical parameters to that robot's copy of the MJCF.
"""

from __future__ import annotations

import dataclasses
import importlib.resources
import math
from pathlib import Path

import mujoco
import numpy as np
from dm_control import mjcf

from hgap_mj.sim.spec import ArenaSpec, SimConfig
from hgap_mj.sim.units import WHEEL_RADIUS, UnitType, get_unit


def data_dir(name: str) -> Path:
    """A data folder shipped with hgap_mj: `assets` (MJCF) or `tasks` (presets).

    A wheel holds it inside the package (pyproject.toml maps the repository's top-level folder there); an
    editable install or a bare checkout (PYTHONPATH, mutmut's copy) finds it at the top level, beside hgap_mj/.
    """
    packaged = Path(str(importlib.resources.files("hgap_mj") / name))
    return packaged if packaged.is_dir() else Path(__file__).resolve().parents[2] / name


ASSETS = data_dir("assets")
WALL_HEIGHT = 0.4
SPAWN_CLEARANCE = 0.001  # metres above resting height, so spawns start out of contact


@dataclasses.dataclass(frozen=True)
class ArenaModel:
    """A compiled arena and the indices the world needs, all shaped (R,) or (R, 2).

    Attributes:
        model: the compiled MjModel.
        spec: the spec it was built from.
        units: unit type of each robot.
        team: team index of each robot.
        qpos_adr, qvel_adr: address of each robot's free joint in qpos / qvel.
        chassis_body: body id of each chassis (the ray-exclusion and hit body).
        chassis_geom: geom id of each chassis.
        sensor_site: site id of each robot's sight origin.
        actuators: (R, 2) left and right wheel actuator ids.
        wheel_dofs: (R, 2) wheel joint dof ids.
        wheel_geoms: (R, 2) wheel geom ids.
        caster_geoms: (R, 2) front and back caster geom ids.
        wheel_bodies: (R, 2) wheel body ids.
        contact_sensors: (R, 2) sensordata addresses of each chassis' contact counts, all contacts and those
            with the world's geoms (walls, obstacles), when the spec asks for robot_contacts; else None.
    """

    model: mujoco.MjModel
    spec: ArenaSpec
    units: tuple[UnitType, ...]
    team: np.ndarray
    qpos_adr: np.ndarray
    qvel_adr: np.ndarray
    chassis_body: np.ndarray
    chassis_geom: np.ndarray
    sensor_site: np.ndarray
    actuators: np.ndarray
    wheel_dofs: np.ndarray
    wheel_geoms: np.ndarray
    caster_geoms: np.ndarray
    wheel_bodies: np.ndarray
    contact_sensors: np.ndarray | None = None

    @property
    def num_robots(self) -> int:
        return len(self.units)


def _robot(unit: UnitType, prefix: str) -> mjcf.RootElement:
    """A fresh copy of the robot MJCF with the unit's physical parameters applied."""
    robot = mjcf.from_path(str(ASSETS / "robot.xml"))
    robot.model = prefix
    r = unit.chassis_radius
    chassis = robot.find("geom", "chassis")
    chassis.size = [r, 0.04]
    chassis.mass = unit.chassis_mass
    # wheels and casters stay inside the chassis circle
    track = r - WHEEL_RADIUS - 0.005
    robot.find("body", "wheel_left").pos = [0, track, 0]
    robot.find("body", "wheel_right").pos = [0, -track, 0]
    robot.find("geom", "caster_front").pos = [r - 0.04, 0, -(WHEEL_RADIUS - 0.02)]
    robot.find("geom", "caster_back").pos = [-(r - 0.04), 0, -(WHEEL_RADIUS - 0.02)]
    for side in ("wheel_left", "wheel_right"):
        act = robot.find("actuator", side)
        act.ctrlrange = [-unit.top_wheel_speed, unit.top_wheel_speed]
        act.forcerange = [-unit.wheel_torque, unit.wheel_torque]
    return robot


def build_mjcf(spec: ArenaSpec, sim: SimConfig) -> mjcf.RootElement:
    """Compose the arena MJCF tree (not compiled)."""
    spec.validate()
    arena = mjcf.from_path(str(ASSETS / "arena.xml"))
    arena.option.timestep = sim.timestep
    hw, hh = spec.width / 2, spec.height / 2
    arena.find("geom", "floor").size = [hw + 1.0, hh + 1.0, 0.1]
    if spec.walls:
        # Walls are inward-facing planes: plane-cylinder contact is analytic, whereas a long box's
        # bounding sphere overlaps every robot and sends each chassis-wall pair to the convex solver.
        for name, pos, normal, half in (
            ("wall_n", [0, hh, WALL_HEIGHT / 2], [0, -1, 0], hw),
            ("wall_s", [0, -hh, WALL_HEIGHT / 2], [0, 1, 0], hw),
            ("wall_e", [hw, 0, WALL_HEIGHT / 2], [-1, 0, 0], hh),
            ("wall_w", [-hw, 0, WALL_HEIGHT / 2], [1, 0, 0], hh),
        ):
            arena.worldbody.add(
                "geom", name=name, dclass="wall", pos=pos, zaxis=normal, size=[WALL_HEIGHT / 2, half, 0.1]
            )
    for k, o in enumerate(spec.obstacles):
        pos = [o.x, o.y, o.height / 2]
        if o.kind == "box":
            arena.worldbody.add(
                "geom", name=f"obstacle_{k}", dclass="obstacle", type="box", pos=pos,
                size=[*o.size, o.height / 2], euler=[0, 0, o.yaw],
            )
        else:
            arena.worldbody.add(
                "geom", name=f"obstacle_{k}", dclass="obstacle", type="cylinder", pos=pos,
                size=[o.size[0], o.height / 2],
            )
    for i, r in enumerate(spec.robots):
        frame = arena.attach(_robot(get_unit(r.unit), f"r{i}"))
        frame.pos = [r.x, r.y, WHEEL_RADIUS + SPAWN_CLEARANCE]
        frame.quat = [math.cos(r.yaw / 2), 0, 0, math.sin(r.yaw / 2)]
        frame.add("freejoint")
    if spec.robot_contacts:
        # Robot-robot contact is chassis-chassis only (robot.xml), so a chassis' contacts with other robots are
        # all its contacts minus those with world geoms. Two sensors per robot keep the cost linear in R, where a
        # sensor per pair would scan the contact list R(R-1)/2 times per physics step.
        for i in range(len(spec.robots)):
            chassis = arena.find("geom", f"r{i}/chassis")
            arena.sensor.add("contact", name=f"contacts_{i}", geom1=chassis, data="found", num=1)
            arena.sensor.add("contact", name=f"contacts_static_{i}", geom1=chassis, body2="world", data="found", num=1)
    # contact buffers scale with the number of robots (dm_control soccer does the same)
    arena.size.nconmax = 16 * len(spec.robots) + 64
    return arena


def build_arena(spec: ArenaSpec, sim: SimConfig | None = None) -> ArenaModel:
    """Build and compile an arena.

    Args:
        spec: the arena to build; validated first.
        sim: physics timing (default SimConfig()).

    Returns:
        The compiled model and its robot indices.

    Raises:
        ValueError: the spec is invalid (message names the problem).
    """
    sim = sim or SimConfig()
    root = build_mjcf(spec, sim)
    model = mujoco.MjModel.from_xml_string(root.to_xml_string(), assets=root.get_assets())
    R = len(spec.robots)

    def ids(kind: mujoco.mjtObj, names: list[str]) -> np.ndarray:
        return np.array([mujoco.mj_name2id(model, kind, n) for n in names], dtype=np.int32)

    def pairs(kind: mujoco.mjtObj, name: str, sides: tuple[str, str]) -> np.ndarray:
        return np.stack([ids(kind, [f"r{i}/{name}_{s}" for i in range(R)]) for s in sides], axis=1)

    body = ids(mujoco.mjtObj.mjOBJ_BODY, [f"r{i}/chassis" for i in range(R)])
    frame_body = model.body_parentid[body]
    joint = model.body_jntadr[frame_body]
    lr = ("left", "right")
    wheel_joints = pairs(mujoco.mjtObj.mjOBJ_JOINT, "wheel", lr)
    return ArenaModel(
        model=model,
        spec=spec,
        units=tuple(get_unit(r.unit) for r in spec.robots),
        team=np.array([r.team for r in spec.robots], dtype=np.int32),
        qpos_adr=model.jnt_qposadr[joint].astype(np.int32),
        qvel_adr=model.jnt_dofadr[joint].astype(np.int32),
        chassis_body=body,
        chassis_geom=ids(mujoco.mjtObj.mjOBJ_GEOM, [f"r{i}/chassis" for i in range(R)]),
        sensor_site=ids(mujoco.mjtObj.mjOBJ_SITE, [f"r{i}/sensor" for i in range(R)]),
        actuators=pairs(mujoco.mjtObj.mjOBJ_ACTUATOR, "wheel", lr),
        wheel_dofs=model.jnt_dofadr[wheel_joints].astype(np.int32),
        wheel_geoms=pairs(mujoco.mjtObj.mjOBJ_GEOM, "wheel", lr),
        caster_geoms=pairs(mujoco.mjtObj.mjOBJ_GEOM, "caster", ("front", "back")),
        wheel_bodies=pairs(mujoco.mjtObj.mjOBJ_BODY, "wheel", lr),
        contact_sensors=model.sensor_adr[np.stack([ids(mujoco.mjtObj.mjOBJ_SENSOR, [f"{k}_{i}" for i in range(R)])
                                                   for k in ("contacts", "contacts_static")], axis=1)]
        if spec.robot_contacts else None,
    )
