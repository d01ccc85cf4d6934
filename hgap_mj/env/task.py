"""Task specs: one dataclass per preset, loaded from `tasks/<name>.yaml`.

A task file sets only the keys that differ from the defaults below. Every key can be overridden,
`make_env("arena_5v5", sight_radius=3.0)`, and the Hydra CLI uses the same names (`task.sight_radius=3`). The
world, sensing and opponents are shared keys; the scenario's own keys are nested in `rules` (`task.rules.radius=0.3`,
`make_env("spread_3", rules={"radius": 0.3})`), and the scenario's module defines them.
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

from hgap_mj.env.scenarios import SCENARIOS, scenario_class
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
        scenario: the game, one of `hgap_mj.env.scenarios.SCENARIOS` (each module's docstring says what it plays);
            a scenario of learners only needs opponent_units empty.
        rules: the scenario's own keys, its `Rules` dataclass: a dict of some of them in YAML or overrides, the
            scenario's defaults for the rest.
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

    Earlier versions had the scenario keys flat: `load_task` still takes them and sets their `rules` entry (each
    scenario's `legacy_keys`).
    """

    name: str = "custom"
    learner_units: tuple[str, ...] = ("trooper",) * 5
    opponent_units: tuple[str, ...] = ("trooper",) * 5
    unit_pool: tuple[str, ...] = ()
    unit_probs: tuple[float, ...] = ()
    arena_width: float = 8.0
    arena_height: float = 6.0
    obstacles: tuple[dict, ...] = ()
    scenario: str = "battle"
    rules: Any = None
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

    def __post_init__(self) -> None:
        """Check every field's type and range, so that a bad value fails here and not deep inside a reset.

        Raises:
            ValueError: naming the key, the allowed range and the offending value.
        """
        if not isinstance(self.name, str) or not self.name:
            raise ValueError(f"task key 'name' must be a non-empty string, got {self.name!r}")
        _units("learner_units", self.learner_units, at_least=1)
        _choice("scenario", self.scenario, tuple(SCENARIOS))
        game = scenario_class(self.scenario)
        if not game.has_opponents and self.opponent_units != ():
            raise ValueError(f"task key 'opponent_units' must be empty (an empty list in YAML) for scenario "
                             f"{self.scenario!r}, which has learners only, got {self.opponent_units!r}")
        _units("opponent_units", self.opponent_units, at_least=1 if game.has_opponents else 0)
        if not isinstance(self.rules, game.Rules):  # None, or a dict from YAML or the command line
            if dataclasses.is_dataclass(self.rules):
                raise ValueError(f"task key 'rules' is a {type(self.rules).__name__}, but scenario {self.scenario!r} "
                                 f"takes {game.Rules.__name__}: give a dict of its keys or none")
            object.__setattr__(self, "rules", _nested("rules", game.Rules, {} if self.rules is None else self.rules))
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
        """Extra entity slots after the robots' (landmarks), as the scenario defines them."""
        return scenario_class(self.scenario).landmark_count(self)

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
                         robot_contacts=scenario_class(self.scenario).robot_contacts)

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
    if dataclasses.is_dataclass(hint) or hint is Any:  # a nested config: TaskSpec builds and checks it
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


def legacy_keys(scenario: str) -> dict[str, str]:
    """The flat task keys of earlier versions that scenario `scenario` still takes, and the `rules` key of each."""
    return scenario_class(scenario).legacy_keys


def _move_legacy_keys(values: dict[str, Any]) -> None:
    """Move flat scenario keys of earlier versions into `values["rules"]` (a given one wins over its `rules` entry).

    A flat key of another scenario is dropped: earlier run configs hold every scenario's keys at their defaults.
    A None one is dropped too (the CLI's typed node offers them as null)."""
    scenario = values.get("scenario", FIELDS["scenario"].default)
    own = legacy_keys(scenario) if scenario in SCENARIOS else {}
    others = {k for s in SCENARIOS.values() for k in s.legacy_keys} - set(own)
    rules = dict(values.get("rules") or {})
    for key in [k for k in values if k in own or k in others]:
        value = values.pop(key)
        if key in own and value is not None:
            rules[own[key]] = value
    if rules or "rules" in values:
        values["rules"] = rules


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
    _move_legacy_keys(values)
    unknown = sorted(set(values) - set(FIELDS))
    if unknown:
        raise ValueError(f"unknown task key(s) {unknown}; valid keys: {', '.join(k for k in FIELDS if k != 'name')}")
    values["name"] = name
    return TaskSpec(**{k: _coerce(k, v) for k, v in values.items()})
