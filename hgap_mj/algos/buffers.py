"""Where samples go: MAPPO's rollout (with GAE and the chunked recurrent minibatch layout) and MADDPG's replay
of sequences; each is a ``collector.Sink``.

Shapes: ``T`` steps per rollout, ``B`` arenas, ``N`` agents, ``M`` entity rows, ``H`` hidden size,
``L`` chunk length (``T % L == 0``), ``K = T // L`` chunks per arena, ``U = K * B`` chunk units.

A *chunk unit* is ``L`` consecutive steps of one arena with all its ``N`` agents: minibatches are
sets of whole units, so every sequence in a minibatch is contiguous in time and the agents of an
arena stay together ("split by env", CleanRL's ``ppo_atari_lstm``). Each unit starts from the actor
hidden state recorded during the rollout, and the state is reset to zero at every episode start
inside the unit (MAPPO's ``data_chunk_length`` scheme).
"""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass, fields
from typing import Any

import numpy as np
import torch
from torch import Tensor

from hgap_mj.algos.acting import Acted, obs_tensors, on_device

ACTOR_INPUTS = ("own", "entities", "entity_mask", "engage_mask")
"""The observation fields the actor acts on."""


@dataclass
class Rollout:
    """Preallocated ``(T, B, ...)`` storage of one rollout; every field is a tensor.

    Attributes:
        own: ``(T, B, N, d_own)`` observed own features at step ``t``.
        entities: ``(T, B, N, M, d_ent)`` observed entity rows.
        entity_mask: ``(T, B, N, M)`` bool, sensed rows.
        engage_mask: ``(T, B, N, M+1)`` bool, allowed engagements (used in sampling and training).
        active: ``(T, B, N)`` bool, the agent was alive when it acted (dead agents' loss is masked).
        starts: ``(T, B)`` bool, step ``t`` is the first step of an episode (hidden state reset).
        hidden: ``(T, B, N, H)`` actor hidden state fed into step ``t``.
        move: ``(T, B, N, 2)`` pre-squash move sample (the env was given its tanh).
        engage: ``(T, B, N)`` int64 engagement option.
        logp: ``(T, B, N)`` log-probability of the joint (move, engage) sample under the behaviour policy.
        reward: ``(T, B, N)`` reward of step ``t``.
        done: ``(T, B)`` bool, the episode ended with step ``t`` (terminated or truncated).
        terminated: ``(T, B)`` bool, it ended by termination (no bootstrap).
        state_own: ``(T+1, B, N, d_own)`` agent-specific global state at step ``t`` (index ``T``:
            the state after the last step, for the bootstrap).
        state_entities: ``(T+1, B, N, M, d_ent)`` true entity rows of the global state.
        values: ``(T, B, N)`` normalised critic outputs at step ``t`` (filled after the rollout).
        advantages: ``(T, B, N)`` GAE advantages (filled after the rollout).
        returns: ``(T, B, N)`` value targets ``advantages + denormalised values``.
    """

    own: Tensor
    entities: Tensor
    entity_mask: Tensor
    engage_mask: Tensor
    active: Tensor
    starts: Tensor
    hidden: Tensor
    move: Tensor
    engage: Tensor
    logp: Tensor
    reward: Tensor
    done: Tensor
    terminated: Tensor
    state_own: Tensor
    state_entities: Tensor
    values: Tensor
    advantages: Tensor
    returns: Tensor

    @classmethod
    def allocate(cls, T: int, B: int, N: int, M: int, own_dim: int, entity_dim: int, hidden_dim: int,
                 device: torch.device | str = "cpu") -> Rollout:
        """Zero-filled storage for ``T`` steps of ``B`` arenas on ``device``."""
        f32, b = torch.float32, torch.bool
        with torch.device(device):  # the default device of the factories below
            return cls(
                own=torch.zeros(T, B, N, own_dim, dtype=f32),
                entities=torch.zeros(T, B, N, M, entity_dim, dtype=f32),
                entity_mask=torch.zeros(T, B, N, M, dtype=b),
                engage_mask=torch.zeros(T, B, N, M + 1, dtype=b),
                active=torch.zeros(T, B, N, dtype=b),
                starts=torch.zeros(T, B, dtype=b),
                hidden=torch.zeros(T, B, N, hidden_dim, dtype=f32),
                move=torch.zeros(T, B, N, 2, dtype=f32),
                engage=torch.zeros(T, B, N, dtype=torch.int64),
                logp=torch.zeros(T, B, N, dtype=f32),
                reward=torch.zeros(T, B, N, dtype=f32),
                done=torch.zeros(T, B, dtype=b),
                terminated=torch.zeros(T, B, dtype=b),
                state_own=torch.zeros(T + 1, B, N, own_dim, dtype=f32),
                state_entities=torch.zeros(T + 1, B, N, M, entity_dim, dtype=f32),
                values=torch.zeros(T, B, N, dtype=f32),
                advantages=torch.zeros(T, B, N, dtype=f32),
                returns=torch.zeros(T, B, N, dtype=f32),
            )

    @property
    def length(self) -> int:
        """``T``."""
        return self.own.shape[0]

    # ---- a collector.Sink: MAPPO's rollout, step t at index t
    @property
    def device(self) -> torch.device:
        return self.own.device

    def observed(self, t: int, obs: dict[str, Any], state: dict[str, Any], hidden: Tensor,
                 starts: np.ndarray) -> dict[str, Tensor]:
        for key in ACTOR_INPUTS:
            getattr(self, key)[t] = torch.as_tensor(obs[key])
        self.active[t] = torch.as_tensor(obs["alive"])
        self.starts[t] = torch.as_tensor(starts)
        self.state_own[t] = torch.as_tensor(state["own"])
        self.state_entities[t] = torch.as_tensor(state["entities"])
        self.hidden[t] = hidden.view(*self.own.shape[1:3], -1)
        return {k: getattr(self, k)[t].flatten(0, 1) for k in ACTOR_INPUTS}

    def acted(self, t: int, acted: Acted, move: Tensor, engage: Tensor) -> None:
        action = acted.action
        self.logp[t] = acted.dist.log_prob(action.move_raw, action.engage).total.view(engage.shape)
        self.move[t] = action.move_raw.view(move.shape)
        self.engage[t] = engage

    def stepped(self, t: int, reward: Any, done: np.ndarray, terminated: np.ndarray, faulted: np.ndarray) -> None:
        self.reward[t] = torch.as_tensor(reward)
        self.done[t] = torch.as_tensor(done)
        self.terminated[t] = torch.as_tensor(terminated)
        if faulted.any():
            self.active[t, torch.as_tensor(faulted, device=self.device)] = False

    def ended(self, t: int, obs: dict[str, Any], state: dict[str, Any], hidden: Tensor, starts: np.ndarray) -> None:
        self.state_own[t] = torch.as_tensor(state["own"])
        self.state_entities[t] = torch.as_tensor(state["entities"])

    def chunks(self, chunk_length: int) -> dict[str, Tensor]:
        """Every per-step field in the chunk layout ``(U, L, B-less ...)``; see ``chunk_view``.

        The ``(T+1)``-long state fields are cut to their first ``T`` steps.
        """
        out = {}
        for f in fields(self):
            x = getattr(self, f.name)[: self.length]
            out[f.name] = chunk_view(x, chunk_length)
        return out


