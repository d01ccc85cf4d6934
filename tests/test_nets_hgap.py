"""HGAP against the paper's equations (§3.1–3.3), with naive reference loops."""

from __future__ import annotations

import torch
from hypothesis import given, settings
from hypothesis import strategies as st
from nets_helpers import (
    ENTITY_DIM,
    OWN_DIM,
    Layout,
    build,
    random_obs,
)
from torch.nn import functional as F

from hgap_mj.nets.graph_attention import LEAKY_SLOPE, EntityGraphEncoder, HyperGATv2Layer, NodeScatter
from hgap_mj.nets.layers import FactorisedHyperLinear, HyperLinear, OuterProductLinear


@settings(max_examples=20, deadline=None)
@given(rows=st.integers(0, 7), seed=st.integers(0, 2**31 - 1), factorised=st.booleans())
def test_hyper_linear_is_a_per_row_generated_linear_map(rows: int, seed: int, factorised: bool) -> None:
    """H_tran: τ[j] = W(o_j)ᵀ o_j + b(o_j), with W, b generated from o_j itself (full or factorised output layer)."""
    torch.manual_seed(seed)
    layer = (FactorisedHyperLinear(5, 4, 3, rank=2) if factorised else HyperLinear(5, 4, 3)).double()
    for p in layer.parameters():  # random biases too: zero-initialised ones would hide a bias bug
        torch.nn.init.normal_(p)
    x = torch.randn(rows, 5, dtype=torch.float64)
    weight, bias = layer.generate(x)
    assert weight.shape == (rows, 5, 4) and bias.shape == (rows, 4)
    expected = torch.einsum("ni,nio->no", x, weight) + bias
    torch.testing.assert_close(layer(x), expected)
    if factorised and rows:
        assert int(torch.linalg.matrix_rank(weight).max()) <= 2
    if rows >= 2 and not torch.equal(*F.relu(layer.trunk(x[:2]))):  # rows get their own matrices
        assert not torch.allclose(weight[0], weight[1])


@settings(max_examples=20, deadline=None)
@given(rows=st.integers(0, 6), in_width=st.integers(1, 7), hidden_width=st.integers(1, 7), out=st.integers(1, 5),
       seed=st.integers(0, 2**31 - 1))
def test_outer_product_linear_backward_is_the_products_gradient(rows: int, in_width: int, hidden_width: int,
                                                                out: int, seed: int) -> None:
    """H_tran's product ``(x̂ ⊗ ĝ) table`` with its own (padded-GEMM) backward: the gradient of every input, by
    finite differences and against autograd of the plain product, at widths that need and need no padding."""
    torch.manual_seed(seed)
    args = [torch.randn(rows, in_width, dtype=torch.float64, requires_grad=True),
            torch.randn(rows, hidden_width, dtype=torch.float64, requires_grad=True),
            torch.randn(in_width * hidden_width, out, dtype=torch.float64, requires_grad=True)]
    assert torch.autograd.gradcheck(OuterProductLinear.apply, args)
    grad = torch.randn(rows, out, dtype=torch.float64)
    mine = torch.autograd.grad(OuterProductLinear.apply(*args), args, grad)
    plain = torch.autograd.grad((args[0].unsqueeze(-1) * args[1].unsqueeze(-2)).flatten(-2) @ args[2], args, grad)
    for a, b in zip(mine, plain, strict=True):
        torch.testing.assert_close(a, b)
    x_only = torch.autograd.grad(OuterProductLinear.apply(args[0].detach(), *args[1:]), args[1:], grad)
    for a, b in zip(x_only, plain[1:], strict=True):  # rows that need no gradient (raw features) leave the rest
        torch.testing.assert_close(a, b)


def naive_layer(layer: HyperGATv2Layer, tau, own, entities, mask):
    """Ω[k,j] = softmax_j(Γ[k,j]ᵀ LeakyReLU([τ[k] ‖ τ[j]])), Γ[k,j] = H_atten(o_j); τ' = τ + ReLU(Ω τ)."""
    batch, n, e = tau.shape
    heads = layer.num_heads
    node_mask = torch.cat([torch.ones(batch, 1, dtype=torch.bool), mask], dim=1)
    omega = torch.zeros(batch, n, n, dtype=tau.dtype)
    new = torch.zeros_like(tau)
    for b in range(batch):
        valid = [j for j in range(n) if node_mask[b, j]]
        for k in valid:
            per_head = []
            for h in range(heads):
                scores = []
                for j in valid:
                    raw = layer.own_gamma(own[b]) if j == 0 else layer.entity_gamma(entities[b, j - 1])
                    gamma = raw.view(2, heads, e)[:, h].reshape(2 * e)  # Γ[k,j], head h: from node j's raw features
                    scores.append(gamma @ F.leaky_relu(torch.cat([tau[b, k], tau[b, j]]), LEAKY_SLOPE))
                per_head.append(torch.softmax(torch.stack(scores), 0))
            weights = torch.stack(per_head).mean(0)
            omega[b, k, valid] = weights
            new[b, k] = tau[b, k] + F.relu(sum(w * tau[b, j] for w, j in zip(weights, valid, strict=True)))
    return new, omega


