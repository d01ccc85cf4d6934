"""Hill: king of the hill. Two teams fight as in battle (same weapons, heals and wrecks) over a round hill at the
arena's centre; the first team to hold it alone for `hold_steps` control steps in all wins.

A team holds the hill on a step when one of its living robots stands on it (within `radius` of its centre) and no
living enemy does. The hill is one extra entity row in every learner's observation (a static point, always known:
it is on the map), and the battle AI of both sides heads for it when it knows no enemy. Per step the team reward is
the sum of three named, weighted terms (`task.rules` keys, `HillRules`):

* hold: plus `hold_reward` on a step the learners hold the hill, minus it on a step the opponents do;
* damage: `damage_reward` × the damage credited to the learners over the enemies' total health (battle's
  accounting: an episode's damage term sums to at most `damage_reward`);
* win: plus `win_reward` on the step the learners win.

An episode ends when a team has held the hill for `hold_steps` steps or is wiped out (the other team wins), or at
`episode_limit` (a draw). `info["hill_held"]` counts the steps the learners have held it.
"""

from __future__ import annotations

import dataclasses
import numbers
from typing import TYPE_CHECKING, Any

import numpy as np

from hgap_mj.arrays import copy
from hgap_mj.env.engagement import UnitStats
from hgap_mj.env.opponents import TeamView
from hgap_mj.env.scenarios.base import Arena, check_rules
from hgap_mj.env.scenarios.battle import Battle
from hgap_mj.env.sensing import PairGeometry, point_rows

if TYPE_CHECKING:
    from hgap_mj.env.task import TaskSpec

REWARD_TERMS = ("hold", "damage", "win")
"""Names of the reward terms; `info["reward/<name>"]` (B,) holds each one's weighted contribution."""


@dataclasses.dataclass(frozen=True)
class HillRules:
    """The hill's task keys (`task.rules.<key>`).

    Attributes:
        radius: metres from the hill's centre within which a robot stands on it.
        hold_steps: control steps of holding the hill alone, in all, that win the episode.
        hold_reward: reward per step the learners hold the hill (minus it per step the opponents do).
        damage_reward: reward for damaging the enemies by their total health.
        win_reward: reward for winning.
    """

    radius: float = 0.6
    hold_steps: int = 60
    hold_reward: float = 0.1
    damage_reward: float = 5.0
    win_reward: float = 10.0

    def __post_init__(self) -> None:
        check_rules(self, {"radius": (lambda v: v > 0, "a finite number > 0 (metres)"),
                           "hold_reward": (lambda v: v >= 0, "a finite number >= 0 (reward per step)"),
                           "damage_reward": (lambda v: v >= 0, "a finite number >= 0 (reward per total enemy health)"),
                           "win_reward": (lambda v: v >= 0, "a finite number >= 0")})
        steps = self.hold_steps
        if isinstance(steps, bool) or not isinstance(steps, numbers.Integral) or steps < 1:
            raise ValueError(f"task key 'rules.hold_steps' must be an integer >= 1 (control steps), got {steps!r}")


class Hill(Battle):
    """King of the hill on top of battle's combat; see the module docstring for the reward."""

    name = "hill"
    Rules = HillRules
    legacy_keys = {}
    episode_info = ("hill_held",)
    state_keys = (*Battle.state_keys, "held")

    @classmethod
    def landmark_count(cls, task: "TaskSpec") -> int:
        """One: the hill."""
        return 1

    def __init__(self, env: Arena):
        super().__init__(env)  # the hill's centre, `landmarks` (B, 1, 2), is the arena's: (0, 0)
        self.held = env.put(np.zeros((env.num_envs, 2), dtype=np.int64))  # (B, 2) steps each team held it alone

    def reset(self, ids: np.ndarray, poses: np.ndarray, rng: np.random.Generator) -> None:
        super().reset(ids, poses, rng)
        self.held[self.env.put(ids)] = 0

    def landmark_rows(self, arenas: np.ndarray | slice, poses: np.ndarray, vel: np.ndarray, alive: np.ndarray,
                      stats: UnitStats) -> tuple[np.ndarray, np.ndarray]:
        """The hill as a static point row, known to every living learner."""
        xp, N = self.env.xp, self.env.num_agents
        rows = point_rows(poses[:, :N], vel[:, :N], self.landmarks[arenas], stats.sight[:, :N])
        return xp.astype(rows, xp.float32), alive[:, :N, None]

    def rally_point(self, team: int) -> np.ndarray:
        """Both sides' battle AI heads for the hill."""
        return self.landmarks[:, 0]

    def engage_mask(self, arenas: np.ndarray | slice, poses: np.ndarray, pairs: PairGeometry, alive: np.ndarray,
                    seen: np.ndarray, clear: np.ndarray, landmark_seen: np.ndarray) -> np.ndarray:
        """Battle's mask over the robot columns; the hill's column is never a target."""
        xp, env = self.env.xp, self.env
        robots = super().engage_mask(arenas, poses, pairs, alive, seen, clear, landmark_seen)
        hill = xp.zeros((*robots.shape[:2], self.num_landmarks), dtype=xp.bool, device=env.device)
        return xp.concat([robots, hill], axis=-1)

    def act(self, engage: np.ndarray, mask: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Battle's engagements; one of the hill's column is invalid and ignored."""
        xp, R = self.env.xp, self.env.num_robots
        at_hill = engage >= R  # columns 1..R-1 are robots
        fired, invalid, target = super().act(xp.where(at_hill, 0, engage), mask[..., :R])
        return fired, invalid | at_hill, target

    def outcome(self, alive_before: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, dict[str, Any]]:
        env, xp, rules, N = self.env, self.env.xp, self.rules, self.env.num_agents
        alive = env.alive
        damage, _ = self.credit_damage(alive_before, alive)
        xy = env.robot_poses()[..., :2]
        on = alive & (xp.linalg.vector_norm(xy - self.landmarks[:, :1], axis=-1) <= rules.radius)  # (B, R)
        learners_on, opponents_on = xp.any(on[:, :N], axis=1), xp.any(on[:, N:], axis=1)
        alone = xp.stack([learners_on & ~opponents_on, opponents_on & ~learners_on], axis=1)  # (B, 2)
        self.held = self.held + xp.astype(alone, xp.int64)
        won = (self.held[:, 0] >= rules.hold_steps) | ~xp.any(alive[:, N:], axis=1)
        lost = (self.held[:, 1] >= rules.hold_steps) | ~xp.any(alive[:, :N], axis=1)
        won_alone = won & ~lost
        real = xp.float64
        terms = {
            "hold": rules.hold_reward * (xp.astype(alone[:, 0], real) - xp.astype(alone[:, 1], real)),
            "damage": rules.damage_reward * damage / xp.sum(env.stats.max_health[:, N:], axis=1),
            "win": rules.win_reward * xp.astype(won_alone, real),
        }
        info = {"hill_held": xp.astype(copy(self.held[:, 0]), real), **{f"reward/{k}": v for k, v in terms.items()}}
        return sum(terms.values()), won | lost, won_alone, info

    def scripted(self, view: TeamView, hold: bool) -> tuple[np.ndarray, np.ndarray]:
        """The battle AI over the robot columns of the engage mask."""
        return super().scripted(dataclasses.replace(view, mask=view.mask[..., :self.env.num_robots]), hold)
