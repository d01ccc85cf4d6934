"""``gru``: the paper's "RNN" baseline, an MLP and a GRU over the flattened observation."""

from __future__ import annotations

from dataclasses import dataclass

import torch
from torch import Tensor

from hgap_mj.nets.base import AgentConfig, AgentNet, AgentOut, EgoHeads, Encoded, ObsDims, with_none_logit
from hgap_mj.nets.layers import POLICY_HEAD_GAIN, mlp, orthogonal_gru_cell, orthogonal_linear


@dataclass
class GRUConfig(AgentConfig):
    """GRU-baseline hyperparameters."""

    mlp_hidden_dim: int = 64
    """Width of the MLP before the GRU."""
    mlp_layers: int = 2
    """Number of MLP layers before the GRU."""


class GRUAgent(AgentNet):
    """MLP + GRU over ``[own, flatten(entities), entity_mask]`` (MAPPO's recurrent actor).

    The input layer and the engagement head have a fixed number of rows, so the parameter count
    depends on ``M`` and the net only runs on the ``M`` it was built for; it is neither PI nor PE
    (the negative control of the invariance tests). Unsensed rows are zeroed like in the other
    nets, so their features cannot leak either; the mask itself is an input.

    Args:
        dims: Observation sizes; ``M`` fixes the input size.
        cfg: Hyperparameters.
    """

    name = "gru"
    config_cls = GRUConfig

    def __init__(self, dims: ObsDims, cfg: GRUConfig) -> None:
        super().__init__(dims, cfg)
        in_dim = dims.own_dim + dims.num_entities * (dims.entity_dim + 1)
        self.encoder = mlp([in_dim] + [cfg.mlp_hidden_dim] * cfg.mlp_layers)
        self.rnn = orthogonal_gru_cell(cfg.mlp_hidden_dim, cfg.hidden_dim)
        self.ego = EgoHeads(cfg.hidden_dim, cfg.init_log_std)
        self.engage = orthogonal_linear(cfg.hidden_dim, dims.num_entities, gain=POLICY_HEAD_GAIN)

    def encode(self, own: Tensor, entities: Tensor, entity_mask: Tensor) -> Encoded:
        """The MLP's output ``x``.

        Raises:
            ValueError: If ``M`` differs from the one the net was built for.
        """
        entities, mask = self.prepare_inputs(own, entities, entity_mask)
        if entities.shape[1] != self.dims.num_entities:
            raise ValueError(
                f"gru was built for M={self.dims.num_entities} entity rows, got {entities.shape[1]}; "
                "use an entity-set net (hgap, hpn, updet, deepset) to change team sizes"
            )
        return {"x": self.encoder(torch.cat([own, entities.flatten(1), mask.to(own.dtype)], dim=-1))}

    def decode(self, encoded: Encoded, hidden: Tensor) -> AgentOut:
        """GRU and heads; ``attention`` is None."""
        h = self.rnn(encoded["x"], hidden)
        move_mean, move_log_std, none_logit = self.ego(h)
        return AgentOut(move_mean, move_log_std, with_none_logit(none_logit, self.engage(h)), h)
