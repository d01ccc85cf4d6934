"""Task specs: a flat dataclass per scenario preset, loaded from `tasks/<name>.yaml`.

A task file sets only the keys that differ from the defaults below. Every key can be overridden,
`make_env("arena_5v5", sight_radius=3.0)`, and the Hydra CLI uses the same names (`task.sight_radius=3`).
"""

from __future__ import annotations

import dataclasses
import math
import numbers
import types
import typing
from collections.abc import Callable, Mapping
from typing import Any, Literal

import yaml

from hgap_mj.sim import (UNIT_NAMES, ArenaModel, ArenaSpec, BackendConfig, Obstacle, RobotSpec, SimConfig, build_arena,
                         get_unit)
from hgap_mj.sim.builder import data_dir

TASKS_DIR = data_dir("tasks")

# numpy's Generator.choice refuses probabilities whose sum is further than sqrt(float64 eps) from 1
PROB_SUM_TOLERANCE = 1e-8
_OBSTACLE_KEYS = tuple(f.name for f in dataclasses.fields(Obstacle))
_OBSTACLE_DEFAULTS = {f.name: f.default for f in dataclasses.fields(Obstacle) if f.default is not dataclasses.MISSING}
# float fields: (condition on a finite value, the allowed range for messages); None is allowed for _OPTIONAL
_RANGES: dict[str, tuple[Callable[[float], bool], str]] = {
    "arena_width": (lambda v: v > 0, "a finite number > 0 (metres)"),
    "arena_height": (lambda v: v > 0, "a finite number > 0 (metres)"),
    "spawn_jitter": (lambda v: v >= 0, "a finite number >= 0 (metres)"),
    "timestep": (lambda v: v > 0, "a finite number > 0 (seconds)"),
    "sight_radius": (lambda v: v > 0, "null or a finite number > 0 (metres)"),
    "fov_deg": (lambda v: 0 < v <= 360, "null or a number in (0, 360] (degrees)"),
    "lidar_range": (lambda v: v > 0, "a finite number > 0 (metres)"),
    # bonuses; the reward divides by enemy health + kills + win, so negative ones could flip or zero it
    "reward_kill": (lambda v: v >= 0, "a finite number >= 0 (health points)"),
    "reward_win": (lambda v: v >= 0, "a finite number >= 0 (health points)"),
    "reward_scale": (lambda v: v > 0, "a finite number > 0 (a perfect episode's return)"),
    "spread_radius": (lambda v: v > 0, "a finite number > 0 (metres)"),
    # weights of the spread terms; their signs are fixed by the terms, so a negative weight is a mistake
    "spread_distance_weight": (lambda v: v >= 0, "a finite number >= 0 (reward per metre)"),
    "spread_collision_penalty": (lambda v: v >= 0, "a finite number >= 0 (reward per colliding pair)"),
    "spread_claim_bonus": (lambda v: v >= 0, "a finite number >= 0 (reward per claimer on its landmark)"),
    "spread_conflict_penalty": (lambda v: v >= 0, "a finite number >= 0 (reward per surplus claimer)"),
    "spread_progress_weight": (lambda v: v >= 0, "a finite number >= 0 (reward per metre of progress)"),
}
_OPTIONAL = ("sight_radius", "fov_deg")
_COUNTS = {"substeps": 1, "episode_limit": 1, "lidar_rays": 0}  # int fields and their minimum


def _is_real(value: Any) -> bool:
    return isinstance(value, numbers.Real) and not isinstance(value, bool)


