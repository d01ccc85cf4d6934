"""The actor's and the critic's optimisers, which both algorithms keep, step and checkpoint as a pair."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import torch


@dataclass
class Optimisers:
    """The actor's and the critic's optimiser; checkpoints hold them as ``actor_optim`` and ``critic_optim``."""

    actor: torch.optim.Optimizer
    critic: torch.optim.Optimizer

    @classmethod
    def adam(cls, actor: torch.nn.Module, critic: torch.nn.Module, lr_actor: float, lr_critic: float, eps: float,
             weight_decay: float = 0.0) -> Optimisers:
        """One Adam per net, with its own learning rate."""
        return cls(torch.optim.Adam(actor.parameters(), lr=lr_actor, eps=eps, weight_decay=weight_decay),
                   torch.optim.Adam(critic.parameters(), lr=lr_critic, eps=eps, weight_decay=weight_decay))

    def state_dict(self) -> dict[str, Any]:
        """Both optimisers' states, under the checkpoint's keys."""
        return {"actor_optim": self.actor.state_dict(), "critic_optim": self.critic.state_dict()}

    def load_state_dict(self, state: dict[str, Any]) -> None:
        """Restores ``state_dict()`` (the other keys of ``state`` are ignored)."""
        self.actor.load_state_dict(state["actor_optim"])
        self.critic.load_state_dict(state["critic_optim"])
