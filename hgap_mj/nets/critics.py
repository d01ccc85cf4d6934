"""Centralised critics over the agent-specific global state (DESIGN §4, "Critics").

The global state has the observation's ``own`` / ``entities`` layout with true, unmasked features
of every entity, so the critics take ``(own, entities, entity_mask)`` like the agents (the mask
still removes padded or absent rows).

* ``hgap``: the HGAP entity-graph encoder, then an MLP on ``[τ'[0] ‖ z]``. Node 0's embedding is
  included because the mean ``z`` alone cannot count entities. Invariant to any permutation of
  rows, parameter count independent of ``M``.
* ``mlp``: an MLP over ``[own, flatten(entities), mask]``; depends on ``M``.

Q critics (MADDPG) append each agent's action to its row: ``own_action (B, A)`` to ``own`` and
``entity_actions (B, M, A)`` to ``entities`` (zeros for rows that are not agents).
"""

from __future__ import annotations

import abc
import dataclasses
from dataclasses import dataclass
from typing import Any, ClassVar

import torch
from torch import Tensor, nn

from hgap_mj.nets.base import NetConfig, ObsDims, check_entity_inputs, check_feature_names
from hgap_mj.nets.graph_attention import EntityGraphEncoder
from hgap_mj.nets.layers import VALUE_HEAD_GAIN, mlp


@dataclass
class HGAPCriticConfig(NetConfig):
    """HGAP-critic hyperparameters."""

    embed_dim: int = 64
    """``e``, size of the entity embeddings."""
    num_layers: int = 1
    """Hyper-GATv2 relation layers."""
    num_heads: int = 1
    """Attention heads per layer."""
    hyper_hidden_dim: int = 16
    """Hidden width of ``H_tran`` and ``H_atten`` (as the HGAP agent)."""
    hidden_dim: int = 128
    """Width of the value MLP."""


@dataclass
class MLPCriticConfig(NetConfig):
    """MLP-critic hyperparameters."""

    hidden_dim: int = 128
    """Width of the hidden layers."""
    num_layers: int = 2
    """Number of hidden layers."""


@dataclass
class _QActionConfig:
    """The field a Q critic adds to its value-critic config (mixed in first, so its check runs first)."""

    action_dim: int | None = None
    """``A``, the action size appended to each row. Required."""

    def __post_init__(self) -> None:
        if self.action_dim is None:
            raise ValueError(
                "a Q critic needs cfg action_dim (A, the per-agent action size, e.g. 3 = move 2 + engage flag)"
            )
        super().__post_init__()  # type: ignore[misc]


@dataclass
class HGAPQCriticConfig(_QActionConfig, HGAPCriticConfig):
    """HGAP Q-critic hyperparameters."""


@dataclass
class MLPQCriticConfig(_QActionConfig, MLPCriticConfig):
    """MLP Q-critic hyperparameters."""


class Critic(nn.Module, abc.ABC):
    """Base of the critics: ``name``, ``config`` and observation sizes.

    Args:
        dims: Sizes of the global-state space.
        cfg: The critic's config dataclass.
    """

    name: ClassVar[str]
    config_cls: ClassVar[type[NetConfig]]

    def __init__(self, dims: ObsDims, cfg: NetConfig) -> None:
        super().__init__()
        check_feature_names(cfg.feature_names, dims)
        self.dims = dims
        self.cfg = cfg

    @property
    def config(self) -> dict[str, Any]:
        """The hyperparameters as a plain dict (rebuilds the critic with its builder)."""
        return dataclasses.asdict(self.cfg)


def _masked(entities: Tensor, entity_mask: Tensor) -> tuple[Tensor, Tensor]:
    mask = entity_mask.to(torch.bool)
    return entities * mask.unsqueeze(-1).to(entities.dtype), mask


class _HGAPCriticCore(nn.Module):
    """Encoder plus value MLP on ``[τ'[0] ‖ z]``: ``(own, entities, mask) -> (B,)``."""

    def __init__(self, own_dim: int, entity_dim: int, cfg: HGAPCriticConfig) -> None:
        super().__init__()
        self.encoder = EntityGraphEncoder(
            own_dim, entity_dim, cfg.embed_dim, cfg.num_layers, cfg.num_heads, cfg.hyper_hidden_dim
        )
        self.head = mlp(
            [2 * cfg.embed_dim, cfg.hidden_dim, cfg.hidden_dim, 1], out_gain=VALUE_HEAD_GAIN, activate_last=False
        )

    def forward(self, own: Tensor, entities: Tensor, mask: Tensor) -> Tensor:
        graph = self.encoder(own, entities, mask)
        return self.head(torch.cat([graph.nodes[:, 0], graph.pooled], dim=-1)).squeeze(-1)


