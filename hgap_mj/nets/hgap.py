"""HGAP: Hyper Graphical Attention Policy (paper §3)."""

from __future__ import annotations

from dataclasses import dataclass

import torch
from torch import Tensor

from hgap_mj.nets.base import AgentConfig, AgentNet, AgentOut, EgoHeads, Encoded, ObsDims, with_none_logit
from hgap_mj.nets.graph_attention import EntityGraphEncoder
from hgap_mj.nets.layers import POLICY_HEAD_GAIN, orthogonal_gru_cell, orthogonal_linear


GRAPHS = ("sensed", "complete")
"""``HGAPConfig.graph`` choices."""


@dataclass
class HGAPConfig(AgentConfig):
    """HGAP hyperparameters."""

    embed_dim: int = 64
    """``e``, size of the entity embeddings ``τ``."""
    num_layers: int = 1
    """Number of hyper-GATv2 relation layers."""
    num_heads: int = 1
    """Attention heads per relation layer."""
    hyper_hidden_dim: int = 16
    """Hidden width of the hypernetworks ``H_tran`` and ``H_atten``. ``W(o_j)`` ranges over a
    (width+1)-dimensional family, and ``H_tran`` costs ``(d_ent+1)(width+1)·e`` multiply-adds per
    sensed entity, the bulk of HGAP's compute: 16 (about ``d_ent``) keeps HGAP ~2× cheaper
    than 64 (``python -m hgap_mj.bench.nets``); the paper does not give a size."""
    hyper_rank: int | None = None
    """None: ``H_tran``'s output layer generates the full ``W(o_j)`` (the paper's form, the default). ``r``:
    the factorised form ``W(o_j) = A diag(c(o_j)) B`` of rank at most ``r`` (``layers.FactorisedHyperLinear``),
    several times cheaper; docs/training_defaults.md gives the comparison."""
    graph: str = "sensed"
    """Which entity rows are graph nodes. ``sensed`` (the default): the agent and the rows it senses, so masked
    rows are as if absent and the net runs unchanged on padded layouts. ``complete``: every row, the paper's
    complete entity graph, where an out-of-sight slot stays a node with zeroed features (its ``H_tran`` bias
    embedding); still PI/PE, but the output then depends on how many masked rows there are."""

    def __post_init__(self) -> None:
        super().__post_init__()
        if self.graph not in GRAPHS:
            raise ValueError(f"HGAPConfig.graph must be one of {GRAPHS}; got {self.graph!r}")


class HGAPAgent(AgentNet):
    """Entity-graph encoder, GRU, and permutation-equivariant engagement head.

    * ``z`` = mean of ``τ'`` over the graph's nodes (the agent and its sensed entities, or all rows with
      ``graph=complete``); ``h = GRUCell(z, h_prev)``.
    * Move Gaussian and "none" logit from ``h``.
    * Engagement logit of row ``j``: ``τ'[j+1]ᵀ P h`` (paper: ``τ'[j]ᵀ h``). ``P`` maps ``H`` to
      ``e`` and is kept even when ``H = e``: as a small-gain output layer it starts the
      engagement distribution near uniform, like the other heads; it does not change PE.
      With ``graph=sensed`` unsensed rows have ``τ' = 0``, hence logit 0; either way the engage mask removes them.

    Args:
        dims: Observation sizes (``M`` is not used: any ``M`` runs).
        cfg: Hyperparameters.
    """

    name = "hgap"
    config_cls = HGAPConfig

    def __init__(self, dims: ObsDims, cfg: HGAPConfig) -> None:
        super().__init__(dims, cfg)
        self.encoder = EntityGraphEncoder(
            dims.own_dim, dims.entity_dim, cfg.embed_dim, cfg.num_layers, cfg.num_heads, cfg.hyper_hidden_dim,
            cfg.hyper_rank,
        )
        self.rnn = orthogonal_gru_cell(cfg.embed_dim, cfg.hidden_dim)
        self.ego = EgoHeads(cfg.hidden_dim, cfg.init_log_std)
        self.engage_query = orthogonal_linear(cfg.hidden_dim, cfg.embed_dim, gain=POLICY_HEAD_GAIN, bias=False)
        self.complete_graph = cfg.graph == "complete"

    def encode(self, own: Tensor, entities: Tensor, entity_mask: Tensor) -> Encoded:
        """The entity graph: ``pooled`` ``z``, the entity ``nodes`` ``τ'[1:]`` and the ``attention``."""
        entities, mask = self.prepare_inputs(own, entities, entity_mask)  # unsensed rows are zero from here on
        graph = self.encoder(own, entities, torch.ones_like(mask) if self.complete_graph else mask)
        return {"pooled": graph.pooled, "nodes": graph.nodes[:, 1:], "attention": graph.attention}

    def decode(self, encoded: Encoded, hidden: Tensor) -> AgentOut:
        """GRU and heads; ``attention`` is ``(B, M+1, M+1)``."""
        h = self.rnn(encoded["pooled"], hidden)
        move_mean, move_log_std, none_logit = self.ego(h)
        engage = (encoded["nodes"] * self.engage_query(h).unsqueeze(1)).sum(-1)  # (B, M); cheaper than a bmm
        return AgentOut(
            move_mean=move_mean,
            move_log_std=move_log_std,
            engage_logits=with_none_logit(none_logit, engage),
            hidden=h,
            attention=encoded["attention"],
        )
