"""The one acting path: observation → actor → distribution → action, and the hidden-state reset.

Rollouts, evaluation and recordings all act through ``act`` so that they cannot drift apart.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch
from torch import Tensor

from hgap_mj.nets import AgentNet, AgentOut, HybridAction, HybridActionDist
from hgap_mj.nets.base import episode_keep


@dataclass
class Acted:
    """One acting step for ``B·N`` agents: the net's output, its distribution and the chosen action."""

    out: AgentOut
    dist: HybridActionDist
    action: HybridAction


def obs_tensors(obs: dict[str, np.ndarray]) -> dict[str, Tensor]:
    """The VecEnv's ``(B, N, ...)`` arrays as ``(B*N, ...)`` tensors (no copy)."""
    return {k: torch.from_numpy(v).flatten(0, 1) for k, v in obs.items()}


def act(actor: AgentNet, obs: dict[str, Tensor], hidden: Tensor, deterministic: bool,
        generator: torch.Generator | None = None) -> Acted:
    """Acts for a ``(B*N, ...)`` batch of observations (``own``, ``entities``, ``entity_mask``, ``engage_mask``).

    ``deterministic`` takes the distribution's mode; otherwise the action is sampled from ``generator``.
    Moves are always valid wheel commands in ``[-1, 1]``.
    """
    out = actor(obs["own"], obs["entities"], obs["entity_mask"], hidden)
    dist = HybridActionDist(out.move_mean, out.move_log_std, out.engage_logits, obs["engage_mask"])
    return Acted(out, dist, dist.mode() if deterministic else dist.sample(generator))


def reset_hidden(hidden: Tensor, done: np.ndarray, num_agents: int) -> Tensor:
    """Zeroes the ``(B*N, H)`` recurrent state of the arenas whose episode ended (``done (B,)``)."""
    return hidden * episode_keep(torch.from_numpy(done), num_agents, hidden.dtype)
