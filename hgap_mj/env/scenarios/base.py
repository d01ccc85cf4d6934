"""What a scenario is given (`Arena`, the env's public interface) and what it provides (`Scenario`).

`VecEnv` owns the physics, robot sensing, the observation layout, auto-reset and saved state; a scenario owns the
game: its own per-arena state, its extra entity rows (landmarks, flags), what the engage action means, the reward,
termination and its built-in controller (dm_control's task/arena split, VMAS's scenario methods). Scenarios read
and write the arena through `Arena` only, never through the env's private fields (a test checks it).
"""

from __future__ import annotations

import dataclasses
import math
import numbers
from collections.abc import Callable
from typing import TYPE_CHECKING, Any, ClassVar, Protocol

import numpy as np

from hgap_mj.arrays import copy
from hgap_mj.env.engagement import UnitStats
from hgap_mj.env.opponents import TeamView
from hgap_mj.env.sensing import PairGeometry
from hgap_mj.sim import World

if TYPE_CHECKING:
    from hgap_mj.env.task import TaskSpec


class Arena(Protocol):
    """The env as a scenario sees it: B arenas of N learners and E opponents (R robots), arrays of kind `xp`.

    Attributes:
        task: the task spec (`task.rules` holds the scenario's own keys).
        num_envs, num_agents, num_opponents, num_robots, num_landmarks: B, N, E, R and the scenario's L.
        xp, device: the array namespace (numpy or torch) and device of every array below.
        world: the physics (`hgap_mj.sim.World`): wrecks, contacts, rays.
        stats: per-robot unit parameters (B, R) each; team: (R,) team of each robot (learners 0).
        slots: (R, R - 1) host array, robot index of each robot's entity rows; slot_index: the same as an env array.
        pair_rows: two (P,) index arrays i < j over every robot pair.
        steps: (B,) control steps into each arena's episode.
        rng: the env's host random generator (spawns, scripted noise).
    """

    task: "TaskSpec"
    num_envs: int
    num_agents: int
    num_opponents: int
    num_robots: int
    num_landmarks: int
    xp: Any
    device: Any
    world: World
    stats: UnitStats
    team: np.ndarray
    slots: np.ndarray
    slot_index: Any
    pair_rows: tuple[Any, Any]
    steps: Any

    @property
    def rng(self) -> np.random.Generator: ...

    @property
    def alive(self) -> np.ndarray:
        """(B, R) bool."""

    def put(self, x: Any) -> Any:
        """`x` as an array of the env's kind, on its device."""

    def robot_poses(self) -> np.ndarray:
        """(B, R, 3) x, y, yaw of every robot, learners first."""

    def observe(self) -> dict[str, np.ndarray]:
        """Sense and build the observation of every arena again (after a scenario changed its scene)."""


@dataclasses.dataclass(frozen=True)
class NoRules:
    """A scenario without keys of its own."""


def check_rules(rules: Any, ranges: dict[str, tuple[Callable[[float], bool], str]]) -> None:
    """Check that each field of `rules` (a frozen `Rules` dataclass, in its `__post_init__`) named in `ranges` is a
    finite real number passing its condition, and store it as a float.

    Raises:
        ValueError: naming the key (`rules.<key>`), the allowed range and the offending value.
    """
    for key, (ok, allowed) in ranges.items():
        value = getattr(rules, key)
        if isinstance(value, bool) or not isinstance(value, numbers.Real) or not math.isfinite(value) or not ok(value):
            raise ValueError(f"task key 'rules.{key}' must be {allowed}, got {value!r}")
        object.__setattr__(rules, key, float(value))


