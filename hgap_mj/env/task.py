"""Task specs: a flat dataclass per scenario preset, loaded from `tasks/<name>.yaml`.

A task file sets only the keys that differ from the defaults below. Every key can be overridden,
`make_env("arena_5v5", sight_radius=3.0)`, and the Hydra CLI uses the same names (`task.sight_radius=3`).
"""

from __future__ import annotations

import dataclasses
import types
import typing
from pathlib import Path
from typing import Any, Literal

import yaml

from hgap_mj.sim import ArenaModel, ArenaSpec, Obstacle, RobotSpec, SimConfig, build_arena, get_unit

TASKS_DIR = Path(__file__).resolve().parents[2] / "tasks"


@dataclasses.dataclass(frozen=True)
class TaskSpec:
    """Everything that defines a task. Field docs double as the override reference.

    Attributes:
        name: preset name.
        learner_units: unit type of each learner, in agent order.
        opponent_units: unit type of each opponent.
        unit_pool: if non-empty, each episode redraws every unit from this pool (SMACv2-style mixes).
        unit_probs: draw probabilities for unit_pool (uniform if empty).
        arena_width: inner size in metres along x.
        arena_height: inner size in metres along y.
        obstacles: static obstacles as dicts of `hgap_mj.sim.Obstacle` fields.
        formation: "lines" (facing lines), "reflect", "surround", or "random" (reflect or surround per episode).
        spawn_jitter: metres of uniform jitter added to formation spawns.
        timestep: physics step (s).
        substeps: physics steps per control step (control at 1 / (timestep × substeps) Hz).
        episode_limit: control steps before the episode is truncated.
        sight_radius: if set, overrides every unit's sight radius (metres).
        fov_deg: if set, overrides every unit's field of view (degrees).
        lidar_rays: rangefinder rays appended to `own` (0 = no lidar).
        lidar_range: lidar range in metres.
        opponent: "scripted", "random" or "static".
        opponent_difficulty: "easy", "normal" or "hard" (reaction delay and aim noise).
        opponent_full_info: the opponents see every robot regardless of sight.
        reward_kill: bonus per enemy killed, in health points, before normalisation.
        reward_win: bonus for winning, in health points, before normalisation.
        reward_scale: a perfect episode's total team reward.
    """

    name: str = "custom"
    learner_units: tuple[str, ...] = ("trooper",) * 5
    opponent_units: tuple[str, ...] = ("trooper",) * 5
    unit_pool: tuple[str, ...] = ()
    unit_probs: tuple[float, ...] = ()
    arena_width: float = 8.0
    arena_height: float = 6.0
    obstacles: tuple[dict, ...] = ()
    formation: Literal["lines", "reflect", "surround", "random"] = "lines"
    spawn_jitter: float = 0.15
    timestep: float = 0.01
    substeps: int = 5
    episode_limit: int = 400
    sight_radius: float | None = None
    fov_deg: float | None = None
    lidar_rays: int = 0
    lidar_range: float = 3.0
    opponent: Literal["scripted", "random", "static"] = "scripted"
    opponent_difficulty: Literal["easy", "normal", "hard"] = "normal"
    opponent_full_info: bool = False
    reward_kill: float = 10.0
    reward_win: float = 200.0
    reward_scale: float = 20.0

    def __post_init__(self) -> None:
        for u in (*self.learner_units, *self.opponent_units, *self.unit_pool):
            get_unit(u)
        _choice("formation", self.formation, ("lines", "reflect", "surround", "random"))
        _choice("opponent", self.opponent, ("scripted", "random", "static"))
        _choice("opponent_difficulty", self.opponent_difficulty, ("easy", "normal", "hard"))
        if not self.learner_units or not self.opponent_units:
            raise ValueError("a task needs at least one learner and one opponent")
        if self.unit_probs and len(self.unit_probs) != len(self.unit_pool):
            raise ValueError(f"unit_probs has {len(self.unit_probs)} entries for {len(self.unit_pool)} units in unit_pool")
        if self.episode_limit < 1 or self.lidar_rays < 0:
            raise ValueError("episode_limit must be >= 1 and lidar_rays >= 0")

    @property
    def num_agents(self) -> int:
        return len(self.learner_units)

    @property
    def num_opponents(self) -> int:
        return len(self.opponent_units)

    @property
    def sim(self) -> SimConfig:
        return SimConfig(self.timestep, self.substeps)

    def arena_spec(self, poses: Any = None, units: tuple[str, ...] | None = None) -> ArenaSpec:
        """The ArenaSpec of this task's first episode layout (poses (R, 3) default: formation without jitter)."""
        from hgap_mj.env.spawns import formation_poses

        units = units or (*self.learner_units, *self.opponent_units)
        if poses is None:
            poses = formation_poses(self, "surround" if self.formation == "surround" else "lines", None)
        robots = tuple(
            RobotSpec(0 if i < self.num_agents else 1, u, float(p[0]), float(p[1]), float(p[2]))
            for i, (u, p) in enumerate(zip(units, poses))
        )
        obstacles = tuple(Obstacle(**{**o, "size": tuple(o["size"])}) for o in self.obstacles)
        return ArenaSpec(self.arena_width, self.arena_height, robots, obstacles)

    def build_arena(self) -> ArenaModel:
        return build_arena(self.arena_spec(), self.sim)


