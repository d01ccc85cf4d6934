"""HGAP's entity-graph encoder (paper §3.1–3.2), shared by the HGAP agent and critics.

Nodes are the agent itself (node 0, from ``own``) and its ``M`` entity rows (nodes ``1..M``).

* Input module ``H_tran``: each entity's raw features ``o_j`` generate that entity's own weight
  matrix and bias, ``τ[j] = W(o_j)ᵀ o_j + b(o_j)``; node 0 has its own linear layer.
* Relation module (GATv2 with hypernetwork attention vectors):
  ``Ω[k,j] = softmax_j(Γ[k,j]ᵀ LeakyReLU([τ[k] ‖ τ[j]]))``, ``τ'[k] = τ[k] + ReLU(Σ_j Ω[k,j] τ[j])``
  (ReLU rather than GAT's ELU: on this CPU ELU costs ~25× a ReLU, a sizeable share of a layer).
  ``Γ[k,j] = H_atten(o_j) ∈ R^{2e}``: as in the paper (``Γ_{·,k} = H_atten(o^k)``), the hypernet
  is evaluated once per node and its vector scores that node as a *neighbour*; the query side
  enters through ``τ[k]`` in the concatenation. With ``Γ[k,j] = [γ_q(o_j) ‖ γ_n(o_j)]`` the score
  is ``γ_q(o_j)·LReLU(τ[k]) + γ_n(o_j)·LReLU(τ[j])``: the first term couples k and j, so the
  ranking over neighbours changes with the query (dynamic attention, the point of GATv2),
  whereas generating the query half from ``o_k`` would make it a per-row constant that the
  softmax cancels (static attention).
* ``H_tran`` and ``H_atten`` run only on sensed rows (gathered once), the bulk of the cost.
* Keys are node 0 plus sensed entities; node 0 is always a key (the self-loop of the agent),
  so every softmax row is finite even when nothing is sensed. Rows of unsensed nodes are set to
  zero in ``τ``, ``τ'`` and the returned attention.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
from torch import Tensor, nn
from torch.nn import functional as F

from hgap_mj.nets.layers import FactorisedHyperLinear, HyperLinear, Hypernet, orthogonal_linear

LEAKY_SLOPE = 0.2
"""LeakyReLU slope of the GATv2 score (Brody et al. 2022)."""


@dataclass
class EncodedGraph:
    """Output of ``EntityGraphEncoder``.

    Attributes:
        nodes: ``(B, M+1, e)`` updated node embeddings ``τ'``; unsensed nodes are zero.
        node_mask: ``(B, M+1)`` bool, node 0 always true.
        pooled: ``(B, e)`` mean of ``τ'`` over valid nodes (``z``).
        attention: ``(B, M+1, M+1)`` last layer's ``Ω`` averaged over heads; rows of unsensed
            nodes are zero.
    """

    nodes: Tensor
    node_mask: Tensor
    pooled: Tensor
    attention: Tensor


def softmax_last(x: Tensor) -> Tensor:
    """``softmax(x, dim=-1)`` spelled out: for rows of ~10 entries, torch's CPU kernel costs several times
    this max/exp/divide (and its backward) in HGAP's forward and backward."""
    e = (x - x.amax(dim=-1, keepdim=True).detach()).exp()
    return e / e.sum(dim=-1, keepdim=True)


class NodeScatter:
    """Assembles ``(B, N, D)`` node tensors from node 0's values and the sensed rows' values.

    Node ``j+1`` holds entity row ``j``; unsensed nodes are zero. One ``index_put`` into a fresh zero
    buffer: its backward is a single gather, where concatenating or writing node 0 separately would
    add full-size copies (memory traffic dominates these small tensors on CPU).

    Args:
        entity_index: ``(batch_idx, row_idx)`` of the sensed rows in ``(B, M)``.
        batch: ``B``.
        num_nodes: ``N = M + 1``.
    """

    def __init__(self, entity_index: tuple[Tensor, ...], batch: int, num_nodes: int) -> None:
        batch_idx, row_idx = entity_index
        agents = torch.arange(batch, device=batch_idx.device)
        self.index = (torch.cat([agents, batch_idx]), torch.cat([torch.zeros_like(agents), row_idx + 1]))
        self.shape = (batch, num_nodes)

    def __call__(self, own_values: Tensor, row_values: Tensor) -> Tensor:
        """``own_values (B, D)`` and ``row_values (n, D)`` -> ``(B, N, D)``."""
        values = torch.cat([own_values, row_values])
        return values.new_zeros(*self.shape, values.shape[-1]).index_put_(self.index, values)


