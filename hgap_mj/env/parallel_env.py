"""PettingZoo ParallelEnv over one arena of the VecEnv (same implementation, dict interface).

Dead learners leave `agents` on the step they die, as PettingZoo requires. When the episode ends `agents` is
empty and `step` refuses to run until `reset()`: the VecEnv underneath has already begun a hidden new episode,
which stepping on would silently play.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from gymnasium import spaces
from pettingzoo import ParallelEnv

from hgap_mj.arrays import host, on_host
from hgap_mj.env.task import TaskSpec
from hgap_mj.env.vec_env import VecEnv, check_engage, check_move

EPISODE_INFO = ("battle_won", "dead_allies", "dead_enemies", "episode_return", "episode_length")
"""The running episode's figures in every step's infos (final on the step the episode ends); the scenario's
`episode_info` (spread: `coverage`) follow them."""


class ArenaParallelEnv(ParallelEnv):
    """One arena as a PettingZoo ParallelEnv. Agents are named `agent_0` ... `agent_{N-1}`."""

    metadata = {"name": "hgap_mj_arena_v0", "render_modes": []}

    def __init__(self, task: TaskSpec, nthread: int = 1):
        self.task = task
        self.vec = VecEnv(task, 1, nthread)
        self.possible_agents = [f"agent_{i}" for i in range(task.num_agents)]
        self.agents: list[str] = []
        self._index = {a: i for i, a in enumerate(self.possible_agents)}
        self._episode_info = (*EPISODE_INFO, *self.vec.scenario.episode_info)
        M, d_own, d_ent = self.vec.num_entities, self.vec.own_dim, self.vec.entity_dim
        self._obs_space = spaces.Dict({
            "own": spaces.Box(-np.inf, np.inf, (d_own,), np.float32),
            "entities": spaces.Box(-np.inf, np.inf, (M, d_ent), np.float32),
            "entity_mask": spaces.MultiBinary(M),
            "engage_mask": spaces.MultiBinary(M + 1),
        })
        self._act_space = spaces.Dict({"move": spaces.Box(-1.0, 1.0, (2,), np.float32), "engage": spaces.Discrete(M + 1)})
        self.state_space = spaces.Box(-np.inf, np.inf, (self.vec.num_agents * self._flat_state_dim(),), np.float32)

    def _flat_state_dim(self) -> int:
        return self.vec.own_dim + self.vec.num_entities * self.vec.entity_dim

    # plain methods over spaces built once in __init__: functools.cache here would keep every env alive
    def observation_space(self, agent: str) -> spaces.Space:
        return self._obs_space

    def action_space(self, agent: str) -> spaces.Space:
        return self._act_space

    def feature_names(self) -> dict[str, list[str]]:
        return self.vec.feature_names()

    def _split(self, obs: dict[str, np.ndarray]) -> dict[str, dict[str, np.ndarray]]:
        return {
            a: {"own": obs["own"][0, i], "entities": obs["entities"][0, i],
                "entity_mask": obs["entity_mask"][0, i].astype(np.int8),
                "engage_mask": obs["engage_mask"][0, i].astype(np.int8)}
            for a, i in ((a, self._index[a]) for a in self.agents)
        }

    def _infos(self, extra: dict[str, Any]) -> dict[str, dict]:
        # numbers only: the engage mask lives in the observation, and TorchRL needs numeric infos
        return {a: dict(extra) for a in self.agents}

    def reset(self, seed: int | None = None, options: dict | None = None):
        obs = on_host(self.vec.reset(seed)[0])  # PettingZoo's boundary is numpy, whatever the backend
        self.agents = list(self.possible_agents)
        # the keys every step returns (TorchRL builds its info spec from the reset's infos)
        start = {"invalid_engagements": 0, **dict(zip(EPISODE_INFO, (False, 0, 0, 0.0, 0))),
                 **{k: 0.0 for k in self.vec.scenario.episode_info}}
        return self._split(obs), self._infos(start)

    def step(self, actions: dict[str, dict]):
        """Step every live agent with its action, a dict of `move` (2 real numbers in [-1, 1]) and `engage`
        (an integer in [0, M]).

        Actions of agents that are already done are checked and ignored: TorchRL's `PettingZooWrapper`
        (the path into BenchMARL) sends an action for every agent of a group, dead ones included.

        Raises:
            RuntimeError: no live agents, before the first `reset()` or after the episode ended; call `reset()`.
            ValueError: a live agent without an action, an agent name that does not exist, or an action that
                is not a valid move and engage; the state is unchanged.
        """
        if not self.agents:
            raise RuntimeError("the episode is over (or never began): every agent is done, so call reset() "
                               "before step()")
        missing = [a for a in self.agents if a not in actions]
        unknown = [a for a in actions if a not in self._index]
        if missing or unknown:
            raise ValueError(f"actions must cover the live agents {self.agents} (and may include done ones of "
                             f"{self.possible_agents}); missing {missing}, unknown {unknown}")
        N, M = self.task.num_agents, self.vec.num_entities
        move, engage = np.zeros((1, N, 2)), np.zeros((1, N), dtype=np.int64)
        for a, act in actions.items():
            if not isinstance(act, dict) or set(act) != {"move", "engage"}:
                raise ValueError(f"action of {a} must be a dict with keys 'move' and 'engage', got {act!r}")
            if np.size(act["move"]) != 2 or np.size(act["engage"]) != 1:
                raise ValueError(f"action of {a} needs 2 move values and 1 engage value, got {act!r}")
            m = check_move(act["move"], f"move of {a}").reshape(2)
            e = check_engage(act["engage"], M, f"engage of {a}").reshape(())
            if a in self.agents:  # a done agent's action is checked, then ignored
                move[0, self._index[a]], engage[0, self._index[a]] = m, e
        obs, reward, term, trunc, info = on_host(self.vec.step(move, engage))
        done = bool(info["episode_done"][0])
        view = info["final_obs"] if done else obs
        alive = view["alive"][0]
        live = list(self.agents)
        rewards = {a: float(reward[0, self._index[a]]) for a in live}
        terminations = {a: bool(term[0, 0]) or not alive[self._index[a]] for a in live}
        truncations = {a: bool(trunc[0, 0]) for a in live}
        extra = {"invalid_engagements": int(info["invalid_engagements"][0].sum()),
                 **{k: info[k][0].item() for k in self._episode_info}}
        observations = self._split(view)
        infos = self._infos(extra)
        self.agents = [] if done else [a for a in live if alive[self._index[a]]]
        return observations, rewards, terminations, truncations, infos

    def state(self) -> np.ndarray:
        return host(self.vec.state()["flat"][0]).reshape(-1).astype(np.float32)

    def robot_poses(self) -> np.ndarray:
        return host(self.vec.robot_poses()[0])