class Scenario:
    """The interface VecEnv calls, with the defaults of a scenario that has no combat, no extra entities and no
    state of its own.

    Class attributes (read from the task before any env exists):
        name: the `TaskSpec.scenario` value that picks it (empty: not a playable scenario).
        Rules: the frozen dataclass of the scenario's own task keys, `task.rules` (`task.rules.<key>=` overrides).
        legacy_keys: flat task keys of earlier versions and the `Rules` field each one sets (they keep working).
        has_opponents: whether the task has an opponent team (`opponent_units` non-empty) or learners only.
        robot_contacts: whether the arena needs robot-robot contact sensors (`ArenaSpec.robot_contacts`).
        has_wins: whether an episode can be won (`battle_won`); summaries leave the win rate out if not.

    Instance attributes:
        num_landmarks: L, extra entity rows after the robots' in every learner's observation.
        landmarks: (B, L, 2) world x, y of each arena's landmarks (what recordings draw).
        state_keys: attribute names of the per-arena arrays that `VecEnv.get_state` saves (as `scenario/<name>`).
        episode_info: names of per-arena numbers that `info` carries each step, and the PettingZoo infos too.
    """

    name: ClassVar[str] = ""
    Rules: ClassVar[type] = NoRules
    legacy_keys: ClassVar[dict[str, str]] = {}
    has_opponents: ClassVar[bool] = True
    robot_contacts: ClassVar[bool] = False
    has_wins: ClassVar[bool] = True
    state_keys: tuple[str, ...] = ()
    episode_info: tuple[str, ...] = ()

    @classmethod
    def landmark_count(cls, task: "TaskSpec") -> int:
        """L of `task`: the extra entity rows this scenario adds (none by default)."""
        return 0

    def __init__(self, env: Arena):
        self.env = env
        self.num_landmarks = self.landmark_count(env.task)
        self.landmarks = env.put(np.zeros((env.num_envs, self.num_landmarks, 2)))
        self.rules = env.task.rules

    def reset(self, ids: np.ndarray, poses: np.ndarray, rng: np.random.Generator) -> None:
        """Draw the per-arena state of arenas `ids` (n,) for a new episode, after the robots are placed at `poses`
        (n, R, 3)."""

    # ------------------------------------------------------------ what robots observe of the game
    def health_points(self) -> np.ndarray:
        """(B, R) health points of every robot: full health where the scenario has no combat (a copy)."""
        return copy(self.env.stats.max_health)

    def health_fraction(self, arenas: np.ndarray | slice, stats: UnitStats) -> np.ndarray:
        """(n, R) health over max health of arenas `arenas`; `stats` are theirs."""
        return self.env.xp.ones_like(stats.max_health)

    def cooldown_fraction(self, arenas: np.ndarray | slice, stats: UnitStats) -> np.ndarray:
        """(n, R) weapon cooldown left over the full cooldown, in [0, 1]."""
        return self.env.xp.zeros_like(stats.max_health)

    def landmark_rows(self, arenas: np.ndarray | slice, poses: np.ndarray, vel: np.ndarray, alive: np.ndarray,
                      stats: UnitStats) -> tuple[np.ndarray, np.ndarray] | None:
        """The extra entity rows (n, N, L, d) float32 of arenas `arenas` and which of them each learner senses
        (n, N, L) bool, from poses, velocities (n, R, 3) and alive (n, R); None without extra rows."""
        return None

    def rally_point(self, team: int) -> np.ndarray:
        """(B, 2) where team `team`'s built-in controller heads when it knows no enemy: the arena's centre."""
        xp = self.env.xp
        return xp.zeros((self.env.num_envs, 2), dtype=xp.float64, device=self.env.device)

    # ------------------------------------------------------------ the game
    def engage_mask(self, arenas: np.ndarray | slice, poses: np.ndarray, pairs: PairGeometry, alive: np.ndarray,
                    seen: np.ndarray, clear: np.ndarray, landmark_seen: np.ndarray) -> np.ndarray:
        """(n, R, M+1) bool engage mask of n arenas; column 0 ("none") is always allowed.

        Args:
            arenas: which arenas (an index array, or a slice for all): the others are given for them only.
            poses: (n, R, 3); pairs: robot-to-robot distances and bearings (`sensing.pair_geometry`).
            alive: (n, R) bool; seen, clear: (n, R, R) robot sensing and line of sight.
            landmark_seen: (n, N, L) bool, learner k senses landmark l.
        """
        raise NotImplementedError

    def act(self, engage: np.ndarray, mask: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Apply the engagements of every robot before physics: engage (B, R) columns of `mask` (B, R, M+1), the
        engage mask the robots decided on.

        Returns:
            fired (B, R) bool (valid non-zero engagements), invalid (B, R) bool (forbidden, ignored),
            target (B, R) robot index engaged, -1 for none.
        """
        raise NotImplementedError

    def outcome(self, alive_before: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, dict[str, Any]]:
        """Score the step after physics; alive_before (B, R) bool at the start of the step.

        Returns:
            reward (B,) team reward, terminated (B,) bool, won (B,) bool (the learners won), and extra info
            entries (numeric arrays with a leading B axis).
        """
        raise NotImplementedError

    def scripted(self, view: TeamView, hold: bool) -> tuple[np.ndarray, np.ndarray]:
        """The built-in controller's moves (B, K, 2) and engagements (B, K) for the K robots of `view`; `hold`:
        they are the opponents of this step (a controller with a reaction delay keeps its last decision)."""
        raise NotImplementedError
