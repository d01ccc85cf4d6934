"""Battle: two teams fight with weapons and heals (engagement.py); SMAC-style team reward and win/loss ends.

The scenario owns the combat state of every robot (health, weapon cooldown), the damage credited to the learners,
and its built-in battle AI's state (held decisions of the reaction delay, rally points).
"""

from __future__ import annotations

import dataclasses
from typing import Any

import numpy as np

from hgap_mj.arrays import copy, host
from hgap_mj.env.engagement import UnitStats, engage_mask, resolve
from hgap_mj.env.opponents import DIFFICULTIES, TeamView, scripted
from hgap_mj.env.scenarios.base import Arena, Scenario, check_rules
from hgap_mj.env.sensing import PairGeometry


@dataclasses.dataclass(frozen=True)
class BattleRules:
    """The battle's task keys (`task.rules.<key>`).

    Attributes:
        reward_kill: bonus per enemy killed, in health points, before normalisation.
        reward_win: bonus for winning, in health points, before normalisation.
        reward_scale: a perfect episode's total team reward.
    """

    reward_kill: float = 10.0
    reward_win: float = 200.0
    reward_scale: float = 20.0

    def __post_init__(self) -> None:
        # bonuses: the reward divides by enemy health + kills + win, so negative ones could flip or zero it
        check_rules(self, {"reward_kill": (lambda v: v >= 0, "a finite number >= 0 (health points)"),
                           "reward_win": (lambda v: v >= 0, "a finite number >= 0 (health points)"),
                           "reward_scale": (lambda v: v > 0, "a finite number > 0 (a perfect episode's return)")})


class Battle(Scenario):
    """Damage dealt, plus a kill bonus, plus a win bonus, normalised so that a perfect episode sums to
    `rules.reward_scale`; an episode ends when a team is wiped out. Engagement columns target robots."""

    name = "battle"
    Rules = BattleRules
    legacy_keys = {"reward_kill": "reward_kill", "reward_win": "reward_win", "reward_scale": "reward_scale"}
    state_keys = ("health", "cooldown_left", "credited", "rally", "held_move")

    def __init__(self, env: Arena):
        super().__init__(env)
        B, R, E = env.num_envs, env.num_robots, env.num_opponents
        self.health = copy(env.stats.max_health)  # (B, R) health points
        self.cooldown_left = env.put(np.zeros((B, R)))  # (B, R) seconds until each robot can engage again
        # damage credited to the learners per enemy this episode, capped at its max health, so that enemy
        # heals cannot push an episode's return past reward_scale
        self.credited = env.put(np.zeros((B, E)))
        self.rally = env.put(np.zeros((B, 2, 2)))  # per team: where the battle AI heads when no enemy is known
        self.held_move = env.put(np.zeros((B, E, 2)))  # the battle AI's last moves, kept through its reaction delay
        self._difficulty = DIFFICULTIES[env.task.opponent_difficulty]

    def reset(self, ids: np.ndarray, poses: np.ndarray, rng: np.random.Generator) -> None:
        """Full health, weapons ready, nothing credited; each side rallies on the other's spawn."""
        env, at, N = self.env, self.env.put(ids), self.env.num_agents
        self.health[at] = env.stats.max_health[at]
        self.cooldown_left[at] = 0.0
        self.credited[at] = 0.0
        self.held_move[at] = 0.0
        self.rally[at, 0] = env.put(poses[:, N:, :2].mean(axis=1))
        self.rally[at, 1] = env.put(poses[:, :N, :2].mean(axis=1))

    def health_points(self) -> np.ndarray:
        return self.health

    def health_fraction(self, arenas: np.ndarray | slice, stats: UnitStats) -> np.ndarray:
        return self.health[arenas] / stats.max_health

    def cooldown_fraction(self, arenas: np.ndarray | slice, stats: UnitStats) -> np.ndarray:
        return self.env.xp.clip(self.cooldown_left[arenas] / stats.cooldown, 0.0, 1.0)

    def rally_point(self, team: int) -> np.ndarray:
        return self.rally[:, team]

    def engage_mask(self, arenas: np.ndarray | slice, poses: np.ndarray, pairs: PairGeometry, alive: np.ndarray,
                    seen: np.ndarray, clear: np.ndarray, landmark_seen: np.ndarray) -> np.ndarray:
        env = self.env
        return engage_mask(pairs, alive, self.health[arenas], self.cooldown_left[arenas], seen, clear,
                           env.stats.take(arenas), env.team, env.slots)

    def act(self, engage: np.ndarray, mask: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        env, xp, N = self.env, self.env.xp, self.env.num_agents
        alive_before = env.alive
        self._enemy_health_before = copy(self.health[:, N:])
        self.health, fired, invalid = resolve(engage, mask, self.health, env.stats, env.slots)
        self.cooldown_left = xp.where(fired, env.stats.cooldown, self.cooldown_left - env.task.physics.control_dt)
        env.world.disable(host(alive_before & (self.health <= 0)))
        robots = xp.arange(env.num_robots, device=env.device)
        target = xp.where(fired, env.slot_index[robots, xp.clip(engage - 1, 0, None)], -1)
        return fired, invalid, target

    def credit_damage(self, alive_before: np.ndarray, alive: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(B,) damage credited to the learners this step (each enemy's capped at its max health over the episode,
        so that enemy heals cannot be farmed) and (B,) enemies they killed, as float64."""
        env, xp, N = self.env, self.env.xp, self.env.num_agents
        kills = xp.sum(xp.astype((alive_before & ~alive)[:, N:], xp.float64), axis=1)  # float64 in torch too
        credited = xp.minimum(self.credited + xp.clip(self._enemy_health_before - self.health[:, N:], 0.0, None),
                              env.stats.max_health[:, N:])
        damage = xp.sum(credited - self.credited, axis=1)
        self.credited = credited
        return damage, kills

    def outcome(self, alive_before: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, dict[str, Any]]:
        env, xp, rules, N, E = self.env, self.env.xp, self.rules, self.env.num_agents, self.env.num_opponents
        alive = env.alive
        damage, kills = self.credit_damage(alive_before, alive)
        won = ~xp.any(alive[:, N:], axis=1)
        lost = ~xp.any(alive[:, :N], axis=1)
        max_reward = xp.sum(env.stats.max_health[:, N:], axis=1) + rules.reward_kill * E + rules.reward_win
        raw = damage + rules.reward_kill * kills + rules.reward_win * xp.astype(won & ~lost, xp.float64)
        return raw / max_reward * rules.reward_scale, won | lost, won & ~lost, {}

    def scripted(self, view: TeamView, hold: bool) -> tuple[np.ndarray, np.ndarray]:
        """The battle AI of `hgap_mj.env.opponents` at the task's difficulty; as the opponents (`hold`), it decides
        only every `reaction_steps` steps and keeps moving as it last decided in between."""
        env, difficulty = self.env, self._difficulty
        move, engage = scripted(view, difficulty, env.rng)
        if hold and difficulty.reaction_steps > 1:
            decide = (env.steps % difficulty.reaction_steps == 0)[:, None]
            move = env.xp.where(decide[..., None], move, self.held_move)
            engage = env.xp.where(decide, engage, 0)
            self.held_move = move
        return move, engage
