"""Permutation invariance/equivariance and masking of the agent networks (DESIGN §4 properties)."""

from __future__ import annotations

import functools

import pytest
import torch
from hypothesis import given, settings
from hypothesis import strategies as st
from nets_helpers import (
    AGENT_NAMES,
    ATTENTION_NETS,
    SET_NETS,
    Layout,
    any_permutation,
    build,
    feature_names,
    group_permutation,
    obs_space,
    permute_rows,
    random_obs,
)

from hgap_mj.nets import AgentOut, build_agent

ATOL = 1e-5

layouts = st.builds(Layout, allies=st.integers(0, 4), enemies=st.integers(1, 5), landmarks=st.integers(0, 3))
seeds = st.integers(0, 2**31 - 1)


@functools.cache
def net(name: str):  # one net per name: set nets run on any M, so hypothesis varies M freely
    return build(name)


def run(name: str, own, entities, mask, hidden) -> AgentOut:
    with torch.no_grad():
        return net(name)(own, entities, mask, hidden)


def assert_permuted(base: AgentOut, permuted: AgentOut, perm: torch.Tensor) -> None:
    for field in ("move_mean", "move_log_std", "hidden"):
        torch.testing.assert_close(getattr(permuted, field), getattr(base, field), atol=ATOL, rtol=0)
    torch.testing.assert_close(permuted.engage_logits[:, 0], base.engage_logits[:, 0], atol=ATOL, rtol=0)
    expected = permute_rows(base.engage_logits[:, 1:].unsqueeze(-1), perm).squeeze(-1)
    torch.testing.assert_close(permuted.engage_logits[:, 1:], expected, atol=ATOL, rtol=0)
    if base.attention is not None:
        nodes = torch.cat([torch.zeros_like(perm[:, :1]), perm + 1], dim=1)  # node 0 stays put
        expected_att = permute_rows(permute_rows(base.attention, nodes).transpose(1, 2), nodes).transpose(1, 2)
        torch.testing.assert_close(permuted.attention, expected_att, atol=ATOL, rtol=0)


def check_permutation(name: str, layout: Layout, seed: int, any_order: bool) -> None:
    gen = torch.Generator().manual_seed(seed)
    batch = 3
    own, entities, mask = random_obs(layout, batch, gen)
    hidden = torch.randn(batch, net(name).hidden_dim, generator=gen, dtype=torch.float64)
    perm = any_permutation(layout.m, batch, gen) if any_order else group_permutation(layout, batch, gen)
    base = run(name, own, entities, mask, hidden)
    permuted = run(name, own, permute_rows(entities, perm), permute_rows(mask, perm), hidden)
    assert_permuted(base, permuted, perm)


@pytest.mark.parametrize("name", SET_NETS)
@settings(max_examples=25, deadline=None)
@given(layout=layouts, seed=seeds)
def test_within_team_permutation(name: str, layout: Layout, seed: int) -> None:
    """Shuffling rows within each team group (with masks): PI of move/none/hidden, PE of engagement."""
    check_permutation(name, layout, seed, any_order=False)


@pytest.mark.parametrize("name", SET_NETS)
@settings(max_examples=25, deadline=None)
@given(layout=layouts, seed=seeds)
def test_any_permutation(name: str, layout: Layout, seed: int) -> None:
    """Any row order. Required of hgap and updet; hpn and deepset read the type from the team
    columns, not from the row position, so it holds for them too."""
    check_permutation(name, layout, seed, any_order=True)


def test_gru_is_not_permutation_invariant() -> None:
    """Negative control: the flattening baseline does see the row order."""
    gen = torch.Generator().manual_seed(0)
    layout = Layout(2, 3, 1)
    own, entities, mask = random_obs(layout, 4, gen, sensed=1.0)
    gru = build("gru", num_entities=layout.m)
    hidden = torch.randn(4, gru.hidden_dim, generator=gen, dtype=torch.float64)
    perm = group_permutation(layout, 4, gen)
    perm[:, 2:5] = torch.tensor([3, 4, 2])  # make sure rows really move
    with torch.no_grad():
        base = gru(own, entities, mask, hidden)
        permuted = gru(own, permute_rows(entities, perm), permute_rows(mask, perm), hidden)
    assert not torch.allclose(base.move_mean, permuted.move_mean, atol=1e-6)
    assert not torch.allclose(base.hidden, permuted.hidden, atol=1e-6)


