"""The one acting path: observation → actor → distribution → action, and the hidden-state reset.

Rollouts, evaluation and recordings all act through ``act`` so that they cannot drift apart. ``Runner``
is what a training run's acting continues from across iterations (and checkpoints, for exact resume).
"""

from __future__ import annotations

import contextlib
import math
from collections.abc import Iterator
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import torch
from torch import Tensor

from hgap_mj.algos.checkpoint import observation_space
from hgap_mj.env import VecEnv
from hgap_mj.nets import AgentNet, AgentOut, HybridAction, HybridActionDist, build_agent
from hgap_mj.nets.base import episode_keep


def build_actor(model: dict[str, Any], env: VecEnv) -> AgentNet:
    """The shared actor ``model`` (``{"name": ..., <net config key>: value}``) for ``env``'s sizes and features, on
    the CPU (so that every device starts from the same weights)."""
    space = observation_space(env.own_dim, env.num_entities, env.entity_dim)
    return build_agent(model["name"], space, feature_names=env.feature_names(),
                       **{k: v for k, v in model.items() if k != "name"})


@dataclass
class Acted:
    """One acting step for ``B·N`` agents: the net's output, its distribution and the chosen action."""

    out: AgentOut
    dist: HybridActionDist
    action: HybridAction


def net_device(net: torch.nn.Module) -> torch.device:
    """The device of ``net``'s parameters (where its inputs must be)."""
    return next(net.parameters()).device


def on_device(x: np.ndarray | Tensor, device: torch.device) -> Tensor:
    """A host array or a tensor as a tensor on ``device`` (no copy where it already is there: a numpy array on
    the CPU, or an env's tensor on the learner's device)."""
    return torch.as_tensor(x, device=device)


def obs_tensors(obs: dict[str, np.ndarray | Tensor], device: torch.device) -> dict[str, Tensor]:
    """The VecEnv's ``(B, N, ...)`` arrays as ``(B*N, ...)`` tensors on ``device`` (no copy where they are)."""
    return {k: on_device(v, device).flatten(0, 1) for k, v in obs.items()}


def act(actor: AgentNet, obs: dict[str, Tensor], hidden: Tensor, deterministic: bool,
        generator: torch.Generator | None = None) -> Acted:
    """Acts for a ``(B*N, ...)`` batch of observations (``own``, ``entities``, ``entity_mask``, ``engage_mask``).

    ``deterministic`` takes the distribution's mode; otherwise the action is sampled from ``generator``.
    Moves are always valid wheel commands in ``[-1, 1]``.
    """
    out = actor(obs["own"], obs["entities"], obs["entity_mask"], hidden)
    dist = HybridActionDist(out.move_mean, out.move_log_std, out.engage_logits, obs["engage_mask"])
    return Acted(out, dist, dist.mode() if deterministic else dist.sample(generator))


@contextlib.contextmanager
def acting_threads(device: torch.device) -> Iterator[None]:
    """Torch on one thread while an actor on the CPU acts between env steps (elsewhere: no change).

    After a parallel region torch's idle OpenMP workers spin for a while, and the physics threads of the env step
    that follows lose the CPU to them (measured in docs/training_defaults.md). A step's forward is a few ms of
    small per-row ops, which one thread runs about as fast, to the same bits; the updates keep every thread."""
    if device.type != "cpu":
        yield
        return
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        yield
    finally:
        torch.set_num_threads(threads)


def reset_hidden(hidden: Tensor, done: np.ndarray | Tensor, num_agents: int) -> Tensor:
    """Zeroes the ``(B*N, H)`` recurrent state of the arenas whose episode ended (``done (B,)``)."""
    return hidden * episode_keep(on_device(done, hidden.device), num_agents, hidden.dtype)


