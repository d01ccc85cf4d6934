"""Value and Q critics: invariance, entity-count independence, action rows, configs."""

from __future__ import annotations

import pytest
import torch
from hypothesis import given, settings
from hypothesis import strategies as st
from nets_helpers import (
    Layout,
    any_permutation,
    obs_space,
    pad_rows,
    padded_rows,
    permute_rows,
    random_obs,
    randomise_parameters,
)

from hgap_mj.nets import CRITICS, Q_CRITICS, build_critic, build_q_critic

SMALL = {"embed_dim": 12, "hyper_hidden_dim": 6, "hidden_dim": 16, "num_heads": 2}
A = 3
layouts = st.builds(Layout, allies=st.integers(0, 4), enemies=st.integers(1, 5), landmarks=st.integers(0, 3))


def n_params(module: torch.nn.Module) -> int:
    return sum(p.numel() for p in module.parameters())


def small_v(m: int = 6):
    """Small HGAP value critic with every parameter randomised (zero init biases would hide masking leaks)."""
    torch.manual_seed(0)
    return randomise_parameters(build_critic("hgap", obs_space(m), **SMALL).double(), seed=0)


def small_q(m: int = 6):
    """Small HGAP Q critic with every parameter randomised."""
    torch.manual_seed(0)
    return randomise_parameters(build_q_critic("hgap", obs_space(m), action_dim=A, **SMALL).double(), seed=1)


V, Q = small_v(), small_q()


def global_state(layout: Layout, batch: int, gen: torch.Generator):
    """True features of all entities (all rows valid except some padding), plus actions of ally rows."""
    own, entities, mask = random_obs(layout, batch, gen, sensed=0.85)
    own_action = torch.randn(batch, A, generator=gen, dtype=torch.float64)
    actions = torch.randn(batch, layout.m, A, generator=gen, dtype=torch.float64)
    actions[:, layout.allies :] = 0.0  # rows of non-agents get zeros
    return own, entities, mask, own_action, actions


@settings(max_examples=25, deadline=None)
@given(layout=layouts, seed=st.integers(0, 2**31 - 1))
def test_hgap_critics_are_permutation_invariant(layout: Layout, seed: int) -> None:
    gen = torch.Generator().manual_seed(seed)
    own, entities, mask, own_action, actions = global_state(layout, 3, gen)
    perm = any_permutation(layout.m, 3, gen)
    p_ent, p_mask, p_act = permute_rows(entities, perm), permute_rows(mask, perm), permute_rows(actions, perm)
    with torch.no_grad():
        torch.testing.assert_close(V(own, p_ent, p_mask), V(own, entities, mask), atol=1e-5, rtol=0)
        torch.testing.assert_close(
            Q(own, p_ent, p_mask, own_action, p_act), Q(own, entities, mask, own_action, actions), atol=1e-5, rtol=0
        )


def test_q_critic_sees_actions_and_ignores_masked_rows() -> None:
    gen = torch.Generator().manual_seed(0)
    layout = Layout(3, 3, 1)
    own, entities, mask, own_action, actions = global_state(layout, 4, gen)
    mask[:, 0] = True
    mask[:, 1] = False
    with torch.no_grad():
        base = Q(own, entities, mask, own_action, actions)
        changed = actions.clone()
        changed[:, 0] += 1.0
        assert not torch.allclose(Q(own, entities, mask, own_action, changed), base)
        assert not torch.allclose(Q(own, entities, mask, own_action + 1.0, actions), base)
        hidden_row = actions.clone()
        hidden_row[:, 1] += 1.0
        noisy = entities.clone()
        noisy[:, 1] = 3.0
        torch.testing.assert_close(Q(own, noisy, mask, own_action, hidden_row), base, atol=1e-12, rtol=0)