def compute_gae(
    rewards: Tensor, values: Tensor, next_values: Tensor, dones: Tensor, gamma: float, lam: float
) -> tuple[Tensor, Tensor]:
    """Generalised advantage estimation over a rollout with episode boundaries inside it.

    ``next_values[t]`` is the value of the state *after* step ``t``: ``V(s_{t+1})`` inside an
    episode, ``V(final state)`` when the episode was truncated at ``t`` (time limit: bootstrap), and
    0 when it terminated at ``t``. ``dones[t]`` cuts the advantage trace between episodes.

    ``δ_t = r_t + γ·next_values[t] − V_t``, ``A_t = δ_t + γλ(1 − done_t)·A_{t+1}``, ``R_t = A_t + V_t``.

    Args:
        rewards: ``(T, ...)``.
        values: ``(T, ...)`` denormalised ``V(s_t)``.
        next_values: ``(T, ...)`` as above.
        dones: ``(T, ...)`` bool or float, broadcastable to ``rewards``.
        gamma: Discount.
        lam: GAE λ.

    Returns:
        ``advantages (T, ...)`` and ``returns (T, ...)``.
    """
    dones = dones.to(torch.bool)
    advantages = torch.zeros_like(rewards)
    last = torch.zeros_like(rewards[0])
    for t in reversed(range(rewards.shape[0])):
        delta = rewards[t] + gamma * next_values[t] - values[t]
        # where (not a product with 1 - done): a trace is cut even if the next episode's values are not finite
        last = delta + torch.where(dones[t], 0.0, gamma * lam * last)
        advantages[t] = last
    return advantages, advantages + values


