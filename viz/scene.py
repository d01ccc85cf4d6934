"""What a recording needs to know about the env besides the episodes: arena geometry, teams, slots, names, colours."""

from __future__ import annotations

import dataclasses
from typing import Any

import numpy as np

from hgap_mj.sim import get_unit
from hgap_mj.sim.builder import WALL_HEIGHT
from hgap_mj.sim.spec import Obstacle

TEAM_COLORS = np.array([[66, 133, 244, 255], [234, 67, 53, 255]], dtype=np.uint8)
"""Learners blue, opponents red."""
WRECK_COLOR = np.array([105, 105, 105, 255], dtype=np.uint8)
HEAL_COLOR = np.array([52, 168, 83, 255], dtype=np.uint8)
SHOT_COLORS = np.array([[0, 188, 255, 255], [255, 152, 0, 255]], dtype=np.uint8)
"""Shot arrows of learners (cyan) and opponents (orange)."""
KILL_COLOR = np.array([250, 220, 40, 255], dtype=np.uint8)
FLOOR_COLOR = np.array([205, 205, 200, 255], dtype=np.uint8)
WALL_COLOR = np.array([140, 140, 153, 255], dtype=np.uint8)
OBSTACLE_COLOR = np.array([115, 102, 89, 255], dtype=np.uint8)
LANDMARK_COLORS = np.array([[251, 188, 5, 255], [52, 168, 83, 255]], dtype=np.uint8)
"""Landmarks (spread tasks): amber, green while a robot covers them."""

CHASSIS_Z = 0.03
"""Chassis geom centre above the chassis body origin (assets/robot.xml)."""
CHASSIS_HALF_HEIGHT = 0.04
SENSOR_Z = 0.03
"""Sight origin above the body origin (SENSOR_HEIGHT in hgap_mj.sim.units)."""
WALL_THICKNESS = 0.05


@dataclasses.dataclass(frozen=True)
class SceneInfo:
    """Everything about the env a recording needs that does not change within a task.

    Attributes:
        task: task name.
        width, height: arena inner size (m).
        obstacles: the arena's obstacles.
        team: ``(R,)`` team of each robot (0 learners).
        slots: ``(R, M)`` robot index of each entity slot of each robot.
        num_agents: N.
        control_dt: seconds per env step.
        opponent_full_info: the opponents see every robot (their FOV wedges are not drawn).
        num_landmarks: L, landmark entity rows after the robots' (spread tasks).
        cover_radius: a landmark is covered by a robot within this distance (spread's ``rules.radius``).
        names: ``(R,)`` short robot names, ``L0..`` learners and ``O0..`` opponents.

    Nodes are what a learner's attention runs over: robots ``0..R-1``, then landmarks ``R..R+L-1``.
    """

    task: str
    width: float
    height: float
    obstacles: tuple[Obstacle, ...]
    team: np.ndarray
    slots: np.ndarray
    num_agents: int
    control_dt: float
    opponent_full_info: bool = False
    num_landmarks: int = 0
    cover_radius: float = 0.0

    @classmethod
    def from_env(cls, env: Any) -> SceneInfo:
        spec = env.task.arena_spec()
        return cls(task=env.task.name, width=float(spec.width), height=float(spec.height), obstacles=tuple(spec.obstacles),
                   team=np.asarray(env.team).copy(), slots=np.asarray(env.slots).copy(), num_agents=int(env.num_agents),
                   control_dt=float(env.task.physics.control_dt), opponent_full_info=bool(env.task.opponent_full_info),
                   num_landmarks=int(env.scenario.num_landmarks), cover_radius=float(getattr(env.task.rules, "radius", 0.0)))

    @property
    def num_robots(self) -> int:
        return int(len(self.team))

    @property
    def names(self) -> list[str]:
        N = self.num_agents
        return [f"L{i}" if i < N else f"O{i - N}" for i in range(self.num_robots)]

    @property
    def node_names(self) -> list[str]:
        """``(R+L,)`` the robots' names, then ``LM0..`` for the landmarks."""
        return self.names + [f"LM{k}" for k in range(self.num_landmarks)]

    @property
    def entity_nodes(self) -> np.ndarray:
        """``(R, M)`` the node each robot's entity row is: ``slots``, then the landmarks ``R..R+L-1``."""
        landmarks = np.broadcast_to(self.num_robots + np.arange(self.num_landmarks), (self.num_robots, self.num_landmarks))
        return np.concatenate([self.slots, landmarks], axis=1)

    def node_robots(self, learner: int) -> np.ndarray:
        """``(M+1,)`` node of each attention node of ``learner`` (node 0 is the learner; landmarks are ``R + l``)."""
        return np.concatenate([[learner], self.entity_nodes[learner]])


def chassis_radius(unit: str) -> float:
    return float(get_unit(unit).chassis_radius)


def wall_boxes(width: float, height: float) -> tuple[np.ndarray, np.ndarray]:
    """Centres and half sizes of four wall boxes just outside the arena's inner rectangle."""
    hw, hh, t = width / 2, height / 2, WALL_THICKNESS / 2
    z = WALL_HEIGHT / 2
    centers = np.array([[0, hh + t, z], [0, -hh - t, z], [hw + t, 0, z], [-hw - t, 0, z]])
    halves = np.array([[hw + 2 * t, t, z], [hw + 2 * t, t, z], [t, hh, z], [t, hh, z]])
    return centers, halves


def wedge(radius: float, fov: float, z: float, n: int = 24) -> np.ndarray:
    """``(P, 3)`` closed outline of a field-of-view wedge in the body frame (x forward)."""
    if fov >= 2 * np.pi - 1e-6:
        return circle(radius, z, 48)
    ang = np.linspace(-fov / 2, fov / 2, n)
    arc = np.stack([radius * np.cos(ang), radius * np.sin(ang), np.full(n, z)], axis=1)
    o = np.array([[0.0, 0.0, z]])
    return np.concatenate([o, arc, o])


def circle(radius: float, z: float, n: int = 48) -> np.ndarray:
    ang = np.linspace(0, 2 * np.pi, n + 1)
    return np.stack([radius * np.cos(ang), radius * np.sin(ang), np.full(n + 1, z)], axis=1)


# viridis, 9 anchors; interpolated for attention weights in [0, 1]
_VIRIDIS = np.array([
    [68, 1, 84], [71, 44, 122], [59, 81, 139], [44, 113, 142], [33, 144, 141],
    [39, 173, 129], [92, 200, 99], [170, 220, 50], [253, 231, 37],
], dtype=np.float64)


def colormap(w: np.ndarray, alpha: int = 255) -> np.ndarray:
    """``(n, 4)`` uint8 viridis colours of weights ``w`` in [0, 1]."""
    x = np.clip(np.nan_to_num(np.asarray(w, dtype=np.float64)), 0.0, 1.0) * (len(_VIRIDIS) - 1)
    lo = np.floor(x).astype(int).clip(0, len(_VIRIDIS) - 2)
    f = (x - lo)[:, None]
    rgb = _VIRIDIS[lo] * (1 - f) + _VIRIDIS[lo + 1] * f
    return np.concatenate([rgb, np.full((len(rgb), 1), alpha)], axis=1).round().astype(np.uint8)