@dataclass
class RolloutStats:
    """Episode outcomes and timings of one rollout."""

    wins: list[bool] = field(default_factory=list)
    returns: list[float] = field(default_factory=list)
    lengths: list[int] = field(default_factory=list)
    invalid_engagements: int = 0
    physics_faults: int = 0
    env_s: float = 0.0
    inference_s: float = 0.0
    finals: list[tuple[int, np.ndarray, Tensor, Tensor]] = field(default_factory=list)
    """``(t, arena ids, final state own, final state entities)`` of every episode truncated by the time limit
    at step t."""
    faults: list[tuple[int, np.ndarray]] = field(default_factory=list)
    """``(t, arena ids)`` whose physics faulted in step t."""
    scenario_info: dict[str, list[float]] = field(default_factory=dict)
    """The scenario's ``episode_info`` numbers (spread: ``coverage``) at the last step of every ended episode."""

    @classmethod
    def for_env(cls, env: VecEnv) -> RolloutStats:
        """Empty statistics that also collect ``env``'s scenario ``episode_info``."""
        return cls(scenario_info={k: [] for k in env.scenario.episode_info})

    def add_ended(self, info: dict[str, Any], ids: np.ndarray) -> None:
        """Records the outcome of the episodes of arenas ``ids`` that ended in this env step."""
        self.wins += info["battle_won"][ids].tolist()
        self.returns += info["episode_return"][ids].tolist()
        self.lengths += info["episode_length"][ids].tolist()
        for key, values in self.scenario_info.items():
            values += info[key][ids].tolist()

    @classmethod
    def joined(cls, parts: list[RolloutStats], offsets: list[int]) -> RolloutStats:
        """The statistics of one rollout whose arenas were stepped in shards: ``parts[k]`` covers the arenas from
        ``offsets[k]`` on (its arena ids are shifted by that); the time splits are the slowest shard's."""
        out = cls(scenario_info={k: [] for k in parts[0].scenario_info})
        for part, b0 in zip(parts, offsets, strict=True):
            out.wins += part.wins
            out.returns += part.returns
            out.lengths += part.lengths
            out.invalid_engagements += part.invalid_engagements
            out.physics_faults += part.physics_faults
            out.env_s, out.inference_s = max(out.env_s, part.env_s), max(out.inference_s, part.inference_s)
            out.finals += [(t, ids + b0, own, ents) for t, ids, own, ents in part.finals]
            out.faults += [(t, ids + b0) for t, ids in part.faults]
            for k, v in part.scenario_info.items():
                out.scenario_info[k] += v
        return out

    def episode_metrics(self) -> dict[str, float]:
        """The training episodes' win rate, return, length and scenario numbers (``train/coverage``), over every
        episode that ended in the rollout."""
        n = len(self.wins)
        return {"train/win_rate": float(np.mean(self.wins)) if n else math.nan,
                "train/return": float(np.mean(self.returns)) if n else math.nan,
                "train/episode_length": float(np.mean(self.lengths)) if n else math.nan, "train/episodes": n,
                **{f"train/{k}": float(np.mean(v)) if n else math.nan for k, v in self.scenario_info.items()}}

    def iteration_metrics(self, env_steps: int, num_agents: int, seconds: float) -> dict[str, float]:
        """What every algorithm's iteration reports of its rollout: ``episode_metrics``, the invalid-engagement rate
        per agent step, the physics faults, and the iteration's throughput over its ``seconds`` (rollout and
        updates) and the env's share of them."""
        return {**self.episode_metrics(),
                "stats/invalid_engagements": self.invalid_engagements / (env_steps * num_agents),
                "stats/physics_faults": self.physics_faults,
                "perf/sps": env_steps / seconds, "perf/agent_sps": env_steps * num_agents / seconds,
                "perf/env_s": self.env_s}


@dataclass
class Runner:
    """What a rollout continues from: the env (with its running episodes), the last observation,
    the actors' hidden states, which arenas start an episode, and the action-sampling RNG (the last two on the
    learner's device)."""

    env: VecEnv
    obs: dict[str, np.ndarray | Tensor]
    hidden: Tensor
    starts: np.ndarray
    gen: torch.Generator

    @classmethod
    def start(cls, env: VecEnv, actor: AgentNet, seed: int) -> Runner:
        """A run's first state: ``env`` reset and the action RNG (on ``actor``'s device) seeded, both from streams
        derived from ``seed``."""
        env_ss, act_ss = np.random.SeedSequence([seed, 0]).spawn(2)
        env_seed = int(env_ss.generate_state(1, np.uint32)[0])
        act_seed = int(act_ss.generate_state(1, np.uint64)[0] >> np.uint64(1))
        B, N = env.num_envs, env.num_agents
        return cls(env, env.reset(seed=env_seed)[0], actor.initial_state(B * N), np.ones(B, dtype=bool),
                   torch.Generator(net_device(actor)).manual_seed(act_seed))

    def state_dict(self) -> dict[str, Any]:
        """Everything a checkpoint needs to continue exactly (tensors and plain data)."""
        return {"env": to_tensors(self.env.get_state()), "hidden": self.hidden.clone(),
                "starts": torch.from_numpy(self.starts.copy()), "gen": self.gen.get_state()}

    def load_state_dict(self, state: dict[str, Any]) -> None:
        self.obs = self.env.set_state(from_tensors(state["env"]))
        self.hidden = state["hidden"].to(self.hidden.device, copy=True)
        self.starts = state["starts"].numpy().copy()
        self.gen.set_state(state["gen"])


def to_tensors(x: Any) -> Any:
    """numpy arrays to tensors, recursively (``torch.load(weights_only=True)`` reads no numpy objects)."""
    if isinstance(x, dict):
        return {k: to_tensors(v) for k, v in x.items()}
    return torch.from_numpy(x.copy()) if isinstance(x, np.ndarray) else x


def from_tensors(x: Any) -> Any:
    """The inverse of ``to_tensors``."""
    if isinstance(x, dict):
        return {k: from_tensors(v) for k, v in x.items()}
    return x.numpy() if isinstance(x, Tensor) else x
