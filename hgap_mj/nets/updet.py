"""``updet``: entity-token transformer after UPDeT (Hu et al. 2021), in this project's interface.

Tokens are the agent's own features (token 0) and its entity rows, embedded by two linear
layers. Unlike the original, which appends the recurrent state as an extra token and reads the
next state off it, the previous state is added to token 0 and the next one comes from a GRU over
token 0's output: the same recurrence as every other net here, so the comparison isolates the
entity encoder, and the attention stays the ``(M+1) × (M+1)`` node-to-node map of the contract.
Each head has the full embedding width, as in UPDeT.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import torch
from torch import Tensor, nn

from hgap_mj.nets.base import AgentConfig, AgentNet, AgentOut, EgoHeads, Encoded, ObsDims, with_none_logit
from hgap_mj.nets.layers import POLICY_HEAD_GAIN, mlp, orthogonal_gru_cell, orthogonal_linear


@dataclass
class UPDeTConfig(AgentConfig):
    """UPDeT hyperparameters."""

    embed_dim: int = 32
    """Token size (UPDeT's ``transformer_embed_dim``; each of the heads is this wide)."""
    num_layers: int = 2
    """Transformer blocks."""
    num_heads: int = 3
    """Attention heads per block (each of width ``embed_dim``)."""
    ff_dim: int = 128
    """Hidden width of each block's feed-forward layer (UPDeT: 4 × ``embed_dim``)."""


class MaskedSelfAttention(nn.Module):
    """Multi-head self-attention over tokens, with key masking; heads have full width.

    Args:
        embed_dim: Token size ``e``.
        num_heads: Heads.
    """

    def __init__(self, embed_dim: int, num_heads: int) -> None:
        super().__init__()
        self.num_heads = num_heads
        self.qkv = orthogonal_linear(embed_dim, 3 * embed_dim * num_heads, gain=1.0, bias=False)
        self.unify = orthogonal_linear(embed_dim * num_heads, embed_dim, gain=1.0)

    def forward(self, x: Tensor, key_mask: Tensor) -> tuple[Tensor, Tensor]:
        """Attends ``x (B, N, e)`` over the keys where ``key_mask (B, N)`` is true.

        Returns:
            Output ``(B, N, e)`` and the weights averaged over heads ``(B, N, N)``.
        """
        batch, n, e = x.shape
        q, k, v = self.qkv(x).view(batch, n, 3, self.num_heads, e).unbind(2)
        scores = torch.einsum("bqhd,bkhd->bhqk", q, k) / math.sqrt(e)
        scores = scores.masked_fill(~key_mask[:, None, None, :], torch.finfo(scores.dtype).min)
        weights = torch.softmax(scores, dim=-1)
        out = torch.einsum("bhqk,bkhd->bqhd", weights, v).reshape(batch, n, self.num_heads * e)
        return self.unify(out), weights.mean(1)


class TransformerBlock(nn.Module):
    """Post-norm transformer block (attention, add & norm, feed-forward, add & norm), as UPDeT.

    Args:
        embed_dim: Token size.
        num_heads: Attention heads.
        ff_dim: Feed-forward hidden width.
    """

    def __init__(self, embed_dim: int, num_heads: int, ff_dim: int) -> None:
        super().__init__()
        self.attention = MaskedSelfAttention(embed_dim, num_heads)
        self.norm1 = nn.LayerNorm(embed_dim)
        self.ff = mlp([embed_dim, ff_dim, embed_dim], out_gain=1.0, activate_last=False)
        self.norm2 = nn.LayerNorm(embed_dim)

    def forward(self, x: Tensor, key_mask: Tensor) -> tuple[Tensor, Tensor]:
        """``x (B, N, e)`` -> ``(B, N, e)`` and attention ``(B, N, N)``."""
        attended, weights = self.attention(x, key_mask)
        x = self.norm1(x + attended)
        return self.norm2(x + self.ff(x)), weights


class UPDeTAgent(AgentNet):
    """Transformer over ``[own token, entity tokens]``, GRU on token 0, engagement from entity tokens.

    Engagement logit of row ``j`` is a shared linear map of entity token ``j``'s output (UPDeT's
    action-entity binding), so it is permutation-equivariant. Unsensed tokens are excluded as keys;
    their (feature-independent) query rows are zeroed in the returned attention.

    Args:
        dims: Observation sizes (``M`` is not used: any ``M`` runs).
        cfg: Hyperparameters.
    """

    name = "updet"
    config_cls = UPDeTConfig

    def __init__(self, dims: ObsDims, cfg: UPDeTConfig) -> None:
        super().__init__(dims, cfg)
        e = cfg.embed_dim
        self.own_token = orthogonal_linear(dims.own_dim, e, gain=1.0)
        self.memory_token = orthogonal_linear(cfg.hidden_dim, e, gain=1.0, bias=False)
        self.entity_token = orthogonal_linear(dims.entity_dim, e, gain=1.0)
        self.blocks = nn.ModuleList(TransformerBlock(e, cfg.num_heads, cfg.ff_dim) for _ in range(cfg.num_layers))
        self.rnn = orthogonal_gru_cell(e, cfg.hidden_dim)
        self.ego = EgoHeads(cfg.hidden_dim, cfg.init_log_std)
        self.engage = orthogonal_linear(e, 1, gain=POLICY_HEAD_GAIN)

    def encode(self, own: Tensor, entities: Tensor, entity_mask: Tensor) -> Encoded:
        """The validated inputs: UPDeT's transformer reads the hidden state, so all of it is in ``decode``."""
        entities, mask = self.prepare_inputs(own, entities, entity_mask)
        return {"own": own, "entities": entities, "mask": mask}

    def decode(self, encoded: Encoded, hidden: Tensor) -> AgentOut:
        """The transformer (its first token carries the hidden state, so it runs here), GRU and heads;
        ``attention`` is ``(B, M+1, M+1)`` from the last block."""
        own, entities, mask = encoded["own"], encoded["entities"], encoded["mask"]
        node_mask = torch.cat([mask.new_ones(mask.shape[0], 1), mask], dim=1)
        first = self.own_token(own) + self.memory_token(hidden)
        x = torch.cat([first.unsqueeze(1), self.entity_token(entities)], dim=1)
        attention: Tensor  # set by the last block (num_layers >= 1)
        for block in self.blocks:
            x, attention = block(x, node_mask)
        h = self.rnn(x[:, 0], hidden)
        move_mean, move_log_std, none_logit = self.ego(h)
        engage = self.engage(x[:, 1:]).squeeze(-1)
        attention = attention * node_mask.unsqueeze(-1).to(attention.dtype)
        return AgentOut(move_mean, move_log_std, with_none_logit(none_logit, engage), h, attention)
