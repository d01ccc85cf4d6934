"""``deepset``: Deep Sets (Zaheer et al. 2017) over the entity rows, with a GRU."""

from __future__ import annotations

from dataclasses import dataclass

import torch
from torch import Tensor

from hgap_mj.nets.base import AgentConfig, AgentNet, AgentOut, EgoHeads, Encoded, ObsDims, with_none_logit
from hgap_mj.nets.layers import POLICY_HEAD_GAIN, mlp, orthogonal_gru_cell, orthogonal_linear


@dataclass
class DeepSetConfig(AgentConfig):
    """Deep Sets hyperparameters."""

    embed_dim: int = 64
    """Size of the per-entity features ``φ(o_j)`` and of ``ρ``'s output."""


class DeepSetAgent(AgentNet):
    """Shared ``φ`` per entity, sum pooling over sensed rows, ``ρ``, GRU.

    * ``z = ρ([own_embed(own) ‖ Σ_j m_j φ(o_j)])``, ``h = GRUCell(z, h_prev)``.
    * Engagement logit of row ``j``: ``ψ([φ(o_j) ‖ h])``, a shared two-layer MLP (PE). Its first
      layer is split into a ``φ`` part and an ``h`` part so the ``h`` part is computed once per
      agent, not once per entity; the function is the same.

    Args:
        dims: Observation sizes (``M`` is not used: any ``M`` runs).
        cfg: Hyperparameters.
    """

    name = "deepset"
    config_cls = DeepSetConfig

    def __init__(self, dims: ObsDims, cfg: DeepSetConfig) -> None:
        super().__init__(dims, cfg)
        e = cfg.embed_dim
        self.phi = mlp([dims.entity_dim, e, e])
        self.own_embed = orthogonal_linear(dims.own_dim, e)
        self.rho = mlp([2 * e, e])
        self.rnn = orthogonal_gru_cell(e, cfg.hidden_dim)
        self.ego = EgoHeads(cfg.hidden_dim, cfg.init_log_std)
        self.psi_entity = orthogonal_linear(e, e)
        self.psi_hidden = orthogonal_linear(cfg.hidden_dim, e, bias=False)
        self.psi_out = orthogonal_linear(e, 1, gain=POLICY_HEAD_GAIN)

    def encode(self, own: Tensor, entities: Tensor, entity_mask: Tensor) -> Encoded:
        """``z`` and the entity half of ψ's first layer, ``psi_entity``."""
        entities, mask = self.prepare_inputs(own, entities, entity_mask)
        phi = self.phi(entities) * mask.unsqueeze(-1).to(entities.dtype)  # φ(0) ≠ 0, so mask after φ
        z = self.rho(torch.cat([self.own_embed(own), phi.sum(1)], dim=-1))
        return {"z": z, "psi_entity": self.psi_entity(phi)}

    def decode(self, encoded: Encoded, hidden: Tensor) -> AgentOut:
        """GRU and heads; ``attention`` is None."""
        h = self.rnn(encoded["z"], hidden)
        move_mean, move_log_std, none_logit = self.ego(h)
        psi = torch.relu(encoded["psi_entity"] + self.psi_hidden(h).unsqueeze(1))
        engage = self.psi_out(psi).squeeze(-1)
        return AgentOut(move_mean, move_log_std, with_none_logit(none_logit, engage), h)