@settings(max_examples=15, deadline=None)
@given(
    layout=st.builds(Layout, allies=st.integers(0, 2), enemies=st.integers(1, 3), landmarks=st.integers(0, 2)),
    heads=st.integers(1, 3),
    seed=st.integers(0, 2**31 - 1),
)
def test_relation_layer_matches_the_gatv2_equations(layout: Layout, heads: int, seed: int) -> None:
    torch.manual_seed(seed)
    e = 6
    layer = HyperGATv2Layer(OWN_DIM, ENTITY_DIM, e, heads, hyper_hidden_dim=5).double()
    gen = torch.Generator().manual_seed(seed)
    own, entities, mask = random_obs(layout, 2, gen, sensed=0.6)
    node_mask = torch.cat([torch.ones(2, 1, dtype=torch.bool), mask], dim=1)
    tau = torch.randn(2, layout.m + 1, e, generator=gen, dtype=torch.float64) * node_mask.unsqueeze(-1)
    index = mask.nonzero(as_tuple=True)
    key_bias = torch.zeros(node_mask.shape, dtype=tau.dtype).masked_fill(~node_mask, torch.finfo(tau.dtype).min)
    with torch.no_grad():
        nodes = NodeScatter(index, 2, layout.m + 1)
        got_tau, got_omega = layer(tau, own, entities[index], nodes, node_mask, key_bias.unsqueeze(1))
        want_tau, want_omega = naive_layer(layer, tau, own, entities, mask)
    torch.testing.assert_close(got_omega, want_omega)
    torch.testing.assert_close(got_tau, want_tau)


def test_attention_is_dynamic() -> None:
    """GATv2's point: different query nodes rank the neighbours differently."""
    torch.manual_seed(0)
    encoder = EntityGraphEncoder(OWN_DIM, ENTITY_DIM, 16, num_layers=1, num_heads=1, hyper_hidden_dim=8).double()
    own, entities, mask = random_obs(Layout(2, 4, 2), 8, torch.Generator().manual_seed(0), sensed=1.0)
    with torch.no_grad():
        attention = encoder(own, entities, mask).attention
    rankings = attention.argsort(-1)
    assert (rankings != rankings[:, :1]).any(-1).any(-1).all(), "every graph has queries with different rankings"


def test_hgap_forward_composes_encoder_gru_and_heads() -> None:
    """z = mean of τ' over valid nodes, h = GRU(z, h_prev), engage[j] = τ'[j]ᵀ P h, none/move from h."""
    net = build("hgap", num_layers=1, num_heads=1)
    gen = torch.Generator().manual_seed(4)
    own, entities, mask = random_obs(Layout(2, 3, 1), 5, gen)
    hidden = torch.randn(5, net.hidden_dim, generator=gen, dtype=torch.float64)
    with torch.no_grad():
        out = net(own, entities, mask, hidden)
        graph = net.encoder(own, entities, mask)
        node_mask = torch.cat([torch.ones(5, 1, dtype=torch.bool), mask], dim=1)
        z = torch.stack([graph.nodes[b, node_mask[b]].mean(0) for b in range(5)])
        h = net.rnn(z, hidden)
        engage = torch.einsum("bjd,bd->bj", graph.nodes[:, 1:], net.engage_query(h))
    torch.testing.assert_close(graph.pooled, z)
    torch.testing.assert_close(out.hidden, h)
    torch.testing.assert_close(out.engage_logits[:, 1:], engage)
    torch.testing.assert_close(out.engage_logits[:, :1], net.ego.none_logit(h))
    torch.testing.assert_close(out.move_mean, net.ego.move_mean(h))
    assert (out.engage_logits[:, 1:][~mask] == 0).all(), "unsensed rows have τ' = 0"
    assert (graph.nodes[:, 1:][~mask] == 0).all()

