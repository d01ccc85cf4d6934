"""Centralised critics over the agent-specific global state.

The global state has the observation's ``own`` / ``entities`` layout with true, unmasked features
of every entity, so the critics take ``(own, entities, entity_mask)`` like the agents (the mask
still removes padded or absent rows).

* ``hgap``: the HGAP entity-graph encoder, then an MLP on ``[τ'[0] ‖ z]``. Node 0's embedding is
  included because the mean ``z`` alone cannot count entities. Invariant to any permutation of
  rows, parameter count independent of ``M``.
* ``mlp``: an MLP over ``[own, flatten(entities), mask]``; depends on ``M``.

Q critics (MADDPG) append each agent's action to its row: ``own_action (B, A)`` to ``own`` and
``entity_actions (B, M, A)`` to ``entities`` (zeros for rows that are not agents).

``JointQCritic`` (MADDPG's) builds those rows itself from the joint action, for every learner's view at
once, so that each row also says which target each ally engaged (``joint_action_rows``).
"""

from __future__ import annotations

import abc
import dataclasses
import functools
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
    hyper_rank: int | None = None
    """None: ``H_tran``'s full output layer (the paper's form); ``r``: its factorised form of rank at most ``r``
    (as ``HGAPConfig.hyper_rank``). The joint-action critic's rows carry the actions too, so its full ``H_tran`` is
    most of MADDPG's update cost."""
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
            own_dim, entity_dim, cfg.embed_dim, cfg.num_layers, cfg.num_heads, cfg.hyper_hidden_dim, cfg.hyper_rank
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


# ============================================================================ MADDPG's joint-action Q critic
def joint_action_dim(entity_dim: int) -> int:
    """``A``, the size of the action block ``joint_action_rows`` appends to every row."""
    return 6 + entity_dim


@functools.cache
def _target_table(num_agents: int, num_entities: int) -> tuple[Tensor, Tensor]:
    """Where each learner and each engagement target sits in every learner's rows, by the observation's slot
    convention (the other learners in index order, then the non-learner entities, the same for everyone).

    Returns:
        ``ally (N, N, M)`` one-hot: learner ``k`` is row ``r`` of learner ``i``'s view (no row for ``k = i``).
        ``target (N, N, M, M+1)`` one-hot: row ``j`` of learner ``k`` is row ``r`` of learner ``i``'s view,
        ``r = M`` meaning learner ``i`` itself.
    """
    n, m = num_agents, num_entities
    ally = torch.zeros(n, n, m)
    target = torch.zeros(n, n, m, m + 1)
    for i in range(n):
        for k in range(n):
            if k != i:
                ally[i, k, k if k < i else k - 1] = 1.0
            for j in range(m):
                if j < n - 1:  # learner e, seen by i as itself or as one of its ally rows
                    e = j if j < k else j + 1
                    target[i, k, j, m if e == i else (e if e < i else e - 1)] = 1.0
                else:  # an enemy or landmark: the same row for every learner
                    target[i, k, j, j] = 1.0
    return ally, target


