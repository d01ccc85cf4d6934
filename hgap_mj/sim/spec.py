"""Arena specifications: what to build, validated before anything compiles."""

from __future__ import annotations

import dataclasses
import math
import re
from typing import Literal

from hgap_mj.sim.units import get_unit



@dataclasses.dataclass(frozen=True)
class Obstacle:
    """A static obstacle that blocks movement and sight.

    Attributes:
        kind: "box" or "cylinder".
        x, y: centre in metres.
        size: box half-extents (sx, sy) or cylinder (radius,).
        height: metres.
        yaw: box rotation in radians.
    """

    kind: Literal["box", "cylinder"]
    x: float
    y: float
    size: tuple[float, ...]
    height: float = 0.4
    yaw: float = 0.0

    def __post_init__(self) -> None:
        expected = {"box": 2, "cylinder": 1}
        if self.kind not in expected:
            raise ValueError(f"obstacle kind must be 'box' or 'cylinder', got {self.kind!r}")
        if len(self.size) != expected[self.kind] or min(self.size) <= 0:
            raise ValueError(
                f"{self.kind} obstacle size must be {expected[self.kind]} positive numbers, got {self.size}"
            )

    def clearance(self, x: float, y: float) -> float:
        """Distance from (x, y) to the obstacle's outline (negative inside)."""
        dx, dy = x - self.x, y - self.y
        if self.kind == "cylinder":
            return math.hypot(dx, dy) - self.size[0]
        c, s = math.cos(self.yaw), math.sin(self.yaw)
        lx, ly = abs(c * dx + s * dy) - self.size[0], abs(-s * dx + c * dy) - self.size[1]
        outside = math.hypot(max(lx, 0.0), max(ly, 0.0))
        return outside + min(max(lx, ly), 0.0)


@dataclasses.dataclass(frozen=True)
class RobotSpec:
    """One robot: team index, unit type and spawn pose (metres, radians)."""

    team: int
    unit: str
    x: float
    y: float
    yaw: float = 0.0


@dataclasses.dataclass(frozen=True)
class ArenaSpec:
    """A rectangular walled arena.

    Attributes:
        width, height: inner size in metres (x and y); the centre is the origin.
        robots: every robot, in the order the world indexes them.
        obstacles: static obstacles.
        walls: surround the arena with walls.
        robot_contacts: add contact sensors that count each chassis' contacts with other robots
            (``BatchedWorld.robot_contacts``); off by default, as they cost a little every physics step.
    """

    width: float
    height: float
    robots: tuple[RobotSpec, ...]
    obstacles: tuple[Obstacle, ...] = ()
    walls: bool = True
    robot_contacts: bool = False

    def validate(self) -> None:
        """Check unit names and that every spawn is inside the arena and collision-free.

        Raises:
            ValueError: naming the offending robot(s) and the problem.
        """
        if self.width <= 0 or self.height <= 0:
            raise ValueError(f"arena size must be positive, got {self.width} x {self.height}")
        if not self.robots:
            raise ValueError("an arena needs at least one robot")
        radii = [get_unit(r.unit).chassis_radius for r in self.robots]
        for i, (r, rad) in enumerate(zip(self.robots, radii)):
            if abs(r.x) + rad > self.width / 2 or abs(r.y) + rad > self.height / 2:
                raise ValueError(
                    f"robot {i} ({r.unit}) spawns at ({r.x:.2f}, {r.y:.2f}), outside the "
                    f"{self.width} x {self.height} m arena (chassis radius {rad} m)"
                )
            for k, o in enumerate(self.obstacles):
                if o.clearance(r.x, r.y) < rad:
                    raise ValueError(f"robot {i} ({r.unit}) spawns inside obstacle {k} ({o.kind} at {o.x}, {o.y})")
        for i in range(len(self.robots)):
            for j in range(i + 1, len(self.robots)):
                a, b = self.robots[i], self.robots[j]
                gap = math.hypot(a.x - b.x, a.y - b.y) - radii[i] - radii[j]
                if gap < 0:
                    raise ValueError(
                        f"robots {i} and {j} spawn inside each other at ({a.x:.2f}, {a.y:.2f}) and "
                        f"({b.x:.2f}, {b.y:.2f}): overlap {-gap:.3f} m"
                    )


@dataclasses.dataclass(frozen=True)
class SimConfig:
    """Physics timing.

    Attributes:
        timestep: physics step in seconds.
        substeps: physics steps per control step; control period = timestep × substeps.
    """

    timestep: float = 0.01
    substeps: int = 5

    @property
    def control_dt(self) -> float:
        return self.timestep * self.substeps

    def __post_init__(self) -> None:
        if self.timestep <= 0 or self.substeps < 1:
            raise ValueError(f"need timestep > 0 and substeps >= 1, got {self.timestep}, {self.substeps}")


@dataclasses.dataclass(frozen=True)
class BackendConfig:
    """Which physics engine steps the arenas (``task.sim.backend=warp task.sim.device=cuda``).

    Attributes:
        backend: "batch" (`mujoco.batch` on CPU threads, the default) or "warp" (MuJoCo Warp, the `warp` extra).
        device: where the warp backend runs: "cpu", "cuda" or "cuda:<index>" (the batch backend: "cpu" only).
    """

    backend: Literal["batch", "warp"] = "batch"
    device: str = "cpu"

    def __post_init__(self) -> None:
        if self.backend not in ("batch", "warp"):
            raise ValueError(f"task key 'sim.backend' must be 'batch' or 'warp', got {self.backend!r}")
        if not isinstance(self.device, str) or not (self.device == "cpu" or re.fullmatch(r"cuda(:\d+)?", self.device)):
            raise ValueError(f"task key 'sim.device' must be 'cpu', 'cuda' or 'cuda:<index>', got {self.device!r}")
        if self.backend == "batch" and self.device != "cpu":
            raise ValueError(f"task.sim.device={self.device!r} needs task.sim.backend=warp: the batch backend steps "
                             "on CPU threads")
