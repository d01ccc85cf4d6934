"""Battle: two teams fight with weapons and heals (engagement.py); SMAC-style team reward and win/loss ends."""

from __future__ import annotations

from typing import Any

import numpy as np

from hgap_mj.arrays import copy, host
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
        env, xp, N = self.env, self.env.xp, self.env.num_agents
        alive_before = env.alive
        self._enemy_health_before = copy(env.health[:, N:])
        env.health, fired, invalid = resolve(engage, mask, env.health, env.stats, env.slots)
        env.cooldown_left = xp.where(fired, env.stats.cooldown, env.cooldown_left - env.task.physics.control_dt)
        env.world.disable(host(alive_before & (env.health <= 0)))
        robots = xp.arange(env.num_robots, device=env.device)
        target = xp.where(fired, env._slots[robots, xp.clip(engage - 1, 0, None)], -1)
        return fired, invalid, target

    def outcome(self, alive_before: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, dict[str, Any]]:
        env, xp, task, N, E = self.env, self.env.xp, self.env.task, self.env.num_agents, self.env.num_opponents
        alive = env.alive
        kills = xp.sum(xp.astype((alive_before & ~alive)[:, N:], xp.float64), axis=1)  # float64 in torch too
        # damage credited to the learners per enemy this episode, capped at its max health, so that enemy
        # heals cannot push an episode's return past reward_scale
        credited = xp.minimum(env._credited + xp.clip(self._enemy_health_before - env.health[:, N:], 0.0, None),
                              env.stats.max_health[:, N:])
        damage = xp.sum(credited - env._credited, axis=1)
        env._credited = credited
        won = ~xp.any(alive[:, N:], axis=1)
        lost = ~xp.any(alive[:, :N], axis=1)
        max_reward = xp.sum(env.stats.max_health[:, N:], axis=1) + task.reward_kill * E + task.reward_win
        raw = damage + task.reward_kill * kills + task.reward_win * xp.astype(won & ~lost, xp.float64)
        return raw / max_reward * task.reward_scale, won | lost, won & ~lost, {}
