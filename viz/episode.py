"""Buffering episodes for recording: what happened in one arena, step by step, as numpy arrays.

`EpisodeRecorder` is an observer that the loop driving a `VecEnv` calls: ``on_reset(obs)`` after
``env.reset()`` and ``on_step(obs, reward, info, actor_out)`` after every ``env.step()``. It copies
one arena's state into Python lists of small arrays (a few microseconds per step) and turns each
finished episode into an `Episode` of stacked arrays. Nothing is sent to rerun here; `viz.writer`
writes whole episodes in bulk with `send_columns`.

    rec = EpisodeRecorder(env, arena=0, episodes=1, actor=actor)
    obs, _ = env.reset(seed=seed)
    rec.on_reset(obs, seed=seed)
    while not rec.finished:
        out = actor(...)                                  # the policy's forward, on the (B * N) batch
        obs, reward, _, _, info = env.step(move, engage)
        rec.on_step(obs, reward, info, actor_out=out)
    rec.close()

`viz.record` runs such a loop; `hgap_mj.algos.evaluation.evaluate_policy` calls a recorder passed as its
``observer`` the same way (`viz.hooks.EvalRecorder` records the trainer's evaluations so).

Everything comes from the env's public interface: `VecEnv.robot_poses()`, ``env.health``,
``env.alive``, ``env.units``, ``env.stats`` and ``env.slots`` for the current state;
``info["engage_target"]`` for every robot's engagement (opponents too); and, for an arena whose
episode ended (``info["episode_done"]``), ``info["final_poses"]``, ``info["final_health"]``,
``info["final_alive"]``, ``info["final_obs"]`` and ``info["final_state"]``: its last state, which
the auto-reset has already replaced. Sensing is the learners' ``obs["entity_mask"]``; the env does
not report the opponents' sensing, so it is not recorded. The env does not report the final chassis
heights either: the final state repeats the heights of the state before it (one control step earlier).

``actor_out`` is the agent network's output for the ``(B * N)`` batch the step acted on (arena-major,
as `hgap_mj.algos.evaluation.obs_tensors` flattens it): the recorder keeps its attention and hidden
state for the arena's learners, rows ``arena * N ... arena * N + N - 1``.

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

from hgap_mj.arrays import host, on_host
from hgap_mj.sim import UNIT_NAMES
from viz.scene import SceneInfo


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
        seen: ``(S, R, R+L)`` bool, ``seen[t, i, j]``: learner i senses node j, robot j or landmark ``j - R`` (its
            ``obs["entity_mask"]``); the opponents' rows are False (the env does not report their sensing).
        target: ``(S, R)`` int, robot engaged (shot or healed) by each robot in step t, -1 for none
            (``info["engage_target"]``).
        reward: ``(S,)`` team reward of step t (row 0: 0).
        attention: ``(S, N, M+1, M+1)`` float32 node-to-node attention of each learner, or None.
        value: ``(S,)`` critic value of the state (mean over alive learners), or None.
        landmarks: ``(L, 2)`` x, y of the episode's landmarks (spread tasks; ``(0, 2)`` otherwise).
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
    landmarks: np.ndarray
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
    """Records up to ``episodes`` consecutive episodes of arena ``arena`` of ``env``, from the calls of the loop.

    Recording starts at the first `on_reset` (to start from the env's current state instead, pass
    the current observation to `on_reset`). It stops after ``episodes`` episodes; later calls cost
    one ``if``. `close()` (or leaving a ``with`` block) keeps an episode still under way as a cut one.

    Args:
        env: the `hgap_mj.env.VecEnv` the loop drives.
        arena: which arena to record.
        episodes: how many episodes to record.
        actor: the agent network, to compute the attention at an episode's final observation (the
            loop passes the attention of the other states in ``actor_out``); None: no final attention.
        critic: a value critic ``V(own, entities, mask)`` on `env.state()`; its values are logged.
        value_denorm: maps the critic's (normalised) outputs to returns, e.g. ``ValueNorm.denormalize``.
    """

    def __init__(self, env: Any, arena: int = 0, episodes: int = 1, actor: Any = None, critic: Any = None,
                 value_denorm: Callable[[Any], Any] | None = None) -> None:
        if not 0 <= arena < env.num_envs:
            raise ValueError(f"arena must be in [0, {env.num_envs}), got {arena}")
        if episodes < 1:
            raise ValueError(f"episodes must be >= 1, got {episodes}")
        for name in ("robot_poses", "health", "alive", "units", "stats", "slots", "state"):
            if not hasattr(env, name):
                raise TypeError(f"EpisodeRecorder needs a hgap_mj VecEnv (missing {name!r})")
        self.env, self.arena, self.max_episodes = env, arena, episodes
        self.actor, self.critic, self.value_denorm = actor, critic, value_denorm
        self.episodes: list[Episode] = []
        N, R = env.num_agents, env.num_robots
        self._agent_rows = slice(arena * N, (arena + 1) * N)
        # learner i's entity row m is node entity_nodes[i, m]: where obs["entity_mask"] lands in seen (R, R+L)
        nodes = SceneInfo.from_env(env).entity_nodes
        self._sense_index = (np.repeat(np.arange(N), env.num_entities), nodes[:N].reshape(-1))
        self._sense_shape = (R, R + env.scenario.num_landmarks)
        self._no_target = np.full(R, -1, dtype=np.int64)
        self._cur: _Building | None = None
        self._last_hidden: Any = None
        self._last_obs: dict[str, np.ndarray] | None = None

    # ------------------------------------------------------------------ public
    @property
    def finished(self) -> bool:
        """All requested episodes are recorded."""
        return len(self.episodes) >= self.max_episodes

    def on_reset(self, obs: dict[str, np.ndarray], seed: int | None = None) -> None:
        """Call after ``env.reset()`` with its observation: a new episode starts (one under way is cut)."""
        if self.finished:
            return
        if self._cur is not None and self._cur.poses:
            self._cut()  # a reset in the middle of an episode ends it here
        obs = on_host(obs)
        self._last_obs, self._last_hidden = obs, None
        self._begin(obs, seed)

    def on_step(self, obs: dict[str, np.ndarray], reward: np.ndarray, info: dict[str, Any],
                actor_out: Any = None) -> None:
        """Call after every ``env.step()`` with what it returned.

        Args:
            obs: the observation it returned (ended arenas already reset).
            reward: ``(B, N)`` team reward.
            info: its info dict (``engage_target``, ``episode_done``, ``battle_won``, ``final_*``).
            actor_out: the agent network's output that chose this step's actions, on the ``(B * N)``
                batch (None: no attention for this state).
        """
        cur = self._cur
        if cur is None:
            return
        a = self.arena
        obs, reward, info = on_host(obs), on_host(reward), on_host(info)
        if actor_out is not None:
            rows = self._agent_rows
            if actor_out.attention is not None:  # the attention the policy used belongs to the state it acted on
                cur.attention[-1] = actor_out.attention[rows].detach().cpu().numpy().astype(np.float32)  # a copy
            self._last_hidden = actor_out.hidden[rows].detach().clone()
        target = np.array(info["engage_target"][a], dtype=np.int64)
        if info["episode_done"][a]:
            final_obs = info["final_obs"]
            snap = {
                "poses": np.array(info["final_poses"][a]),
                "heights": cur.heights[-1],  # not reported: the state before's (one control step earlier)
                "health": np.array(info["final_health"][a]),
                "alive": np.array(info["final_alive"][a]),
                "seen": self._sensed(final_obs),
            }
            if self.critic is not None:
                # env.state()'s `own` is the observation's `own`; info["final_state"]["own"] is taken before the
                # env stores the final observation (one step stale), so use the final observation's
                snap["state_own"] = final_obs["own"][a].copy()
                snap["state_entities"] = info["final_state"]["entities"][a].copy()
            self._append_state(snap, target, float(reward[a, 0]))
            cur.won = bool(info["battle_won"][a])
            if self.actor is not None and self._last_hidden is not None:
                cur.attention[-1] = self._final_attention(final_obs)
            self.episodes.append(self._finish(cur, done=True))
            self._cur = None
            if not self.finished:
                self._last_hidden = None
                self._begin(obs, seed=None)  # the arena is already reset: its next episode starts now
        else:
            self._append_state(self._snapshot(obs), target, float(reward[a, 0]))
        self._last_obs = obs

    def close(self) -> None:
        """Stop recording. An episode still running is kept as a cut episode."""
        if self._cur is not None and self._cur.poses:
            self._cut()
        self._cur = None

    def __enter__(self) -> EpisodeRecorder:
        return self

    def __exit__(self, *exc: Any) -> None:
        self.close()

    # ------------------------------------------------------------ recording
    def _cut(self) -> None:
        """Keep the episode under way as a cut episode (attention at the state it stopped in, too)."""
        assert self._cur is not None
        if self.actor is not None and self._last_hidden is not None and self._last_obs is not None:
            self._cur.attention[-1] = self._final_attention(self._last_obs)
        self.episodes.append(self._finish(self._cur, done=False))
        self._cur = None

    def _sensed(self, obs: dict[str, np.ndarray]) -> np.ndarray:
        """``(R, R)`` bool from the learners' ``entity_mask`` of the arena (opponents' rows False)."""
        seen = np.zeros(self._sense_shape, dtype=bool)
        seen[self._sense_index] = obs["entity_mask"][self.arena].reshape(-1)
        return seen

    def _snapshot(self, obs: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
        """The arena's current state (``obs``: the observation of it)."""
        env, a = self.env, self.arena
        snap = {
            "poses": host(env.robot_poses())[a].copy(),
            "heights": host(env.world.robot_heights())[a].copy(),
            "health": host(env.health)[a].copy(),
            "alive": host(env.alive)[a].copy(),
            "seen": self._sensed(obs),
        }
        if self.critic is not None:
            state = on_host(env.state())
            snap["state_own"], snap["state_entities"] = state["own"][a].copy(), state["entities"][a].copy()
        return snap

    def _begin(self, obs: dict[str, np.ndarray], seed: int | None) -> None:
        env, a = self.env, self.arena
        static = {
            "landmarks": host(env.scenario.landmarks)[a].copy(),  # drawn at the reset, fixed for the episode
            "units": tuple(UNIT_NAMES[u] for u in host(env.units)[a]),
            **{k: host(getattr(env.stats, k))[a].copy()
               for k in ("max_health", "sight", "fov", "weapon_range", "heals")},
        }
        self._cur = _Building(len(self.episodes), seed, static)
        self._append_state(self._snapshot(obs), self._no_target, 0.0)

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

    def _final_attention(self, final_obs: dict[str, np.ndarray]) -> np.ndarray | None:
        import torch

        a = self.arena
        own, ents, mask = (torch.from_numpy(final_obs[k][a]) for k in ("own", "entities", "entity_mask"))
        with torch.inference_mode():
            p = next(self.actor.parameters())
            out = self.actor(own.to(p.device, p.dtype), ents.to(p.device, p.dtype), mask.to(p.device),
                             self._last_hidden.to(p.device, p.dtype))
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


def sensed_nodes(episode: Episode, entity_nodes: np.ndarray, learner: int) -> np.ndarray:
    """``(S, M+1)`` bool: the attention nodes learner ``learner`` senses (node 0, itself, when alive);
    ``entity_nodes`` is ``SceneInfo.entity_nodes``."""
    own = episode.alive[:, learner : learner + 1]
    ents = episode.seen[:, learner][:, entity_nodes[learner]]
    return np.concatenate([own, ents & own], axis=1)


def node_positions(episode: Episode) -> np.ndarray:
    """``(S, R+L, 2)`` x, y of every node: the robots' poses, then the (fixed) landmarks."""
    S = episode.poses.shape[0]
    landmarks = np.broadcast_to(episode.landmarks, (S, *episode.landmarks.shape))
    return np.concatenate([episode.poses[..., :2], landmarks], axis=1)


def team_health_fraction(episode: Episode, team: np.ndarray, which: int) -> np.ndarray:
    """``(S,)`` total health of one team as a fraction of its total max health."""
    sel = team == which
    return episode.health[:, sel].sum(1) / max(float(episode.max_health[sel].sum()), math.ulp(1.0))