def joint_action_rows(entities: Tensor, move: Tensor, engage: Tensor) -> tuple[Tensor, Tensor]:
    """Every learner's view of the joint action, as features of its own row and of its entity rows.

    Learner ``k``'s block, seen by learner ``i``: ``[move (2), fire, targets_i, target_row (d_ent)]``, where
    ``target_row`` is the state row (in ``i``'s view) of the entity ``k`` engages, so ``i`` knows *which*
    target each ally engaged by its features, whatever the row order; ``targets_i`` flags ``k`` engaging
    ``i`` itself (a heal). Each row then gets ``[engaged_by_i, engaged_by_count / N]``. The blocks join the
    rows of the learners they belong to (``i``'s own block joins its own features); non-learner rows get
    zeros there and only the engagement summary. Every feature is a sum over one-hot selections, so it is
    differentiable in ``engage`` (straight-through Gumbel-softmax) and permutation-equivariant over rows.

    Args:
        entities: ``(B, N, M, d_ent)`` state rows of each learner's view.
        move: ``(B, N, N, 2)``: ``[b, i, k]`` is learner ``k``'s move in learner ``i``'s view (the views may
            differ in what carries gradient, not in value).
        engage: ``(B, N, N, M+1)``: one-hot (or soft) engagement of learner ``k`` in its own options.

    Returns:
        ``own_action (B, N, A)`` and ``entity_actions (B, N, M, A)``, ``A = joint_action_dim(d_ent)``.
    """
    B, N, M, _ = entities.shape
    ally, target = (t.to(entities) for t in _target_table(N, M))
    p = torch.einsum("bikj,ikjr->bikr", engage[..., 1:], target)  # (B, N, N, M+1): k's target in i's rows
    fire = 1.0 - engage[..., :1]
    target_row = torch.einsum("bikr,bird->bikd", p[..., :M], entities)
    block = torch.cat([move, fire, p[..., M:], target_row], dim=-1)  # (B, N, N, 4 + d_ent)
    eye = torch.eye(N, dtype=entities.dtype, device=entities.device)
    by_me = torch.einsum("bikr,ik->bir", p, eye)  # (B, N, M+1)
    count = p.sum(2) / N
    summary = torch.stack([by_me, count], dim=-1)  # (B, N, M+1, 2)
    own_block = torch.einsum("bikd,ik->bid", block, eye)
    rows_block = torch.einsum("bikd,ikr->bird", block, ally)
    own_action = torch.cat([own_block, torch.zeros_like(summary[:, :, M, :1]), summary[:, :, M, 1:]], dim=-1)
    entity_actions = torch.cat([rows_block, summary[:, :, :M]], dim=-1)
    return own_action, entity_actions


class JointQCritic(Critic):
    """MADDPG's centralised ``Q_i(s_i, a_1..a_N)`` for every learner ``i`` at once, PI over allies and enemies.

    The joint action joins the agent-specific state's rows (``joint_action_rows``), and the HGAP encoder
    runs on the result: a critic that sees which target each ally engaged, with parameters independent
    of ``N`` and ``M``. Its config is the value critic's (``critic=hgap`` sets both).
    """

    name = "hgap"
    config_cls = HGAPCriticConfig

    def __init__(self, dims: ObsDims, cfg: HGAPCriticConfig) -> None:
        super().__init__(dims, cfg)
        a = joint_action_dim(dims.entity_dim)
        self.core = _HGAPCriticCore(dims.own_dim + a, dims.entity_dim + a, cfg)

    def forward(self, own: Tensor, entities: Tensor, entity_mask: Tensor, move: Tensor, engage: Tensor) -> Tensor:
        """Q-values of ``B`` joint states and actions, one per learner's view.

        Args:
            own: ``(B, N, d_own)`` each learner's own features.
            entities: ``(B, N, M, d_ent)`` the true rows of its view.
            entity_mask: ``(B, N, M)`` bool, false for rows to ignore (padding).
            move: ``(B, N, N, 2)`` or ``(B, N, 2)`` (the same joint action in every view); see ``joint_action_rows``.
            engage: ``(B, N, N, M+1)`` or ``(B, N, M+1)``, one-hot or soft.

        Returns:
            ``(B, N)`` Q-values.

        Raises:
            ValueError: On a shape mismatch.
        """
        B, N, M = entity_mask.shape
        if move.shape == (B, N, 2) and engage.shape == (B, N, M + 1):
            move, engage = move.unsqueeze(1).expand(B, N, N, 2), engage.unsqueeze(1).expand(B, N, N, M + 1)
        if move.shape != (B, N, N, 2) or engage.shape != (B, N, N, M + 1):
            raise ValueError(f"move, engage: expected shapes {(B, N, N, 2)}, {(B, N, N, M + 1)}, got "
                             f"{tuple(move.shape)}, {tuple(engage.shape)}")
        check_entity_inputs(self.dims, own.flatten(0, 1), entities.flatten(0, 1), entity_mask.flatten(0, 1))
        own_action, entity_actions = joint_action_rows(entities, move, engage)
        rows, mask = _masked(torch.cat([entities, entity_actions], dim=-1).flatten(0, 1), entity_mask.flatten(0, 1))
        return self.core(torch.cat([own, own_action], dim=-1).flatten(0, 1), rows, mask).view(B, N)