def chunk_view(x: Tensor, chunk_length: int) -> Tensor:
    """``(T, B, ...) -> (U, L, ...)``: unit ``u = k·B + b`` holds steps ``kL .. kL+L-1`` of arena ``b``.

    Raises:
        ValueError: If ``T`` is not a multiple of ``L``.
    """
    T, B = x.shape[:2]
    if T % chunk_length:
        raise ValueError(f"rollout length {T} is not a multiple of chunk_length {chunk_length}")
    K = T // chunk_length
    return x.reshape(K, chunk_length, B, *x.shape[2:]).transpose(1, 2).reshape(K * B, chunk_length, *x.shape[2:])


def minibatch_units(num_units: int, num_minibatches: int, rng: np.random.Generator) -> Iterator[np.ndarray]:
    """Yields a random partition of ``range(num_units)`` into ``num_minibatches`` near-equal parts."""
    perm = rng.permutation(num_units)
    yield from np.array_split(perm, min(num_minibatches, num_units))


@dataclass
class Sequences:
    """``C`` sequences of ``S = burn_in + L`` steps (``C = B`` while collecting, the capacity in the buffer).

    Attributes:
        own: ``(C, S+1, N, d_own)`` own features (observation and state alike); index ``S``: after the last step.
        entities: ``(C, S+1, N, M, d_ent)`` true state rows; the observation is ``entities · entity_mask``.
        entity_mask: ``(C, S+1, N, M)`` bool, sensed rows.
        engage_mask: ``(C, S+1, N, M+1)`` bool, allowed engagements.
        starts: ``(C, S+1)`` bool, the step starts an episode (the actor's hidden state is reset before it).
        hidden: ``(C, S+1, N, H)`` actor hidden state fed into each step (training uses index 0).
        active: ``(C, S+1, N)`` bool, alive when acting (and the step's physics did not fault).
        move: ``(C, S, N, 2)`` executed wheel commands (noise included).
        engage: ``(C, S, N)`` int64 executed engagement options.
        reward: ``(C, S)`` team reward.
        terminated: ``(C, S)`` bool, the episode ended by termination with this step (target ``r``).
        truncated: ``(C, S)`` bool, it ended otherwise (time limit, fault): no target, masked.
    """

    own: Tensor
    entities: Tensor
    entity_mask: Tensor
    engage_mask: Tensor
    starts: Tensor
    hidden: Tensor
    active: Tensor
    move: Tensor
    engage: Tensor
    reward: Tensor
    terminated: Tensor
    truncated: Tensor

    @classmethod
    def allocate(cls, C: int, S: int, N: int, M: int, own_dim: int, entity_dim: int, hidden_dim: int,
                 device: torch.device | str = "cpu") -> Sequences:
        """Zero-filled storage on ``device``."""
        f32, b = torch.float32, torch.bool
        with torch.device(device):  # the default device of the factories below
            return cls(
                own=torch.zeros(C, S + 1, N, own_dim, dtype=f32),
                entities=torch.zeros(C, S + 1, N, M, entity_dim, dtype=f32),
                entity_mask=torch.zeros(C, S + 1, N, M, dtype=b), engage_mask=torch.zeros(C, S + 1, N, M + 1, dtype=b),
                starts=torch.zeros(C, S + 1, dtype=b), hidden=torch.zeros(C, S + 1, N, hidden_dim, dtype=f32),
                active=torch.zeros(C, S + 1, N, dtype=b), move=torch.zeros(C, S, N, 2, dtype=f32),
                engage=torch.zeros(C, S, N, dtype=torch.int64), reward=torch.zeros(C, S, dtype=f32),
                terminated=torch.zeros(C, S, dtype=b), truncated=torch.zeros(C, S, dtype=b),
            )

    def tensors(self) -> dict[str, Tensor]:
        """The fields by name."""
        return {f.name: getattr(self, f.name) for f in fields(self)}

    @property
    def nbytes(self) -> int:
        """Memory held."""
        return sum(t.numel() * t.element_size() for t in self.tensors().values())

    # ---- a collector.Sink: MADDPG's sequences, step t at index t (burn_in .. S-1, then S)
    @property
    def device(self) -> torch.device:
        return self.own.device

    def observed(self, t: int, obs: dict[str, Any], state: dict[str, Any], hidden: Tensor,
                 starts: np.ndarray) -> dict[str, Tensor]:
        state_rows = torch.as_tensor(state["entities"])
        sensed = torch.as_tensor(obs["entity_mask"])
        if not torch.equal(torch.as_tensor(obs["entities"]), state_rows * sensed.unsqueeze(-1)):
            raise RuntimeError("the observation's entity rows are not the state's rows times the sensing mask; "
                               "the replay buffer relies on that to store only the state")
        self.own[:, t] = torch.as_tensor(obs["own"])
        self.entities[:, t] = state_rows
        self.entity_mask[:, t] = sensed
        self.engage_mask[:, t] = torch.as_tensor(obs["engage_mask"])
        self.starts[:, t] = torch.as_tensor(starts)
        self.hidden[:, t] = hidden.view(self.own.shape[0], self.own.shape[2], -1)
        self.active[:, t] = torch.as_tensor(obs["alive"])
        return obs_tensors(obs, self.device)

    def acted(self, t: int, acted: Acted, move: Tensor, engage: Tensor) -> None:
        self.move[:, t] = move
        self.engage[:, t] = engage

    def stepped(self, t: int, reward: Any, done: np.ndarray, terminated: np.ndarray, faulted: np.ndarray) -> None:
        self.reward[:, t] = torch.as_tensor(reward[:, 0])
        self.terminated[:, t] = torch.as_tensor(terminated)
        self.truncated[:, t] = torch.as_tensor(done & ~terminated)
        self.active[torch.as_tensor(faulted, device=self.device), t] = False

    def ended(self, t: int, obs: dict[str, Any], state: dict[str, Any], hidden: Tensor, starts: np.ndarray) -> None:
        self.observed(t, obs, state, hidden, starts)

    def shift(self, steps: int) -> None:
        """Moves the last ``burn_in`` steps (and the observation after them) to the front, as the burn-in of the
        next rollout's sequences (``steps`` = L)."""
        for t in self.tensors().values():
            t[:, : t.shape[1] - steps] = t[:, steps:].clone()


