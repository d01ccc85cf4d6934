"""The actor's and the critic's optimisers, which both algorithms keep, step and checkpoint as a pair."""

from __future__ import annotations

from dataclasses import dataclass

import torch


@dataclass
class Optimisers:
    actor: torch.optim.Optimizer
    critic: torch.optim.Optimizer

    @classmethod
    def adam(cls, actor: torch.nn.Module, critic: torch.nn.Module, lr_actor: float, lr_critic: float, eps: float,
             weight_decay: float = 0.0) -> Optimisers:
        """One Adam per net, with its own learning rate."""
        return cls(torch.optim.Adam(actor.parameters(), lr=lr_actor, eps=eps, weight_decay=weight_decay),
                   torch.optim.Adam(critic.parameters(), lr=lr_critic, eps=eps, weight_decay=weight_decay))
