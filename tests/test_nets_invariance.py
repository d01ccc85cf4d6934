"""Permutation invariance/equivariance and masking of the agent networks.

Every net here has all its parameters randomised (``build_random``): at a fresh init every bias is
zero, so ``φ(0) = 0`` and a net that stops masking after a layer still passes these tests.
"""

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
    build_random,
    feature_names,
    group_permutation,
    obs_space,
    pad_rows,
    padded_rows,
    permute_rows,
    random_obs,
    randomise_parameters,
)

from hgap_mj.nets import AgentOut, build_agent

ATOL = 1e-5

layouts = st.builds(Layout, allies=st.integers(0, 4), enemies=st.integers(1, 5), landmarks=st.integers(0, 3))
seeds = st.integers(0, 2**31 - 1)


COMPLETE = "hgap/complete"
"""HGAP on the paper's complete entity graph (``graph=complete``): PI/PE like the others, but masked rows stay nodes."""
PERMUTED_NETS = (*SET_NETS, COMPLETE)


@functools.cache
def net(name: str):  # one net per name: set nets run on any M, so hypothesis varies M freely
    return build_random("hgap", graph="complete") if name == COMPLETE else build_random(name)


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


@pytest.mark.parametrize("name", PERMUTED_NETS)
@settings(max_examples=25, deadline=None)
@given(layout=layouts, seed=seeds)
def test_within_team_permutation(name: str, layout: Layout, seed: int) -> None:
    """Shuffling rows within each team group (with masks): PI of move/none/hidden, PE of engagement."""
    check_permutation(name, layout, seed, any_order=False)


@pytest.mark.parametrize("name", PERMUTED_NETS)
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
    gru = build_random("gru", num_entities=layout.m)
    hidden = torch.randn(4, gru.hidden_dim, generator=gen, dtype=torch.float64)
    perm = group_permutation(layout, 4, gen)
    perm[:, 2:5] = torch.tensor([3, 4, 2])  # make sure rows really move
    with torch.no_grad():
        base = gru(own, entities, mask, hidden)
        permuted = gru(own, permute_rows(entities, perm), permute_rows(mask, perm), hidden)
    assert not torch.allclose(base.move_mean, permuted.move_mean, atol=1e-6)
    assert not torch.allclose(base.hidden, permuted.hidden, atol=1e-6)


@pytest.mark.parametrize("name", (*AGENT_NAMES, COMPLETE))
@settings(max_examples=20, deadline=None)
@given(layout=layouts, seed=seeds)
def test_masked_rows_cannot_leak(name: str, layout: Layout, seed: int) -> None:
    """Arbitrary features in unsensed rows change no output (gru zeroes them too; it sees the mask)."""
    gen = torch.Generator().manual_seed(seed)
    model = build_random(name, num_entities=layout.m) if name == "gru" else net(name)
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
    model = build_random(name, num_entities=layout.m)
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
    model = randomise_parameters(build_agent(name, obs_space(8), feature_names=feature_names()), seed=0)
    layout = Layout(2, 4, 2)
    gen = torch.Generator().manual_seed(3)
    own, entities, mask = (t.float() if t.is_floating_point() else t for t in random_obs(layout, 6, gen))
    hidden = torch.randn(6, model.hidden_dim, generator=gen)
    perm = any_permutation(layout.m, 6, gen) if name in ATTENTION_NETS else group_permutation(layout, 6, gen)
    with torch.no_grad():
        base = model(own, entities, mask, hidden)
        permuted = model(own, permute_rows(entities, perm), permute_rows(mask, perm), hidden)
    assert_permuted(base, permuted, perm)


PAD_ATOL = 1e-10
"""Masked rows must be absent, not merely small: float64 sums over extra zero rows differ by rounding only."""
REAL_3V3 = Layout(allies=2, enemies=3, landmarks=0)
"""What an agent of a 3v3 task senses: its 2 allies, then 3 enemies (the env has no landmark rows)."""
AS_8V9 = Layout(allies=7, enemies=9, landmarks=0)
"""The same agent's rows in an 8v9 task's layout: 7 ally slots, then 9 enemy slots."""


def assert_same_on_real_rows(base: AgentOut, padded: AgentOut, rows: torch.Tensor) -> None:
    """``padded`` ran on ``base``'s rows scattered to ``rows`` among masked padding rows: same outputs."""
    for field in ("move_mean", "move_log_std", "hidden"):
        torch.testing.assert_close(getattr(padded, field), getattr(base, field), atol=PAD_ATOL, rtol=0, msg=field)
    torch.testing.assert_close(padded.engage_logits[:, 0], base.engage_logits[:, 0], atol=PAD_ATOL, rtol=0,
                               msg="none logit")
    torch.testing.assert_close(padded.engage_logits[:, rows + 1], base.engage_logits[:, 1:], atol=PAD_ATOL, rtol=0,
                               msg="logits of the real rows")
    assert (base.attention is None) == (padded.attention is None)
    if base.attention is not None:
        nodes = torch.cat([torch.zeros(1, dtype=torch.long), rows + 1])  # node 0 is the agent
        torch.testing.assert_close(padded.attention[:, nodes][:, :, nodes], base.attention, atol=PAD_ATOL, rtol=0,
                                   msg="attention among the real nodes")
        pad = torch.ones(padded.attention.shape[-1], dtype=torch.bool)
        pad[nodes] = False
        assert (padded.attention[:, pad] == 0).all() and (padded.attention[:, :, pad] == 0).all()


