"""build_agent, the AgentNet interface, configs and checkpoints of the agent networks."""

from __future__ import annotations

import io

import pytest
import torch
from nets_helpers import (
    AGENT_NAMES,
    ATTENTION_NETS,
    OWN_DIM,
    SET_NETS,
    SMALL_CFG,
    Layout,
    build,
    build_random,
    feature_names,
    obs_space,
    random_obs,
)

from hgap_mj.nets import AGENTS, AgentNet, AgentOut, build_agent
from hgap_mj.nets.base import unroll_steps


def n_params(module: torch.nn.Module) -> int:
    return sum(p.numel() for p in module.parameters())


def test_registry_names() -> None:
    assert sorted(AGENTS) == sorted(AGENT_NAMES)


@pytest.mark.parametrize("name", AGENT_NAMES)
def test_default_config_forward_shapes(name: str) -> None:
    m, batch = 7, 5
    net = build_agent(name, obs_space(m), feature_names=feature_names())
    assert isinstance(net, AgentNet) and net.name == name
    own, entities, mask = (
        t.float() if t.is_floating_point() else t
        for t in random_obs(Layout(2, 3, 2), batch, torch.Generator().manual_seed(0))
    )
    h0 = net.initial_state(batch)
    assert h0.shape == (batch, net.hidden_dim) and (h0 == 0).all()
    out = net(own, entities, mask, h0)
    assert isinstance(out, AgentOut)
    assert out.move_mean.shape == (batch, 2) and out.move_log_std.shape == (batch, 2)
    assert out.engage_logits.shape == (batch, m + 1)
    assert out.hidden.shape == (batch, net.hidden_dim)
    if name in ATTENTION_NETS:
        assert out.attention is not None and out.attention.shape == (batch, m + 1, m + 1)
    else:
        assert out.attention is None
    assert out.move_mean.dtype == torch.float32


def test_hgap_defaults_follow_the_issue() -> None:
    cfg = build_agent("hgap", obs_space(4)).config
    assert (cfg["embed_dim"], cfg["num_layers"], cfg["num_heads"]) == (64, 1, 1)


def test_unknown_name_lists_choices() -> None:
    with pytest.raises(ValueError, match="valid choices: \\['deepset', 'gru', 'hgap', 'hpn', 'updet'\\]"):
        build_agent("transformer", obs_space(4))


@pytest.mark.parametrize("name", AGENT_NAMES)
def test_unknown_config_key_lists_valid_keys(name: str) -> None:
    with pytest.raises(ValueError, match=r"unknown config key.*'embed_dimm'.*valid keys: \[.*'hidden_dim'"):
        build_agent(name, obs_space(4), feature_names=feature_names(), embed_dimm=3)


def test_invalid_config_value() -> None:
    with pytest.raises(ValueError, match="num_layers must be >= 1"):
        build_agent("hgap", obs_space(4), num_layers=0)


def test_bad_observation_space() -> None:
    import gymnasium as gym

    with pytest.raises(ValueError, match="needs key 'entities'"):
        build_agent("hgap", gym.spaces.Dict({"own": gym.spaces.Box(-1, 1, (3,))}))


def test_feature_names_must_match_the_space() -> None:
    names = feature_names()
    names["entities"] = names["entities"][:-1]
    with pytest.raises(ValueError, match="has 17 names but the observation has 18 columns"):
        build_agent("hgap", obs_space(4), feature_names=names)


def test_hpn_needs_feature_names() -> None:
    with pytest.raises(ValueError, match="hpn needs cfg feature_names"):
        build_agent("hpn", obs_space(4))
    names = feature_names()
    names["entities"] = [n if n != "team_landmark" else "team_other" for n in names["entities"]]
    with pytest.raises(ValueError, match="lacks type column\\(s\\) \\['team_landmark'\\]"):
        build_agent("hpn", obs_space(4), feature_names=names)


def test_input_shape_errors_say_expected_and_got() -> None:
    net = build("hgap")
    own, entities, mask = random_obs(Layout(1, 2, 1), 2, torch.Generator().manual_seed(0))
    h = net.initial_state(2)
    with pytest.raises(ValueError, match=f"own: expected shape \\(B, {OWN_DIM}\\), got \\(2, 5\\)"):
        net(own[:, :5], entities, mask, h)
    with pytest.raises(ValueError, match="entity_mask: expected shape \\(2, 4\\), got \\(2, 3\\)"):
        net(own, entities, mask[:, :3], h)
    with pytest.raises(ValueError, match="hidden: expected shape"):
        net(own, entities, mask, h[:, :3])


@pytest.mark.parametrize("name", SET_NETS)
def test_parameter_count_independent_of_entity_count(name: str) -> None:
    counts = {m: n_params(build(name, num_entities=m)) for m in (4, 9, 24)}
    assert len(set(counts.values())) == 1, counts


@pytest.mark.parametrize("name", SET_NETS)
def test_net_runs_on_other_entity_counts(name: str) -> None:
    net = build_random(name, num_entities=9)
    for layout in (Layout(1, 2, 1), Layout(4, 9, 11)):
        own, entities, mask = random_obs(layout, 3, torch.Generator().manual_seed(layout.m))
        out = net(own, entities, mask, net.initial_state(3))
        assert out.engage_logits.shape == (3, layout.m + 1)


