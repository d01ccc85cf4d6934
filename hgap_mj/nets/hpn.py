"""``hpn``: hyper policy network after pymarl3's HPN (Hao et al. 2023), in this project's interface.

Entity *type* is the team one-hot (``team_ally``, ``team_enemy``, ``team_landmark``), looked up by
name in ``feature_names["entities"]``. Each type has its own input hypernetwork (generating a
per-entity weight matrix, summed over entities: permutation-invariant input) and its own output
hypernetwork (generating the per-entity engagement weights from the entity's features:
permutation-equivariant output). Unit type is not a separate type: it stays in the features the
hypernetworks read, so units still get different weights, while the number of hypernetworks
(and parameters) stays fixed at three whatever the unit mix.
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from dataclasses import dataclass

import torch
from torch import Tensor, nn

from hgap_mj.nets.base import AgentConfig, AgentNet, AgentOut, EgoHeads, Encoded, ObsDims, with_none_logit
from hgap_mj.nets.layers import POLICY_HEAD_GAIN, HyperLinear, Hypernet, orthogonal_gru_cell, orthogonal_linear

TEAM_COLUMNS = ("team_ally", "team_enemy", "team_landmark")
"""Entity columns whose one-hot defines HPN's entity type."""


@dataclass
class HPNConfig(AgentConfig):
    """HPN hyperparameters. ``feature_names`` is required."""

    hyper_hidden_dim: int = 64
    """Hidden width of the input and output hypernetworks (pymarl3's ``hpn_hyper_dim``)."""
    num_heads: int = 1
    """Hypernetwork heads, merged by a learned softmax over heads (pymarl3's ``Merger``)."""


def team_columns(feature_names: dict[str, list[str]] | None) -> list[int]:
    """Indices of ``TEAM_COLUMNS`` in ``feature_names["entities"]``.

    Raises:
        ValueError: If feature names are missing or lack a team column.
    """
    if feature_names is None or "entities" not in feature_names:
        raise ValueError(
            "hpn needs cfg feature_names={'own': [...], 'entities': [...]} (env.feature_names()) "
            f"to find the entity type columns {list(TEAM_COLUMNS)}"
        )
    names = list(feature_names["entities"])
    missing = [c for c in TEAM_COLUMNS if c not in names]
    if missing:
        raise ValueError(f"hpn: feature_names['entities'] lacks type column(s) {missing}; got {names}")
    return [names.index(c) for c in TEAM_COLUMNS]


class HeadMerger(nn.Module):
    """Merges ``(..., heads, dim)`` into ``(..., dim)`` with a learned softmax over heads.

    Args:
        num_heads: Number of heads.
        dim: Feature size per head.
    """

    def __init__(self, num_heads: int, dim: int) -> None:
        super().__init__()
        self.weight = nn.Parameter(torch.ones(num_heads, dim)) if num_heads > 1 else None

    def forward(self, x: Tensor) -> Tensor:
        """``(..., heads, dim) -> (..., dim)``."""
        if self.weight is None:
            return x.squeeze(-2)
        return (torch.softmax(self.weight, dim=0) * x).sum(-2)


def rows_by_type(fns: Iterable[nn.Module], rows: Tensor, type_masks: Sequence[Tensor], out_dim: int) -> Tensor:
    """Applies ``fns[t]`` to the rows of type ``t`` only (disjoint ``type_masks``); other rows are zero.

    Args:
        fns: One row-wise map ``(n, d) -> (n, out_dim)`` per type.
        rows: ``(B, M, d)``.
        type_masks: One ``(B, M)`` bool mask per type.
        out_dim: Output size.

    Returns:
        ``(B, M, out_dim)``.
    """
    out = rows.new_zeros(*rows.shape[:-1], out_dim)
    for fn, mask in zip(fns, type_masks, strict=True):
        out = out.index_put((mask,), fn(rows[mask]))
    return out


class HPNAgent(AgentNet):
    """Per-type hypernetwork input with sum aggregation, GRU, and per-type hyper output head.

    Args:
        dims: Observation sizes (``M`` is not used: any ``M`` runs).
        cfg: Hyperparameters, with ``feature_names``.

    Raises:
        ValueError: If ``cfg.feature_names`` lacks the team columns.
    """

    name = "hpn"
    config_cls = HPNConfig

    def __init__(self, dims: ObsDims, cfg: HPNConfig) -> None:
        super().__init__(dims, cfg)
        self.team_columns = team_columns(cfg.feature_names)
        hidden, heads = cfg.hidden_dim, cfg.num_heads
        self.num_heads = heads
        self.own_embed = orthogonal_linear(dims.own_dim, hidden)
        self.input_hyper = nn.ModuleList(
            HyperLinear(dims.entity_dim, hidden * heads, cfg.hyper_hidden_dim) for _ in TEAM_COLUMNS
        )
        self.input_merger = HeadMerger(heads, hidden)
        self.rnn = orthogonal_gru_cell(hidden, hidden)
        self.ego = EgoHeads(hidden, cfg.init_log_std)
        # Per entity: an (H × heads) weight and a (heads,) bias for its engagement logit.
        self.output_hyper = nn.ModuleList(
            Hypernet(dims.entity_dim, cfg.hyper_hidden_dim, (hidden + 1) * heads, out_gain=POLICY_HEAD_GAIN)
            for _ in TEAM_COLUMNS
        )
        self.output_merger = HeadMerger(heads, 1)

    def encode(self, own: Tensor, entities: Tensor, entity_mask: Tensor) -> Encoded:
        """The aggregated input ``x`` and each entity's generated output-head ``params``."""
        entities, mask = self.prepare_inputs(own, entities, entity_mask)
        batch, m, _ = entities.shape
        heads, dim = self.num_heads, self.hidden_dim
        team = entities[..., self.team_columns].argmax(-1)  # (B, M)
        type_masks = [mask & (team == t) for t in range(len(TEAM_COLUMNS))]
        embedded = rows_by_type(self.input_hyper, entities, type_masks, heads * dim).view(batch, m, heads, dim)
        params = rows_by_type(self.output_hyper, entities, type_masks, heads * (dim + 1)).view(batch, m, heads, dim + 1)
        return {"x": torch.relu(self.own_embed(own) + self.input_merger(embedded.sum(1))), "params": params}

    def decode(self, encoded: Encoded, hidden: Tensor) -> AgentOut:
        """GRU and the per-entity hyper output head; ``attention`` is None."""
        h = self.rnn(encoded["x"], hidden)
        move_mean, move_log_std, none_logit = self.ego(h)
        params, dim = encoded["params"], self.hidden_dim
        per_head = torch.einsum("bmkd,bd->bmk", params[..., :dim], h) + params[..., dim]  # (B, M, heads)
        engage = self.output_merger(per_head.unsqueeze(-1)).squeeze(-1)
        return AgentOut(move_mean, move_log_std, with_none_logit(none_logit, engage), h)