def test_hgap_critics_ignore_padding_rows_of_a_larger_layout() -> None:
    """A 3v3 global state laid out as 8v9 (extra slots masked, zero features and actions): same V and Q.

    The mlp critics are excluded: they flatten the M rows into their input layer, so they have
    no 8v9 layout for a 3v3 state (and reject another M).
    """
    gen = torch.Generator().manual_seed(5)
    real, padded = Layout(2, 3, 0), Layout(7, 9, 0)  # a 3v3 agent's allies and enemies; an 8v9 agent's slots
    own, entities, mask, own_action, actions = global_state(real, 6, gen)
    rows = padded_rows(real, padded)
    p_ent, p_mask, p_act = (pad_rows(x, rows, padded.m) for x in (entities, mask, actions))
    with torch.no_grad():
        torch.testing.assert_close(V(own, p_ent, p_mask), V(own, entities, mask), atol=1e-10, rtol=0)
        torch.testing.assert_close(
            Q(own, p_ent, p_mask, own_action, p_act), Q(own, entities, mask, own_action, actions), atol=1e-10, rtol=0
        )
        # arbitrary features and actions in the padding rows change nothing either
        noise = 5 * torch.randn(6, padded.m, entities.shape[-1], generator=gen, dtype=torch.float64)
        other_actions = torch.randn(6, padded.m, A, generator=gen, dtype=torch.float64)
        noisy_act = pad_rows(actions, rows, padded.m, fill=other_actions)
        noisy_ent = pad_rows(entities, rows, padded.m, fill=noise)
        torch.testing.assert_close(V(own, noisy_ent, p_mask), V(own, entities, mask), atol=1e-10, rtol=0)
        torch.testing.assert_close(
            Q(own, noisy_ent, p_mask, own_action, noisy_act), Q(own, entities, mask, own_action, actions),
            atol=1e-10, rtol=0,
        )


@pytest.mark.parametrize("builder", ["value", "q"])
def test_hgap_critic_parameter_count_independent_of_entity_count(builder: str) -> None:
    def make(m: int):
        if builder == "value":
            return build_critic("hgap", obs_space(m))
        return build_q_critic("hgap", obs_space(m), action_dim=A)

    assert len({n_params(make(m)) for m in (4, 9, 24)}) == 1
    critic = make(4).double()
    gen = torch.Generator().manual_seed(0)
    own, entities, mask, own_action, actions = global_state(Layout(4, 9, 11), 2, gen)
    out = critic(own, entities, mask) if builder == "value" else critic(own, entities, mask, own_action, actions)
    assert out.shape == (2,) and torch.isfinite(out).all()


@pytest.mark.parametrize("name", sorted(CRITICS))
def test_value_critic_shapes_and_gradients(name: str) -> None:
    critic = build_critic(name, obs_space(6)).double()
    own, entities, mask, _, _ = global_state(Layout(2, 3, 1), 5, torch.Generator().manual_seed(1))
    mask[0] = True
    value = critic(own, entities, mask)
    assert value.shape == (5,)
    value.sum().backward()
    assert all(p.grad is not None and p.grad.abs().sum() > 0 for p in critic.parameters())


@pytest.mark.parametrize("name", sorted(Q_CRITICS))
def test_q_critic_shapes_and_gradients(name: str) -> None:
    critic = build_q_critic(name, obs_space(6), action_dim=A).double()
    own, entities, mask, own_action, actions = global_state(Layout(2, 3, 1), 5, torch.Generator().manual_seed(1))
    mask[0] = True
    q = critic(own, entities, mask, own_action, actions)
    assert q.shape == (5,)
    q.sum().backward()
    assert all(p.grad is not None and p.grad.abs().sum() > 0 for p in critic.parameters())
    with pytest.raises(ValueError, match="entity_actions: expected shape \\(5, 6, 3\\)"):
        critic(own, entities, mask, own_action, actions[..., :2])


def test_mlp_critics_depend_on_entity_count() -> None:
    assert n_params(build_critic("mlp", obs_space(4))) != n_params(build_critic("mlp", obs_space(9)))
    critic = build_critic("mlp", obs_space(4)).double()
    own, entities, mask, _, _ = global_state(Layout(2, 3, 1), 2, torch.Generator().manual_seed(0))
    with pytest.raises(ValueError, match="mlp critic was built for M=4"):
        critic(own, entities, mask)


def test_critic_builder_errors() -> None:
    with pytest.raises(ValueError, match="unknown critic 'gru'; valid choices: \\['hgap', 'mlp'\\]"):
        build_critic("gru", obs_space(4))
    with pytest.raises(ValueError, match="unknown Q critic 'x'; valid choices: \\['hgap', 'mlp'\\]"):
        build_q_critic("x", obs_space(4), action_dim=A)
    with pytest.raises(ValueError, match="needs cfg action_dim"):
        build_q_critic("hgap", obs_space(4))
    with pytest.raises(ValueError, match="unknown config key\\(s\\) \\['action_dim'\\] for 'mlp'"):
        build_critic("mlp", obs_space(4), action_dim=A)


def test_critic_config_rebuilds() -> None:
    critic = build_q_critic("hgap", obs_space(5), action_dim=A, embed_dim=8)
    rebuilt = build_q_critic(critic.name, obs_space(5), **critic.config)
    rebuilt.load_state_dict(critic.state_dict())
    assert rebuilt.config == critic.config and critic.config["action_dim"] == A