@pytest.mark.parametrize("name", AGENT_NAMES)
@settings(max_examples=20, deadline=None)
@given(layout=layouts, seed=seeds)
def test_masked_rows_cannot_leak(name: str, layout: Layout, seed: int) -> None:
    """Arbitrary features in unsensed rows change no output (gru zeroes them too; it sees the mask)."""
    gen = torch.Generator().manual_seed(seed)
    model = build(name, num_entities=layout.m) if name == "gru" else net(name)
    own, entities, mask = random_obs(layout, 3, gen, sensed=0.5)
    hidden = torch.randn(3, model.hidden_dim, generator=gen, dtype=torch.float64)
    noisy = torch.where(
        mask.unsqueeze(-1), entities, 5 * torch.randn(entities.shape, generator=gen, dtype=entities.dtype)
    )
    with torch.no_grad():
        base = model(own, entities, mask, hidden)
        other = model(own, noisy, mask, hidden)
    for field in ("move_mean", "move_log_std", "engage_logits", "hidden", "attention"):
        if getattr(base, field) is not None:
            torch.testing.assert_close(getattr(other, field), getattr(base, field), atol=1e-12, rtol=0)


@pytest.mark.parametrize("name", AGENT_NAMES)
def test_all_rows_masked_gives_finite_outputs(name: str) -> None:
    gen = torch.Generator().manual_seed(1)
    layout = Layout(2, 3, 2)
    model = build(name, num_entities=layout.m)
    own, entities, mask = random_obs(layout, 4, gen, sensed=0.0)
    assert not mask.any()
    with torch.no_grad():
        out = model(own, entities, mask, model.initial_state(4).normal_())
    for field in ("move_mean", "move_log_std", "engage_logits", "hidden", "attention"):
        value = getattr(out, field)
        if value is not None:
            assert torch.isfinite(value).all(), field
    if out.attention is not None:  # only the agent node remains: it attends to itself
        torch.testing.assert_close(out.attention[:, 0, 0], torch.ones(4, dtype=out.attention.dtype))
        assert out.attention.sum().item() == pytest.approx(4.0)


@pytest.mark.parametrize("name", ATTENTION_NETS)
@settings(max_examples=20, deadline=None)
@given(layout=layouts, seed=seeds)
def test_attention_rows_are_distributions_over_sensed_nodes(name: str, layout: Layout, seed: int) -> None:
    gen = torch.Generator().manual_seed(seed)
    own, entities, mask = random_obs(layout, 3, gen, sensed=0.6)
    att = run(name, own, entities, mask, torch.zeros(3, net(name).hidden_dim, dtype=torch.float64)).attention
    assert att is not None and att.shape == (3, layout.m + 1, layout.m + 1)
    node_mask = torch.cat([torch.ones(3, 1, dtype=torch.bool), mask], dim=1)
    assert (att >= 0).all()
    row_sums = att.sum(-1)
    torch.testing.assert_close(row_sums[node_mask], torch.ones_like(row_sums[node_mask]))
    assert (att[~node_mask] == 0).all(), "rows of unsensed nodes are zero"
    assert (att.transpose(1, 2)[~node_mask] == 0).all(), "no weight on unsensed nodes"


@pytest.mark.parametrize("name", SET_NETS)
def test_float32_default_config_is_permutation_invariant(name: str) -> None:
    """The default-size float32 nets meet atol 1e-5 too (the hypothesis tests use float64)."""
    torch.manual_seed(0)
    model = build_agent(name, obs_space(8), feature_names=feature_names())
    layout = Layout(2, 4, 2)
    gen = torch.Generator().manual_seed(3)
    own, entities, mask = (t.float() if t.is_floating_point() else t for t in random_obs(layout, 6, gen))
    hidden = torch.randn(6, model.hidden_dim, generator=gen)
    perm = any_permutation(layout.m, 6, gen) if name in ATTENTION_NETS else group_permutation(layout, 6, gen)
    with torch.no_grad():
        base = model(own, entities, mask, hidden)
        permuted = model(own, permute_rows(entities, perm), permute_rows(mask, perm), hidden)
    assert_permuted(base, permuted, perm)
