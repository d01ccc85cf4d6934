"""Battle: two teams fight with weapons and heals (engagement.py); SMAC-style team reward and win/loss ends."""

from __future__ import annotations

from typing import Any

import numpy as np

from hgap_mj.env.engagement import engage_mask, resolve
from hgap_mj.env.scenarios import Scenario
from hgap_mj.env.sensing import PairGeometry


class Battle(Scenario):
    """Damage dealt, plus a kill bonus, plus a win bonus, normalised so that a perfect episode sums to
    `reward_scale`; an episode ends when a team is wiped out. Engagement columns target robots."""

    def engage_mask(self, arenas: np.ndarray | slice, poses: np.ndarray, pairs: PairGeometry, alive: np.ndarray,
                    seen: np.ndarray, clear: np.ndarray, landmark_seen: np.ndarray) -> np.ndarray:
        env = self.env
        return engage_mask(pairs, alive, env.health[arenas], env.cooldown_left[arenas], seen, clear,
                           env.stats.take(arenas), env.team, env.slots)

    def act(self, engage: np.ndarray, mask: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        env, N = self.env, self.env.num_agents
        alive_before = env.alive
        self._enemy_health_before = env.health[:, N:].copy()
        env.health, fired, invalid = resolve(engage, mask, env.health, env.stats, env.slots)
        env.cooldown_left = np.where(fired, env.stats.cooldown, env.cooldown_left - env.task.physics.control_dt)
        env.world.disable(alive_before & (env.health <= 0))
        target = np.where(fired, env.slots[np.arange(env.num_robots), np.maximum(engage - 1, 0)], -1)
        return fired, invalid, target

    def outcome(self, alive_before: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, dict[str, Any]]:
        env, task, N, E = self.env, self.env.task, self.env.num_agents, self.env.num_opponents
        alive = env.alive
        kills = (alive_before & ~alive)[:, N:].sum(axis=1)
        # damage credited to the learners per enemy this episode, capped at its max health, so that enemy
        # heals cannot push an episode's return past reward_scale
        credited = np.minimum(env._credited + np.maximum(self._enemy_health_before - env.health[:, N:], 0.0),
                              env.stats.max_health[:, N:])
        damage = (credited - env._credited).sum(axis=1)
        env._credited = credited
        won = ~alive[:, N:].any(axis=1)
        lost = ~alive[:, :N].any(axis=1)
        max_reward = env.stats.max_health[:, N:].sum(axis=1) + task.reward_kill * E + task.reward_win
        raw = damage + task.reward_kill * kills + task.reward_win * (won & ~lost)
        return raw / max_reward * task.reward_scale, won | lost, won & ~lost, {}