def _units(key: str, units: Any, at_least: int) -> None:
    """Check a tuple of at least `at_least` known unit names."""
    if not isinstance(units, tuple) or len(units) < at_least or not all(isinstance(u, str) for u in units):
        raise ValueError(f"task key {key!r} must be a tuple (a list in YAML) of unit names "
                         f"({', '.join(UNIT_NAMES)}), at least {at_least} of them, got {units!r}")
    for u in units:
        try:
            get_unit(u)
        except ValueError as err:
            raise ValueError(f"task key {key!r}: {err}") from None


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
        scenario: the game: "battle" (two teams fight, SMAC-style reward) or "spread" (learners cover as many
            landmarks as there are learners, `hgap_mj.env.scenarios.spread`; needs opponent_units empty).
        formation: "lines" (facing lines), "reflect", "surround", "random" (reflect or surround per episode),
            or "scatter" (uniformly random, apart and clear of obstacles).
        spawn_jitter: metres of uniform jitter added to formation spawns.
        sim: the physics backend and its device (`hgap_mj.sim.BackendConfig`): ``task.sim.backend=warp``.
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
        spread_radius: spread: a landmark is covered (and a claimer is on it) within this many metres of a robot.
        spread_distance_weight: spread: reward per step is minus this times the sum over landmarks of the
            distance (metres) to the nearest robot.
        spread_collision_penalty: spread: reward per step lost per pair of robots in contact.
        spread_claim_bonus: spread: reward per step per robot that claims (engages) a landmark it is on.
        spread_conflict_penalty: spread: reward per step lost per claim of a landmark beyond its first claimer.
        spread_progress_weight: spread: reward per step is plus this times the decrease of that distance sum
            over the step (potential-based shaping). 100 = 1 / (1 - 0.99): the distance term's discounted sum
            over a standstill, so each step pays what its move changes in that sum.
    """

    name: str = "custom"
    learner_units: tuple[str, ...] = ("trooper",) * 5
    opponent_units: tuple[str, ...] = ("trooper",) * 5
    unit_pool: tuple[str, ...] = ()
    unit_probs: tuple[float, ...] = ()
    arena_width: float = 8.0
    arena_height: float = 6.0
    obstacles: tuple[dict, ...] = ()
    scenario: Literal["battle", "spread"] = "battle"
    formation: Literal["lines", "reflect", "surround", "random", "scatter"] = "lines"
    spawn_jitter: float = 0.15
    sim: BackendConfig = BackendConfig()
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
    spread_radius: float = 0.25
    spread_distance_weight: float = 1.0
    spread_collision_penalty: float = 1.0
    spread_claim_bonus: float = 0.5
    spread_conflict_penalty: float = 0.5
    spread_progress_weight: float = 100.0

    def __post_init__(self) -> None:
        """Check every field's type and range, so that a bad value fails here and not deep inside a reset.

        Raises:
            ValueError: naming the key, the allowed range and the offending value.
        """
        if not isinstance(self.name, str) or not self.name:
            raise ValueError(f"task key 'name' must be a non-empty string, got {self.name!r}")
        _units("learner_units", self.learner_units, at_least=1)
        _choice("scenario", self.scenario, ("battle", "spread"))
        if self.scenario == "spread" and self.opponent_units != ():
            raise ValueError(f"task key 'opponent_units' must be empty (an empty list in YAML) for scenario 'spread', "
                             f"which has learners only, got {self.opponent_units!r}")
        _units("opponent_units", self.opponent_units, at_least=1 if self.scenario == "battle" else 0)
        _units("unit_pool", self.unit_pool, at_least=0)
        self._check_unit_probs()
        for key, (ok, allowed) in _RANGES.items():
            value = getattr(self, key)
            valid = _is_real(value) and math.isfinite(value) and ok(value)
            if not valid and not (value is None and key in _OPTIONAL):
                raise ValueError(f"task key {key!r} must be {allowed}, got {value!r}")
        for key, low in _COUNTS.items():
            value = getattr(self, key)
            if not isinstance(value, numbers.Integral) or isinstance(value, bool) or value < low:
                raise ValueError(f"task key {key!r} must be an integer >= {low}, got {value!r}")
        if not isinstance(self.sim, BackendConfig):  # a dict from YAML or the command line
            object.__setattr__(self, "sim", _nested("sim", BackendConfig, self.sim))
        if not isinstance(self.opponent_full_info, bool):
            raise ValueError(f"task key 'opponent_full_info' must be true or false, got {self.opponent_full_info!r}")
        _choice("formation", self.formation, ("lines", "reflect", "surround", "random", "scatter"))
        _choice("opponent", self.opponent, ("scripted", "random", "static"))
        _choice("opponent_difficulty", self.opponent_difficulty, ("easy", "normal", "hard"))
        if not isinstance(self.obstacles, tuple):
            raise ValueError(f"task key 'obstacles' must be a tuple (a list in YAML) of obstacle dicts, "
                             f"got {self.obstacles!r}")
        for k, o in enumerate(self.obstacles):
            self._check_obstacle(k, o)

    def _check_unit_probs(self) -> None:
        probs = self.unit_probs
        if not isinstance(probs, tuple) or not all(_is_real(p) and math.isfinite(p) and p >= 0 for p in probs):
            raise ValueError(f"task key 'unit_probs' must be a tuple (a list in YAML) of finite numbers >= 0, "
                             f"got {probs!r}")
        if probs and len(probs) != len(self.unit_pool):
            raise ValueError(f"unit_probs has {len(probs)} entries for {len(self.unit_pool)} units in unit_pool; "
                             "give one probability per unit_pool entry, or none for uniform draws")
        if probs and abs(math.fsum(probs) - 1.0) > PROB_SUM_TOLERANCE:
            raise ValueError(f"task key 'unit_probs' must sum to 1 (within {PROB_SUM_TOLERANCE:g}), "
                             f"got {probs!r} summing to {math.fsum(probs):.10g}")

    def _check_obstacle(self, k: int, o: Any) -> None:
        where = f"task key 'obstacles' entry {k}"
        if not isinstance(o, dict):
            raise ValueError(f"{where} must be a dict of {', '.join(_OBSTACLE_KEYS)}, got {o!r}")
        missing = [key for key in ("kind", "x", "y", "size") if key not in o]
        if missing:
            raise ValueError(f"{where} lacks {missing}: an obstacle needs kind, x, y and size (optional: height, yaw); "
                             f"got {o!r}")
        unknown = sorted(set(o) - set(_OBSTACLE_KEYS))
        if unknown:
            raise ValueError(f"{where} has unknown keys {unknown}; valid keys: {', '.join(_OBSTACLE_KEYS)}")
        half = {"x": self.arena_width / 2, "y": self.arena_height / 2}
        for key in ("x", "y", "height", "yaw"):
            value = o.get(key, _OBSTACLE_DEFAULTS.get(key))
            if not (_is_real(value) and math.isfinite(value)):
                raise ValueError(f"{where}: {key} must be a finite number, got {value!r}")
            if key in half and abs(value) >= half[key]:  # centred outside the walls, it would do nothing
                raise ValueError(f"{where}: {key} must lie inside the arena, |{key}| < {half[key]:g}, got {value!r}")
            if key == "height" and value <= 0:
                raise ValueError(f"{where}: height must be > 0 (metres), got {value!r}")
        size = o["size"]
        if isinstance(size, (str, bytes)) or not hasattr(size, "__iter__") or not all(
                _is_real(v) and math.isfinite(v) for v in size):
            raise ValueError(f"{where}: size must be a list of finite numbers, box [sx, sy] or cylinder [radius], "
                             f"got {size!r}")
        try:  # kind, and the count and sign of size
            Obstacle(**{**o, "size": tuple(size)})
        except ValueError as err:
            raise ValueError(f"{where}: {err}") from None

    @property
    def num_agents(self) -> int:
        return len(self.learner_units)

    @property
    def num_opponents(self) -> int:
        return len(self.opponent_units)

    @property
    def num_landmarks(self) -> int:
        """Landmark entity slots: as many as learners in spread, none in battle."""
        return self.num_agents if self.scenario == "spread" else 0

    @property
    def physics(self) -> SimConfig:
        """The physics timing of `timestep` and `substeps`."""
        return SimConfig(self.timestep, self.substeps)

    def arena_spec(self, poses: Any = None, units: tuple[str, ...] | None = None) -> ArenaSpec:
        """The ArenaSpec of this task's first episode layout (poses (R, 3) default: formation without jitter)."""
        from hgap_mj.env.spawns import formation_poses

        units = units or (*self.learner_units, *self.opponent_units)
        if poses is None:
            poses = formation_poses(self, self.formation if self.formation in ("surround", "scatter") else "lines", None)
        robots = tuple(
            RobotSpec(0 if i < self.num_agents else 1, u, float(p[0]), float(p[1]), float(p[2]))
            for i, (u, p) in enumerate(zip(units, poses))
        )
        obstacles = tuple(Obstacle(**{**o, "size": tuple(o["size"])}) for o in self.obstacles)
        return ArenaSpec(self.arena_width, self.arena_height, robots, obstacles,
                         robot_contacts=self.scenario == "spread")

    def build_arena(self) -> ArenaModel:
        return build_arena(self.arena_spec(), self.physics)

    @classmethod
    def from_config(cls, task: Mapping[str, Any]) -> TaskSpec:
        """The spec a run's ``task`` config names: preset ``task["name"]``, every other key an override.

        Raises:
            ValueError: no ``name`` (lists the presets), or what `load_task` refuses.
        """
        if "name" not in task:
            raise ValueError(f"the task config has no 'name'; give task=<preset>, one of: {', '.join(list_tasks())}")
        return load_task(task["name"], **{k: v for k, v in task.items() if k != "name"})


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
    if dataclasses.is_dataclass(hint):  # a nested config: TaskSpec builds and checks it
        return value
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


def _nested(key: str, cls: type, value: Any) -> Any:
    """A nested config (``task.sim``) from a dict of some of its fields.

    Raises:
        ValueError: not a dict, an unknown field, or a bad value (the config's own check).
    """
    if not (isinstance(value, dict) or hasattr(value, "items")):
        raise ValueError(f"task key {key!r} expects a dict of {', '.join(f.name for f in dataclasses.fields(cls))}, "
                         f"got {value!r}")
    names = [f.name for f in dataclasses.fields(cls)]
    unknown = sorted(set(value) - set(names))
    if unknown:
        raise ValueError(f"unknown task key(s) {[f'{key}.{k}' for k in unknown]}; valid: "
                         f"{', '.join(f'{key}.{n}' for n in names)}")
    return cls(**dict(value))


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