class SequenceReplay:
    """A ring buffer of ``capacity`` sequences (``Sequences`` layout), sampled uniformly, on ``like``'s device.

    Args:
        capacity: Sequences held; the oldest are overwritten.
        like: Sequences of one rollout, whose shapes (less the first dim) it takes.
    """

    def __init__(self, capacity: int, like: Sequences) -> None:
        self.data = Sequences(**{k: v.new_zeros((capacity, *v.shape[1:])) for k, v in like.tensors().items()})
        self.capacity, self.size, self.next = capacity, 0, 0

    def add(self, seqs: Sequences) -> None:
        """Copies ``seqs`` (all ``B``) in, overwriting the oldest."""
        n = seqs.own.shape[0]
        idx = (self.next + torch.arange(n, device=self.data.own.device)) % self.capacity
        for k, v in seqs.tensors().items():
            getattr(self.data, k)[idx] = v
        self.next = (self.next + n) % self.capacity
        self.size = min(self.size + n, self.capacity)

    def sample(self, batch: int, rng: np.random.Generator) -> dict[str, Tensor]:
        """``batch`` sequences drawn uniformly with replacement, as a dict of ``(batch, ...)`` tensors."""
        idx = on_device(rng.integers(0, self.size, batch), self.data.own.device)
        return {k: v[idx] for k, v in self.data.tensors().items()}