class HyperGATv2Layer(nn.Module):
    """One relation layer: GATv2 scores whose attention vectors ``Γ`` come from ``H_atten``.

    Args:
        own_dim: ``d_own``; node 0's ``Γ`` is a linear map of the own features.
        entity_dim: ``d_ent``; ``H_atten`` input size.
        embed_dim: ``e``.
        num_heads: Number of attention heads (each with its own ``Γ``; weights are averaged).
        hyper_hidden_dim: Hidden width of ``H_atten``.
    """

    def __init__(self, own_dim: int, entity_dim: int, embed_dim: int, num_heads: int, hyper_hidden_dim: int) -> None:
        super().__init__()
        self.embed_dim, self.num_heads = embed_dim, num_heads
        self.gamma_dim = 2 * embed_dim * num_heads
        self.own_gamma = orthogonal_linear(own_dim, self.gamma_dim, gain=1.0)
        self.entity_gamma = Hypernet(entity_dim, hyper_hidden_dim, self.gamma_dim)  # H_atten

    def forward(
        self, tau: Tensor, own: Tensor, entity_rows: Tensor, nodes: NodeScatter, node_mask: Tensor, key_bias: Tensor
    ) -> tuple[Tensor, Tensor]:
        """Updates node embeddings.

        Args:
            tau: ``(B, N, e)`` node embeddings, ``N = M + 1``; zero on invalid nodes.
            own: ``(B, d_own)`` raw own features (node 0's ``Γ``).
            entity_rows: ``(n, d_ent)`` raw features of the sensed rows (their ``Γ``, by ``H_atten``).
            nodes: Assembles ``(B, N, ·)`` node tensors from node-0 and sensed-row values.
            node_mask: ``(B, N)`` bool valid nodes.
            key_bias: ``(B, 1, N)`` 0 for valid keys, the most negative float for invalid ones.

        Returns:
            ``tau' (B, N, e)`` (zero on invalid nodes) and ``Ω (B, N, N)`` averaged over heads
            (zero rows for invalid nodes).
        """
        batch, n, e = tau.shape
        # Γ[·, j] of every node j, laid out as (query/neighbour half, head, e).
        gamma = nodes(self.own_gamma(own), self.entity_gamma(entity_rows)).view(batch, n, 2, self.num_heads, e)
        gamma_q, gamma_n = gamma.unbind(2)  # one backward for both halves (indexing each: two zero-filled copies)
        act = F.leaky_relu(tau, LEAKY_SLOPE)  # LeakyReLU([τk ‖ τj]) is elementwise, so it splits by half
        query_term = act.unsqueeze(1) @ gamma_q.permute(0, 2, 3, 1)  # [b,h,k,j] = γ_q(o_j)·LReLU(τ[k])
        neighbour_term = (gamma_n * act.unsqueeze(2)).sum(-1).transpose(1, 2)  # [b,h,j] = γ_n(o_j)·LReLU(τ[j])
        scores = query_term + (neighbour_term + key_bias).unsqueeze(2)  # (B, heads, N, N)
        omega = softmax_last(scores).mean(dim=1)  # heads share τ, so averaging Ω is exact
        omega = omega * node_mask.unsqueeze(-1).to(omega.dtype)
        # Invalid rows of Ω and τ are zero, so invalid rows of τ' stay zero.
        return tau + F.relu(omega @ tau), omega


class EntityGraphEncoder(nn.Module):
    """``H_tran`` input module plus ``num_layers`` hyper-GATv2 relation layers and mean pooling.

    Args:
        own_dim: ``d_own``.
        entity_dim: ``d_ent``.
        embed_dim: ``e``.
        num_layers: Number of relation layers.
        num_heads: Attention heads per layer.
        hyper_hidden_dim: Hidden width of ``H_tran`` and ``H_atten``.
        hyper_rank: None for ``H_tran``'s full output layer (the paper's); ``r`` for the factorised one
            (``layers.FactorisedHyperLinear``: still one weight matrix per entity, of rank at most ``r``).
    """

    def __init__(
        self, own_dim: int, entity_dim: int, embed_dim: int, num_layers: int, num_heads: int, hyper_hidden_dim: int,
        hyper_rank: int | None = None,
    ) -> None:
        super().__init__()
        self.embed_dim = embed_dim
        self.own_embed = orthogonal_linear(own_dim, embed_dim)
        self.entity_embed = (HyperLinear(entity_dim, embed_dim, hyper_hidden_dim) if hyper_rank is None  # H_tran
                             else FactorisedHyperLinear(entity_dim, embed_dim, hyper_hidden_dim, hyper_rank))
        self.layers = nn.ModuleList(
            HyperGATv2Layer(own_dim, entity_dim, embed_dim, num_heads, hyper_hidden_dim) for _ in range(num_layers)
        )

    def forward(self, own: Tensor, entities: Tensor, entity_mask: Tensor) -> EncodedGraph:
        """Encodes one observation graph.

        Args:
            own: ``(B, d_own)``.
            entities: ``(B, M, d_ent)``.
            entity_mask: ``(B, M)`` bool, true where sensed.

        Returns:
            The encoded graph.
        """
        batch, m = entity_mask.shape
        node_mask = torch.cat([entity_mask.new_ones(batch, 1), entity_mask], dim=1)
        key_bias = torch.zeros(node_mask.shape, dtype=own.dtype, device=own.device)
        key_bias = key_bias.masked_fill(~node_mask, torch.finfo(own.dtype).min).unsqueeze(1)
        index = entity_mask.nonzero(as_tuple=True)
        rows = entities[index]  # (n, d_ent): only sensed rows go through the hypernetworks
        nodes = NodeScatter(index, batch, m + 1)
        tau = nodes(self.own_embed(own), self.entity_embed(rows))
        attention: Tensor  # set by the last layer (num_layers >= 1)
        for layer in self.layers:
            tau, attention = layer(tau, own, rows, nodes, node_mask, key_bias)
        pooled = tau.sum(1) / node_mask.sum(1, keepdim=True).to(tau.dtype)  # invalid nodes are zero
        return EncodedGraph(nodes=tau, node_mask=node_mask, pooled=pooled, attention=attention)