def _choice(key: str, value: Any, valid: tuple[str, ...]) -> None:
    if value not in valid:
        raise ValueError(f"{key}={value!r} is not valid; choose one of: {', '.join(valid)}")


FIELDS = {f.name: f for f in dataclasses.fields(TaskSpec)}


def list_tasks() -> list[str]:
    """Names of the presets in `tasks/`."""
    return sorted(p.stem for p in TASKS_DIR.glob("*.yaml"))


def _coerce(key: str, value: Any) -> Any:
    """Check an override's type against the field's annotation and convert lists to tuples."""
    hint = typing.get_type_hints(TaskSpec)[key]
    origin, args = typing.get_origin(hint), typing.get_args(hint)
    if origin is tuple:
        if isinstance(value, (str, bytes)) or not hasattr(value, "__iter__"):
            raise ValueError(f"task key {key!r} expects a list, got {value!r}")
        return tuple(dict(v) if isinstance(v, dict) or hasattr(v, "items") else v for v in value)
    if origin is Literal:
        if value not in args:
            raise ValueError(f"task key {key!r} must be one of {', '.join(map(str, args))}, got {value!r}")
        return value
    allowed = args if origin in (typing.Union, types.UnionType) else (hint,)
    if value is None and type(None) in allowed:
        return None
    if float in allowed and isinstance(value, (int, float)) and not isinstance(value, bool):
        return float(value)
    for t in allowed:
        if t is not type(None) and isinstance(value, t) and not (t is int and isinstance(value, bool)):
            return value
    raise ValueError(f"task key {key!r} expects {hint}, got {value!r} ({type(value).__name__})")


def load_task(name: str, **overrides: Any) -> TaskSpec:
    """Load a preset and apply overrides.

    Raises:
        ValueError: unknown task (lists the presets), unknown key (lists the keys), or a badly typed value.
    """
    path = TASKS_DIR / f"{name}.yaml"
    if not path.is_file():
        raise ValueError(f"unknown task {name!r}; available tasks: {', '.join(list_tasks())}")
    values = yaml.safe_load(path.read_text()) or {}
    values.update(overrides)
    unknown = sorted(set(values) - set(FIELDS))
    if unknown:
        raise ValueError(f"unknown task key(s) {unknown}; valid keys: {', '.join(k for k in FIELDS if k != 'name')}")
    values["name"] = name
    return TaskSpec(**{k: _coerce(k, v) for k, v in values.items()})