# gru is excluded: it flattens the M rows into its input layer, so an 8v9 layout is another net
# (another input size, other weights), not the same net on padded input; it rejects other M.
@pytest.mark.parametrize("name", SET_NETS)
def test_3v3_observation_laid_out_as_8v9_gives_identical_outputs(name: str) -> None:
    """Padding a 3v3 observation with masked, zero rows to the 8v9 layout changes no output.

    Same move mean/log-std, "none" logit, logits of the real rows, hidden state (and attention
    among the real nodes): an entity-set net trained on 3v3 acts the same when its rows arrive
    in a larger task's layout, as long as the extra slots are unsensed.
    """
    gen = torch.Generator().manual_seed(11)
    batch = 8
    model = net(name)
    own, entities, mask = random_obs(REAL_3V3, batch, gen, sensed=0.7)
    mask[0] = True  # one observation senses every real row
    entities[0] = random_obs(REAL_3V3, 1, gen, sensed=1.0)[1][0]
    hidden = torch.randn(batch, model.hidden_dim, generator=gen, dtype=torch.float64)
    rows = padded_rows(REAL_3V3, AS_8V9)
    assert rows.tolist() == [0, 1, 7, 8, 9]
    padded_entities, padded_mask = pad_rows(entities, rows, AS_8V9.m), pad_rows(mask, rows, AS_8V9.m)
    assert padded_entities.shape == (batch, 16, entities.shape[-1]) and padded_mask.sum() == mask.sum()
    with torch.no_grad():
        base = model(own, entities, mask, hidden)
        padded = model(own, padded_entities, padded_mask, hidden)
    assert_same_on_real_rows(base, padded, rows)


@pytest.mark.parametrize("name", SET_NETS)
@settings(max_examples=20, deadline=None)
@given(layout=layouts, extra=st.integers(1, 6), seed=seeds)
def test_masked_rows_anywhere_are_as_if_absent(name: str, layout: Layout, extra: int, seed: int) -> None:
    """Inserting ``extra`` masked rows, with arbitrary features, at random positions changes no output."""
    gen = torch.Generator().manual_seed(seed)
    batch = 3
    own, entities, mask = random_obs(layout, batch, gen, sensed=0.7)
    hidden = torch.randn(batch, net(name).hidden_dim, generator=gen, dtype=torch.float64)
    m = layout.m + extra
    rows = torch.randperm(m, generator=gen)[: layout.m].sort().values  # real rows keep their order
    garbage = 5 * torch.randn(batch, m, entities.shape[-1], generator=gen, dtype=entities.dtype)
    padded_entities = pad_rows(entities, rows, m, fill=garbage)
    padded_mask = pad_rows(mask, rows, m)
    base = run(name, own, entities, mask, hidden)
    padded = run(name, own, padded_entities, padded_mask, hidden)
    assert_same_on_real_rows(base, padded, rows)


def test_complete_graph_keeps_masked_rows_as_nodes_and_sensed_graph_does_not() -> None:
    """With ``graph=complete`` every slot is a node: unsensed nodes get attention weight, and adding masked rows
    changes the output; the default ``sensed`` graph gives them none and is unchanged by them."""
    gen = torch.Generator().manual_seed(4)
    layout = Layout(2, 3, 0)
    own, entities, mask = random_obs(layout, 6, gen, sensed=0.5)
    mask[:, 0], mask[:, 1] = True, False  # every agent senses row 0 and misses row 1
    hidden = torch.randn(6, net(COMPLETE).hidden_dim, generator=gen, dtype=torch.float64)
    complete, sensed = run(COMPLETE, own, entities, mask, hidden), run("hgap", own, entities, mask, hidden)
    unsensed_nodes = torch.cat([torch.zeros(6, 1, dtype=torch.bool), ~mask], dim=1)
    assert (complete.attention[:, 0][unsensed_nodes] > 0).all()
    assert (sensed.attention[:, 0][unsensed_nodes] == 0).all()
    torch.testing.assert_close(complete.attention.sum(-1), torch.ones(6, layout.m + 1, dtype=torch.float64))

    rows = padded_rows(layout, Layout(3, 4, 0))  # the same rows laid out with two more (masked) slots
    for name, base, differs in ((COMPLETE, complete, True), ("hgap", sensed, False)):
        padded = run(name, own, pad_rows(entities, rows, 7), pad_rows(mask, rows, 7), hidden)
        assert torch.allclose(padded.move_mean, base.move_mean, atol=1e-9) is not differs, name


def test_unknown_graph_is_refused() -> None:
    with pytest.raises(ValueError, match="graph must be one of"):
        build_agent("hgap", obs_space(4), graph="full")
