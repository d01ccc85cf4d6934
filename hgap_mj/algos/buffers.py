"""Rollout storage, GAE, and the chunked recurrent minibatch layout.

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

import numpy as np
import torch
from torch import Tensor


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