def test_gru_depends_on_entity_count_and_rejects_others() -> None:
    assert n_params(build("gru", num_entities=4)) != n_params(build("gru", num_entities=9))
    net = build("gru", num_entities=4)
    own, entities, mask = random_obs(Layout(2, 3, 1), 2, torch.Generator().manual_seed(0))
    with pytest.raises(ValueError, match="gru was built for M=4 entity rows, got 6"):
        net(own, entities, mask, net.initial_state(2))


@pytest.mark.parametrize("name", AGENT_NAMES)
def test_checkpoint_round_trip_without_pickled_objects(name: str) -> None:
    """name + feature names + config + tensors load with weights_only=True and rebuild the same net.

    Random parameters: at a fresh init biases are zero and the logits ~1e-3, within the float32
    tolerance of a wrong load."""
    net = build_random(name).float()
    ckpt = {"model": net.name, "feature_names": feature_names(), "config": net.config, "state_dict": net.state_dict()}
    buffer = io.BytesIO()
    torch.save(ckpt, buffer)
    buffer.seek(0)
    loaded = torch.load(buffer, weights_only=True)
    rebuilt = build_agent(loaded["model"], obs_space(6), **loaded["config"])
    rebuilt.load_state_dict(loaded["state_dict"])
    own, entities, mask = (
        t.float() if t.is_floating_point() else t
        for t in random_obs(Layout(1, 3, 2), 2, torch.Generator().manual_seed(0))
    )
    h = torch.randn(2, net.hidden_dim)
    got, want = rebuilt(own, entities, mask, h), net(own, entities, mask, h)
    for field in ("move_mean", "move_log_std", "engage_logits", "hidden", "attention"):
        torch.testing.assert_close(getattr(got, field), getattr(want, field), msg=field)
    assert loaded["config"] == {**rebuilt.config}
    assert set(SMALL_CFG[name]) <= set(loaded["config"])


def test_loading_into_an_incompatible_net_fails_clearly() -> None:
    state = build("hgap").state_dict()
    with pytest.raises(RuntimeError, match="size mismatch"):
        build_agent("hgap", obs_space(6, own_dim=OWN_DIM + 1), **{**SMALL_CFG["hgap"]}).load_state_dict(state)


def test_initial_policy_is_near_uniform_and_centred() -> None:
    """Small-gain output heads: near-zero move means and engagement logits at init."""
    for name in AGENT_NAMES:
        net = build_agent(name, obs_space(6), feature_names=feature_names())
        own, entities, mask = (
            t.float() if t.is_floating_point() else t
            for t in random_obs(Layout(1, 3, 2), 8, torch.Generator().manual_seed(0))
        )
        with torch.no_grad():
            out = net(own, entities, mask, net.initial_state(8))
        assert out.move_mean.abs().max() < 0.1, name
        assert out.engage_logits.abs().max() < 0.5, name
        # the log-std is a state-dependent head with a small-gain weight and bias init_log_std
        torch.testing.assert_close(out.move_log_std, torch.full((8, 2), -0.5), atol=0.01, rtol=0)


@pytest.mark.parametrize("name", AGENT_NAMES)
def test_unroll_encodes_once_and_equals_stepping_forward(name: str) -> None:
    """``unroll_steps`` (``encode`` over all steps at once, ``decode`` step by step) computes what ``forward``
    step by step computes, hidden resets included, and so do the gradients."""
    U, L, N, layout = 3, 4, 2, Layout(2, 3, 1)
    net = build_random(name, layout.m).double()
    gen = torch.Generator().manual_seed(1)
    own, entities, mask = (x.view(U, L, N, *x.shape[1:]) for x in random_obs(layout, U * L * N, gen))
    starts = torch.tensor([[False, True, False, False], [False, False, False, True], [True, False, True, False]])
    hidden0 = torch.randn(U, N, net.hidden_dim, generator=gen, dtype=torch.float64)

    mean, log_std, logits = unroll_steps(net, own, entities, mask, starts, hidden0)
    grads = torch.autograd.grad((mean.sum() + log_std.sum() + logits.sum()), list(net.parameters()), allow_unused=True)

    h, stepped = hidden0.reshape(U * N, -1), []
    for step in range(L):
        h = h * (~starts[:, step]).repeat_interleave(N).unsqueeze(-1)
        out = net(own[:, step].reshape(U * N, -1), entities[:, step].reshape(U * N, layout.m, -1),
                  mask[:, step].reshape(U * N, -1), h)
        h = out.hidden
        stepped.append(tuple(x.view(U, N, -1) for x in (out.move_mean, out.move_log_std, out.engage_logits)))
    expected = [torch.stack(xs, 1) for xs in zip(*stepped)]
    for got, want in zip((mean, log_std, logits), expected):
        torch.testing.assert_close(got, want, rtol=1e-12, atol=1e-12)
    want_grads = torch.autograd.grad(sum(x.sum() for x in expected), list(net.parameters()), allow_unused=True)
    for got, want in zip(grads, want_grads):
        assert (got is None) == (want is None)
        if got is not None:
            torch.testing.assert_close(got, want, rtol=1e-10, atol=1e-12)