class _MLPCriticCore(nn.Module):
    """MLP over ``[own, flatten(entities), mask]``: ``(own, entities, mask) -> (B,)``."""

    def __init__(self, own_dim: int, entity_dim: int, num_entities: int, cfg: MLPCriticConfig) -> None:
        super().__init__()
        self.num_entities = num_entities
        in_dim = own_dim + num_entities * (entity_dim + 1)
        self.net = mlp(
            [in_dim] + [cfg.hidden_dim] * cfg.num_layers + [1], out_gain=VALUE_HEAD_GAIN, activate_last=False
        )

    def forward(self, own: Tensor, entities: Tensor, mask: Tensor) -> Tensor:
        if entities.shape[1] != self.num_entities:
            raise ValueError(f"mlp critic was built for M={self.num_entities} entity rows, got {entities.shape[1]}")
        return self.net(torch.cat([own, entities.flatten(1), mask.to(own.dtype)], dim=-1)).squeeze(-1)


class ValueCritic(Critic):
    """State-value critic ``V(own, entities, entity_mask) -> (B,)``."""

    core: nn.Module

    def forward(self, own: Tensor, entities: Tensor, entity_mask: Tensor) -> Tensor:
        """Values of a batch of agent-specific global states.

        Args:
            own: ``(B, d_own)``.
            entities: ``(B, M, d_ent)`` true features of all entities.
            entity_mask: ``(B, M)`` bool, false for rows to ignore.

        Returns:
            ``(B,)`` values.
        """
        check_entity_inputs(self.dims, own, entities, entity_mask)
        entities, mask = _masked(entities, entity_mask)
        return self.core(own, entities, mask)


class QCritic(Critic):
    """Action-value critic ``Q(own, entities, entity_mask, own_action, entity_actions) -> (B,)``."""

    core: nn.Module

    def forward(
        self, own: Tensor, entities: Tensor, entity_mask: Tensor, own_action: Tensor, entity_actions: Tensor
    ) -> Tensor:
        """Q-values of a batch of global states and joint actions.

        Args:
            own: ``(B, d_own)``.
            entities: ``(B, M, d_ent)``.
            entity_mask: ``(B, M)`` bool.
            own_action: ``(B, A)`` this agent's action.
            entity_actions: ``(B, M, A)`` each row's action (zeros for non-agents).

        Returns:
            ``(B,)`` Q-values.

        Raises:
            ValueError: On a shape mismatch.
        """
        check_entity_inputs(self.dims, own, entities, entity_mask)
        a = self.cfg.action_dim  # type: ignore[attr-defined]
        if own_action.shape != (own.shape[0], a):
            raise ValueError(f"own_action: expected shape {(own.shape[0], a)}, got {tuple(own_action.shape)}")
        if entity_actions.shape != (*entities.shape[:2], a):
            raise ValueError(
                f"entity_actions: expected shape {(*entities.shape[:2], a)}, got {tuple(entity_actions.shape)}"
            )
        rows, mask = _masked(torch.cat([entities, entity_actions], dim=-1), entity_mask)
        return self.core(torch.cat([own, own_action], dim=-1), rows, mask)


class HGAPValueCritic(ValueCritic):
    """HGAP-encoder value critic (PI, any ``M``)."""

    name = "hgap"
    config_cls = HGAPCriticConfig

    def __init__(self, dims: ObsDims, cfg: HGAPCriticConfig) -> None:
        super().__init__(dims, cfg)
        self.core = _HGAPCriticCore(dims.own_dim, dims.entity_dim, cfg)


class MLPValueCritic(ValueCritic):
    """Flattening MLP value critic (fixed ``M``)."""

    name = "mlp"
    config_cls = MLPCriticConfig

    def __init__(self, dims: ObsDims, cfg: MLPCriticConfig) -> None:
        super().__init__(dims, cfg)
        self.core = _MLPCriticCore(dims.own_dim, dims.entity_dim, dims.num_entities, cfg)


class HGAPQCritic(QCritic):
    """HGAP-encoder Q critic; actions join their rows (PI, any ``M``)."""

    name = "hgap"
    config_cls = HGAPQCriticConfig

    def __init__(self, dims: ObsDims, cfg: HGAPQCriticConfig) -> None:
        super().__init__(dims, cfg)
        a: int = cfg.action_dim  # type: ignore[assignment]  # validated by the config
        self.core = _HGAPCriticCore(dims.own_dim + a, dims.entity_dim + a, cfg)


class MLPQCritic(QCritic):
    """Flattening MLP Q critic (fixed ``M``)."""

    name = "mlp"
    config_cls = MLPQCriticConfig

    def __init__(self, dims: ObsDims, cfg: MLPQCriticConfig) -> None:
        super().__init__(dims, cfg)
        a: int = cfg.action_dim  # type: ignore[assignment]  # validated by the config
        self.core = _MLPCriticCore(dims.own_dim + a, dims.entity_dim + a, dims.num_entities, cfg)
