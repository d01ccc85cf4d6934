"""Buffering episodes for recording: what happened in one arena, step by step, as numpy arrays.

`EpisodeRecorder` watches a `VecEnv` (and optionally the agent network) while *any* loop drives
them: `python -m viz.record`'s own loop, or the trainer's `evaluate_policy`, unchanged. It copies
one arena's state after every step into preallocated-free Python lists of small arrays (a few
microseconds per step), and turns each finished episode into an `Episode` of stacked arrays.
Nothing is sent to rerun here; `viz.writer` writes whole episodes in bulk with `send_columns`.

How it watches, without changes to the env or the trainer:

* `env.reset`, `env.step`, `env.opponent_actions` and `env._reset_arenas` are wrapped on the
  *instance* (restored by `close()`): the wrapped step sees the learners' engagements and the
  engage mask at decision time, the wrapped opponent controller its engagements (the env reports
  only the learners' in `info`), and the wrapped per-arena reset the final state of an episode
  before auto-reset overwrites it (`info` holds the final observation, but not poses or health).
* A torch forward hook on the agent network keeps its attention and hidden state for the arena's
  learners (rows ``arena * N ... arena * N + N - 1`` of the ``(B * N)`` batch, arena-major, as
  `hgap_mj.algos.evaluation.obs_tensors` flattens them).

Index convention: an episode of ``T`` env steps has states ``t = 0..T`` (0 = after reset). Row
``t`` of per-state arrays is that state; row ``t`` of per-step arrays (engagements, reward) is
what the ``t``-th `env.step` did (row 0 is empty). Attention row ``t`` is the policy's attention
at state ``t`` (at ``T``, computed on the final observation).
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable
from typing import Any

import numpy as np

from hgap_mj.sim import UNIT_NAMES


@dataclasses.dataclass
class Episode:
    """One finished (or cut) episode of one arena.

    Shapes: ``S = T + 1`` states, ``R`` robots (learners first), ``N`` learners, ``M = R - 1``.

    Attributes:
        index: episode number within the recording (0, 1, ...).
        poses: ``(S, R, 3)`` x, y (m), yaw (rad): ``VecEnv.robot_poses()`` of the arena.
        heights: ``(S, R)`` chassis body origin height (m).
        health: ``(S, R)`` hit points.
        alive: ``(S, R)`` bool.
        seen: ``(S, R, R)`` bool, ``seen[t, i, j]``: robot i senses robot j.
        target: ``(S, R)`` int, robot engaged (shot or healed) by each robot in step t, -1 for none.
        reward: ``(S,)`` team reward of step t (row 0: 0).
        attention: ``(S, N, M+1, M+1)`` float32 node-to-node attention of each learner, or None.
        value: ``(S,)`` critic value of the state (mean over alive learners), or None.
        units: ``(R,)`` unit type names.
        max_health, sight, fov, weapon_range: ``(R,)`` unit stats.
        heals: ``(R,)`` bool, the unit's engagement heals.
        won: the learners won.
        episode_return: sum of the team reward.
        done: the episode ended (False: the recording stopped first).
        seed: env seed of the reset that started it (None after an auto-reset).
    """

    index: int
    poses: np.ndarray
    heights: np.ndarray
    health: np.ndarray
    alive: np.ndarray
    seen: np.ndarray
    target: np.ndarray
    reward: np.ndarray
    attention: np.ndarray | None
    value: np.ndarray | None
    units: tuple[str, ...]
    max_health: np.ndarray
    sight: np.ndarray
    fov: np.ndarray
    weapon_range: np.ndarray
    heals: np.ndarray
    won: bool
    episode_return: float
    done: bool
    seed: int | None = None

    @property
    def length(self) -> int:
        """``T``, env steps in the episode."""
        return int(self.poses.shape[0] - 1)


class _Building:
    """Per-step lists of one episode under construction."""

    def __init__(self, index: int, seed: int | None, static: dict[str, Any]) -> None:
        self.index, self.seed, self.static = index, seed, static
        self.poses: list[np.ndarray] = []
        self.heights: list[np.ndarray] = []
        self.health: list[np.ndarray] = []
        self.alive: list[np.ndarray] = []
        self.seen: list[np.ndarray] = []
        self.target: list[np.ndarray] = []
        self.reward: list[float] = []
        self.attention: list[np.ndarray | None] = []
        self.state: list[tuple[np.ndarray, np.ndarray] | None] = []
        self.won = False
        self.ret = 0.0


class EpisodeRecorder:
    """Records up to ``episodes`` consecutive episodes of arena ``arena`` of ``env``.

    Use it as a context manager around the loop that drives the env (it detaches on exit):

        with EpisodeRecorder(env, actor=actor, episodes=1) as rec:
            evaluate_policy(actor, env, episodes=100, seed=seed)
        write_episodes(path, env, rec.episodes)

    Recording starts at the next `env.reset()` (or at once with ``start=True``: from the current
    state). It stops after ``episodes`` episodes; later steps cost one ``if``.

    Args:
        env: the `hgap_mj.env.VecEnv` to watch.
        arena: which arena to record.
        episodes: how many episodes to record.
        actor: the agent network whose attention to record (None: no attention).
        critic: a value critic ``V(own, entities, mask)`` on `env.state()`; its values are logged.
        value_denorm: maps the critic's (normalised) outputs to returns, e.g. ``ValueNorm.denormalize``.
        start: start recording from the env's current state instead of at the next reset.
    """

    def __init__(self, env: Any, arena: int = 0, episodes: int = 1, actor: Any = None, critic: Any = None,
                 value_denorm: Callable[[Any], Any] | None = None, start: bool = False) -> None:
        if not 0 <= arena < env.num_envs:
            raise ValueError(f"arena must be in [0, {env.num_envs}), got {arena}")
        if episodes < 1:
            raise ValueError(f"episodes must be >= 1, got {episodes}")
        for name in ("reset", "step", "opponent_actions", "_reset_arenas", "robot_poses", "slots", "stats"):
            if not hasattr(env, name):
                raise TypeError(f"EpisodeRecorder needs a hgap_mj VecEnv (missing {name!r})")
        self.env, self.arena, self.max_episodes = env, arena, episodes
        self.actor, self.critic, self.value_denorm = actor, critic, value_denorm
        self.episodes: list[Episode] = []
        self._rows = np.arange(env.num_robots)
        # robot targeted by each engage option (column 0, "none": -1), as engagement.resolve maps them
        self._target_of = np.concatenate([np.full((env.num_robots, 1), -1), np.asarray(env.slots)], axis=1)
        self._cur: _Building | None = None
        self._pending_attention: np.ndarray | None = None
        self._last_hidden: Any = None
        self._opp_engage: np.ndarray | None = None
        self._in_step = False
        self._final: dict[str, np.ndarray] | None = None
        self._last_obs: dict[str, np.ndarray] | None = None
        self._hook = None
        self._installed: dict[str, Any] = {}
        self._install()
        if start:
            self._begin(seed=None)

    # ------------------------------------------------------------------ public
    @property
    def finished(self) -> bool:
        """All requested episodes are recorded."""
        return len(self.episodes) >= self.max_episodes

    def close(self) -> None:
        """Detach from the env and the actor. An episode still running is kept as a cut episode."""
        if self._cur is not None and self._cur.poses:
            self._cut()
        for name, original in self._installed.items():
            if original is None:
                self.env.__dict__.pop(name, None)
            else:
                setattr(self.env, name, original)
        self._installed.clear()
        if self._hook is not None:
            self._hook.remove()
            self._hook = None

    def _cut(self) -> None:
        """Keep the episode under way as a cut episode (attention at the state it stopped in, too)."""
        assert self._cur is not None
        if self.actor is not None and self._last_hidden is not None and self._last_obs is not None:
            self._cur.attention[-1] = self._final_attention(self._last_obs)
        self.episodes.append(self._finish(self._cur, done=False))
        self._cur = None

    def __enter__(self) -> EpisodeRecorder:
        return self

    def __exit__(self, *exc: Any) -> None:
        self.close()

    # ------------------------------------------------------------- wrapping
    def _install(self) -> None:
        env = self.env
        for name in ("reset", "step", "opponent_actions", "_reset_arenas"):
            self._installed[name] = env.__dict__.get(name)  # None: the class method (the usual case)
        orig_reset, orig_step = env.reset, env.step
        orig_opp, orig_reset_arenas = env.opponent_actions, env._reset_arenas

        def reset(seed: int | None = None, *args: Any, **kwargs: Any) -> Any:
            if not self.finished and self._cur is not None and self._cur.poses:
                self._cut()  # a reset in the middle of an episode ends it here
            out = orig_reset(seed, *args, **kwargs)
            self._last_obs = out[0]
            if not self.finished:
                self._begin(seed)
            return out

        def opponent_actions(*args: Any, **kwargs: Any) -> Any:
            move, engage = orig_opp(*args, **kwargs)
            if self._in_step:
                self._opp_engage = np.array(engage[self.arena], dtype=np.int64)
            return move, engage

        def reset_arenas(ids: np.ndarray) -> Any:
            if self._in_step and self._cur is not None and self.arena in np.asarray(ids):
                self._final = self._snapshot()
            return orig_reset_arenas(ids)

        def step(move: Any, engage: Any) -> Any:
            if self._cur is None:
                return orig_step(move, engage)
            a = self.arena
            mask = self.env._mask[a].copy()  # (R, M+1) engage mask at decision time
            learner_engage = np.asarray(engage)[a].astype(np.int64)
            self._in_step, self._final, self._opp_engage = True, None, None
            try:
                out = orig_step(move, engage)
            finally:
                self._in_step = False
            self._last_obs = out[0]
            self._after_step(out, mask, learner_engage)
            return out

        env.reset, env.step = reset, step
        env.opponent_actions, env._reset_arenas = opponent_actions, reset_arenas
        if self.actor is not None:
            self._hook = self.actor.register_forward_hook(self._on_forward)

    def _on_forward(self, module: Any, inputs: Any, out: Any) -> None:
        if self._cur is None:
            return
        N, a = self.env.num_agents, self.arena
        rows = slice(a * N, (a + 1) * N)
        if out.hidden.shape[0] != self.env.num_envs * N:
            return  # not a (B * N) batch of this env's agents: not a step decision of this env
        if out.attention is not None:
            self._pending_attention = out.attention[rows].detach().cpu().numpy().astype(np.float32)  # a copy
        self._last_hidden = out.hidden[rows].detach().clone()

    # ------------------------------------------------------------ recording
    def _snapshot(self) -> dict[str, np.ndarray]:
        env, a = self.env, self.arena
        snap = {
            "poses": env.robot_poses()[a].copy(),
            "heights": env.world.robot_heights()[a].copy(),
            "health": env.health[a].copy(),
            "alive": ~env.world.disabled[a],
            "seen": env._seen[a].copy(),
        }
        if self.critic is not None:
            state = env.state()
            snap["state_own"], snap["state_entities"] = state["own"][a].copy(), state["entities"][a].copy()
        return snap

    def _begin(self, seed: int | None) -> None:
        env, a = self.env, self.arena
        static = {
            "units": tuple(UNIT_NAMES[u] for u in env.units[a]),
            "max_health": env.stats.max_health[a].copy(),
            "sight": env.stats.sight[a].copy(),
            "fov": env.stats.fov[a].copy(),
            "weapon_range": env.stats.weapon_range[a].copy(),
            "heals": env.stats.heals[a].copy(),
        }
        self._cur = _Building(len(self.episodes), seed, static)
        self._pending_attention = None
        self._append_state(self._snapshot(), np.full(env.num_robots, -1), 0.0)

    def _append_state(self, snap: dict[str, np.ndarray], target: np.ndarray, reward: float) -> None:
        cur = self._cur
        assert cur is not None
        cur.poses.append(snap["poses"])
        cur.heights.append(snap["heights"])
        cur.health.append(snap["health"])
        cur.alive.append(snap["alive"])
        cur.seen.append(snap["seen"])
        cur.target.append(target)
        cur.reward.append(reward)
        cur.attention.append(None)
        cur.state.append((snap["state_own"], snap["state_entities"]) if "state_own" in snap else None)

    def _after_step(self, out: tuple, mask: np.ndarray, learner_engage: np.ndarray) -> None:
        cur, env, a = self._cur, self.env, self.arena
        assert cur is not None
        obs, reward, _, _, info = out
        N, R = env.num_agents, env.num_robots
        # the attention the policy used for this step belongs to the state it acted on
        cur.attention[-1] = self._pending_attention
        self._pending_attention = None
        opp = self._opp_engage if self._opp_engage is not None else np.zeros(R - N, dtype=np.int64)
        engage = np.concatenate([learner_engage, opp])
        # exactly engagement.resolve's rule: allowed by the decision-time mask and not "none"
        target = np.where(mask[self._rows, engage], self._target_of[self._rows, engage], -1)
        done = bool(info["episode_done"][a])
        snap = self._final if done else self._snapshot()
        assert snap is not None, "the arena's episode ended but its final state was not captured"
        self._append_state(snap, target, float(reward[a, 0]))
        if done:
            cur.won = bool(info["battle_won"][a])
            if self.actor is not None and self._last_hidden is not None:
                cur.attention[-1] = self._final_attention(info["final_obs"])
            self.episodes.append(self._finish(cur, done=True))
            self._cur = None
            if not self.finished:
                self._begin(seed=None)  # the arena is already reset: its next episode starts now

    def _final_attention(self, final_obs: dict[str, np.ndarray]) -> np.ndarray | None:
        import torch

        a = self.arena
        own, ents, mask = (torch.from_numpy(final_obs[k][a]) for k in ("own", "entities", "entity_mask"))
        hook, self._hook = self._hook, None  # don't let this extra call touch the next step's state
        if hook is not None:
            hook.remove()
        try:
            with torch.inference_mode():
                p = next(self.actor.parameters())
                out = self.actor(own.to(p.device, p.dtype), ents.to(p.device, p.dtype), mask.to(p.device),
                                 self._last_hidden.to(p.device, p.dtype))
        finally:
            if hook is not None:
                self._hook = self.actor.register_forward_hook(self._on_forward)
        return None if out.attention is None else out.attention.detach().to("cpu").float().numpy()

    def _finish(self, cur: _Building, done: bool) -> Episode:
        S = len(cur.poses)
        N, M = self.env.num_agents, self.env.num_entities
        attention = None
        if any(x is not None for x in cur.attention):
            attention = np.full((S, N, M + 1, M + 1), np.nan, dtype=np.float32)
            for t, x in enumerate(cur.attention):
                if x is not None:
                    attention[t] = x
        reward = np.asarray(cur.reward, dtype=np.float64)
        return Episode(
            index=cur.index, poses=np.stack(cur.poses), heights=np.stack(cur.heights), health=np.stack(cur.health),
            alive=np.stack(cur.alive), seen=np.stack(cur.seen), target=np.stack(cur.target).astype(np.int64),
            reward=reward, attention=attention, value=self._values(cur), won=cur.won and done,
            episode_return=float(reward.sum()), done=done, seed=cur.seed, **cur.static,
        )

    def _values(self, cur: _Building) -> np.ndarray | None:
        """Critic values of every recorded state in one batch (mean over the alive learners)."""
        if self.critic is None or any(s is None for s in cur.state):
            return None
        import torch

        own = torch.from_numpy(np.stack([s[0] for s in cur.state]))  # (S, N, d_own)
        ents = torch.from_numpy(np.stack([s[1] for s in cur.state]))  # (S, N, M, d_ent)
        S, N = own.shape[:2]
        p = next(self.critic.parameters())
        with torch.inference_mode():
            v = self.critic(own.flatten(0, 1).to(p.device, p.dtype), ents.flatten(0, 1).to(p.device, p.dtype),
                            torch.ones(ents.shape[0] * N, ents.shape[2], dtype=torch.bool, device=p.device))
            if self.value_denorm is not None:
                v = self.value_denorm(v)
        v = v.reshape(S, N).double().cpu().numpy()
        alive = np.stack(cur.alive)[:, :N]
        with np.errstate(invalid="ignore"):
            mean = np.where(alive.any(1), (v * alive).sum(1) / np.maximum(alive.sum(1), 1), np.nan)
        return mean


def sensed_nodes(episode: Episode, slots: np.ndarray, learner: int) -> np.ndarray:
    """``(S, M+1)`` bool: the attention nodes learner ``learner`` senses (node 0, itself, when alive)."""
    own = episode.alive[:, learner : learner + 1]
    ents = episode.seen[:, learner][:, slots[learner]]
    return np.concatenate([own, ents & own], axis=1)


def team_health_fraction(episode: Episode, team: np.ndarray, which: int) -> np.ndarray:
    """``(S,)`` total health of one team as a fraction of its total max health."""
    sel = team == which
    return episode.health[:, sel].sum(1) / max(float(episode.max_health[sel].sum()), math.ulp(1.0))
