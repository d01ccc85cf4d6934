"""The direction of every learning signal: one small update moves what it should, the way it should.

Shape, finiteness and "training runs" checks cannot see a flipped sign in a loss term or a gradient estimator;
these can. Each test builds a tiny batch, takes one optimiser step and checks the quantity the term is there to
move: the taken actions' log-probabilities (PPO's surrogate, and its clipping), each action part's entropy, the
critics' fit to their targets, MADDPG's actor against its critic, and the straight-through estimator's gradient.
"""

from __future__ import annotations

import copy
import dataclasses
import math

import numpy as np
import pytest
import torch
from nets_helpers import randomise_parameters
from test_mappo import _random_rollout, _tiny_setup

import hgap_mj
from hgap_mj.algos import maddpg
from hgap_mj.algos.buffers import Rollout
from hgap_mj.algos.mappo import MAPPOConfig, policy_distribution, ppo_update
from hgap_mj.algos.optimisers import Optimisers
from hgap_mj.algos.value_targets import critic_values, n_step_targets
from hgap_mj.nets import HybridActionDist
from hgap_mj.nets.base import unroll_steps
from hgap_mj.nets.distributions import gumbel_softmax_st


# ------------------------------------------------------------------------------------------ MAPPO
def _policy_terms(actor, buf: Rollout, cfg: MAPPOConfig) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor]:
    """The taken actions' log-probabilities, the move and engage entropies and the active mask, chunked as
    ``ppo_update`` sees them."""
    ch = buf.chunks(cfg.chunk_length)
    with torch.no_grad():
        dist = policy_distribution(actor, ch)
        entropy = dist.entropy()
        return dist.log_prob(ch["move"], ch["engage"]).total, entropy.move, entropy.engage, ch["active"]


def _on_policy_rollout(env, actor, cfg: MAPPOConfig, seed: int = 0) -> Rollout:
    """A random rollout whose engagements are allowed options and whose recorded log-probabilities are the actor's
    own, so that every probability ratio starts at 1."""
    buf = _random_rollout(env, actor, seed=seed)
    g = torch.Generator().manual_seed(seed + 1)
    scores = torch.rand(buf.engage_mask.shape, generator=g).masked_fill(~buf.engage_mask, -1.0)
    buf.engage.copy_(scores.argmax(-1))
    logp, *_ = _policy_terms(actor, buf, cfg)
    T, B = buf.logp.shape[:2]
    L = cfg.chunk_length  # chunk_view's inverse: (K·B, L, N) -> (T, B, N)
    buf.logp.copy_(logp.reshape(T // L, B, L, -1).transpose(1, 2).reshape(buf.logp.shape))
    return buf


def _one_update(actor, critic, buf: Rollout, cfg: MAPPOConfig, lr: float = 1e-3) -> dict[str, float]:
    opt = Optimisers(torch.optim.Adam(actor.parameters(), lr=lr), torch.optim.Adam(critic.parameters(), lr=lr))
    return ppo_update(actor, critic, opt, None, buf, cfg, np.random.default_rng(0))


@pytest.fixture
def on_policy():
    env, cfg, actor, critic = _tiny_setup()
    cfg = dataclasses.replace(cfg, epochs=1, minibatch_size=10_000, ent_coef_move=0.0, ent_coef_engage=0.0)
    return env, cfg, actor, critic, _on_policy_rollout(env, actor, cfg)


def test_recorded_log_probs_are_the_actors_so_ratios_start_at_one(on_policy) -> None:
    env, cfg, actor, critic, buf = on_policy
    logp, *_ = _policy_terms(actor, buf, cfg)
    assert torch.equal(logp, buf.chunks(cfg.chunk_length)["logp"])


@pytest.mark.parametrize("sign", [1.0, -1.0])
def test_the_surrogate_raises_the_log_prob_of_actions_with_positive_advantage_and_lowers_negative(on_policy,
                                                                                                  sign) -> None:
    env, cfg, actor, critic, buf = on_policy
    buf.advantages.fill_(sign)
    before, _, _, active = _policy_terms(actor, buf, cfg)
    _one_update(actor, critic, buf, cfg)
    after, *_ = _policy_terms(actor, buf, cfg)
    change = (after - before)[active].mean()
    assert sign * change > 1e-3, f"advantage {sign:+}: mean change of the taken actions' log-prob {change:.2e}"


@pytest.mark.parametrize("log_ratio, advantage", [(0.5, 1.0), (-0.5, -1.0)], ids=["above 1+clip", "below 1-clip"])
def test_a_ratio_clipped_in_the_advantages_direction_gives_no_policy_gradient(on_policy, log_ratio: float,
                                                                              advantage: float) -> None:
    """A ratio e^±0.5 beyond ``1 ± clip_coef`` (0.2) in its advantage's direction: PPO's min picks the clipped,
    constant term, so the policy does not move; against the opposite advantage it is not clipped, and it moves."""
    env, cfg, actor, critic, buf = on_policy
    buf.logp.sub_(log_ratio)
    buf.advantages.fill_(advantage)
    before = {k: v.clone() for k, v in actor.state_dict().items()}
    _one_update(actor, critic, buf, cfg)
    assert all(torch.equal(before[k], v) for k, v in actor.state_dict().items())
    buf.advantages.fill_(-advantage)
    before_logp, _, _, active = _policy_terms(actor, buf, cfg)
    _one_update(actor, critic, buf, cfg)
    after_logp, *_ = _policy_terms(actor, buf, cfg)
    assert -advantage * (after_logp - before_logp)[active].mean() > 1e-3


def test_the_reported_ppo_terms_are_means_over_the_alive_agent_steps(on_policy) -> None:
    env, cfg, actor, critic, buf = on_policy
    buf.active[:, :, 0] = False  # agent 0 is dead throughout: it counts in no mean
    buf.logp[:, ::2].sub_(0.5)  # ratio e^0.5 (beyond 1 + clip_coef) in every other arena, 1 in the rest
    beyond = torch.zeros(buf.logp.shape, dtype=torch.bool)
    beyond[:, ::2] = True
    beyond = beyond[buf.active]
    _, ent_move, ent_engage, active = _policy_terms(actor, buf, cfg)
    with torch.no_grad():
        std = policy_distribution(actor, buf.chunks(cfg.chunk_length)).move_std.mean(-1)
    out = _one_update(actor, critic, buf, cfg, lr=0.0)
    assert out["loss/entropy_move"] == pytest.approx(float(ent_move[active].mean()), rel=1e-5)
    assert out["loss/entropy_engage"] == pytest.approx(float(ent_engage[active].mean()), rel=1e-5)
    assert out["stats/move_std"] == pytest.approx(float(std[active].mean()), rel=1e-5)
    share = beyond.double().mean().item()
    assert 0 < share < 1
    assert out["stats/approx_kl"] == pytest.approx(share * (math.exp(0.5) - 1 - 0.5), rel=1e-4)  # E[(r - 1) - log r]
    assert out["stats/clipfrac"] == pytest.approx(share, rel=1e-6)


def test_a_minibatch_of_dead_agents_only_gives_zero_losses_and_leaves_the_nets(on_policy) -> None:
    env, cfg, actor, critic, buf = on_policy
    buf.active.fill_(False)
    before = [{k: v.clone() for k, v in net.state_dict().items()} for net in (actor, critic)]
    out = _one_update(actor, critic, buf, cfg)
    assert out["loss/policy"] == out["loss/value"] == out["loss/entropy_move"] == 0.0
    for net, old in zip((actor, critic), before):
        assert all(torch.equal(old[k], v) for k, v in net.state_dict().items())


@pytest.mark.parametrize("value_clip_coef", [0.0, 0.2])
@pytest.mark.parametrize("side", [1.0, -1.0])
def test_the_value_loss_is_the_huber_loss_clipped_around_the_old_values(on_policy, value_clip_coef: float,
                                                                        side: float) -> None:
    """MAPPO's value clipping: ``max(huber(R - V), huber(R - clip(V, V_old ± c)))``, off at ``c = 0``. The old
    values sit 1 behind the critic's and the returns 1-2 beyond them, so clipping moves every error."""
    env, cfg, actor, critic, buf = on_policy
    cfg = dataclasses.replace(cfg, value_clip_coef=value_clip_coef)
    T = buf.length
    with torch.no_grad():
        v = critic_values(critic, buf.state_own[:T], buf.state_entities[:T])
    u = torch.rand(v.shape, generator=torch.Generator().manual_seed(0))
    buf.values.copy_(v - side)
    buf.returns.copy_(v + side * (1 + u))
    err = (buf.returns - v).double()
    if value_clip_coef > 0:
        clipped_err = (buf.returns - (buf.values + side * value_clip_coef)).double()
        err = torch.maximum(err.abs(), clipped_err.abs())
    huber = torch.where(err.abs() <= cfg.huber_delta, 0.5 * err.square(), cfg.huber_delta * (err.abs() - 0.5 * cfg.huber_delta))
    out = _one_update(actor, critic, buf, cfg, lr=0.0)
    assert out["loss/value"] == pytest.approx(float(huber[buf.active].mean()), rel=1e-5)


@pytest.mark.parametrize("part", ["move", "engage"])
def test_each_entropy_bonus_raises_its_own_parts_entropy(on_policy, part: str) -> None:
    """From random weights: the initial engagement logits are (almost) uniform, at the entropy's maximum."""
    env, cfg, actor, critic, buf = on_policy
    randomise_parameters(actor, seed=1)
    buf.advantages.zero_()
    cfg = dataclasses.replace(cfg, **{f"ent_coef_{part}": 1.0})
    _, move_before, engage_before, active = _policy_terms(actor, buf, cfg)
    _one_update(actor, critic, buf, cfg)
    _, move_after, engage_after, _ = _policy_terms(actor, buf, cfg)
    before, after = (move_before, move_after) if part == "move" else (engage_before, engage_after)
    assert (after - before)[active].mean() > 1e-3, f"{part} entropy {before[active].mean():.4f} -> {after[active].mean():.4f}"


def test_no_entropy_bonus_and_no_advantage_leave_the_actor_unchanged(on_policy) -> None:
    env, cfg, actor, critic, buf = on_policy
    buf.advantages.zero_()
    before = {k: v.clone() for k, v in actor.state_dict().items()}
    _one_update(actor, critic, buf, cfg)
    assert all(torch.equal(before[k], v) for k, v in actor.state_dict().items())


@pytest.mark.parametrize("value_clip_coef", [0.0, 10.0])
def test_the_value_loss_moves_the_critic_towards_the_returns(on_policy, value_clip_coef: float) -> None:
    env, cfg, actor, critic, buf = on_policy
    cfg = dataclasses.replace(cfg, value_clip_coef=value_clip_coef)
    buf.advantages.zero_()
    buf.returns.copy_(torch.linspace(-3.0, 3.0, buf.returns.numel()).view_as(buf.returns))
    active = buf.active

    def fit() -> float:
        with torch.no_grad():
            v = critic_values(critic, buf.state_own[:-1], buf.state_entities[:-1])
        return float((v - buf.returns)[active].square().mean())

    buf.values.copy_(critic_values(critic, buf.state_own[:-1], buf.state_entities[:-1]).detach())
    before = fit()
    _one_update(actor, critic, buf, cfg, lr=1e-2)
    assert fit() < before - 1e-3, f"squared error {before:.4f} -> {fit():.4f}"


# ------------------------------------------------------------------------------------------ MADDPG
@pytest.fixture
def maddpg_batch():
    env = hgap_mj.make_vec_env("arena_3v3", 4, nthread=1, opponent="static", episode_limit=40)
    cfg = maddpg.MADDPGConfig.from_any({
        "task": {"name": "arena_3v3"}, "num_envs": 4, "sequence_length": 6, "burn_in": 2, "batch_size": 4,
        "model": {"name": "hgap", "embed_dim": 16, "hidden_dim": 16, "hyper_hidden_dim": 8},
        "critic": {"name": "hgap", "embed_dim": 16, "hidden_dim": 16, "hyper_hidden_dim": 8, "hyper_rank": None},
        "action_reg": 0.0, "n_step": 3})
    torch.manual_seed(0)
    algo = maddpg.MADDPG(cfg, env)
    for it in range(3):  # fill the replay with a few sequences of real env steps
        algo.iteration(it, 3, lambda steps: None)
    batch = algo.replay.sample(cfg.batch_size, np.random.default_rng(1))
    return cfg, algo.nets, batch


def _q_of_policy(nets: maddpg.Nets, critic, batch, cfg) -> float:
    """Mean ``Q(s, μ(o))`` over the trained steps, with the Gumbel noise fixed."""
    torch.manual_seed(123)
    trained = slice(cfg.burn_in, batch["move"].shape[1])
    with torch.no_grad():
        move, engage, _ = maddpg.unroll_actions(nets.actor, batch, trained, cfg.gumbel_tau)
        return float(maddpg.q_values(critic, batch, trained, move, engage).mean())


def test_the_maddpg_actor_step_climbs_the_critic_it_was_taken_on(maddpg_batch) -> None:
    cfg, nets, batch = maddpg_batch
    frozen = copy.deepcopy(nets.critic)  # the critic the actor's gradient is taken on, before its own step
    before = _q_of_policy(nets, frozen, batch, cfg)
    opt = Optimisers(torch.optim.Adam(nets.actor.parameters(), lr=1e-3),
                            torch.optim.Adam(nets.critic.parameters(), lr=1e-3))
    torch.manual_seed(7)
    out = maddpg.maddpg_update(nets, opt, batch, cfg)
    assert out["stats/updates"] == 1
    after = _q_of_policy(nets, frozen, batch, cfg)
    assert after > before + 1e-4, f"Q(s, μ(o)) under the pre-update critic: {before:.5f} -> {after:.5f}"


def _td_errors(nets: maddpg.Nets, batch, cfg) -> torch.Tensor:
    """``Q(s, a) - target`` of the steps with a target, the Gumbel noise of the target actions seeded as the update
    that follows it draws them."""
    K, S = cfg.burn_in, batch["move"].shape[1]
    trained, following = slice(K, S), slice(K + 1, S + 1)
    torch.manual_seed(5)
    with torch.no_grad():
        move_next, engage_next, _ = maddpg.unroll_actions(nets.target_actor, batch, following, cfg.gumbel_tau,
                                                          greedy=cfg.target_engage == "greedy")
        if cfg.target_noise > 0:
            move_next = maddpg.smoothed(move_next, cfg.target_noise, cfg.target_noise_clip)
        q_next = maddpg.q_values(nets.target_critic, batch, following, move_next, engage_next)
        target, valid = n_step_targets(cfg.reward_scale * batch["reward"][:, trained],
                                       batch["terminated"][:, trained], batch["truncated"][:, trained],
                                       q_next, cfg.gamma, cfg.n_step)
        engage = torch.nn.functional.one_hot(batch["engage"][:, trained], batch["engage_mask"].shape[-1])
        q = maddpg.q_values(nets.critic, batch, trained, batch["move"][:, trained], engage.to(q_next.dtype))
        learn = batch["active"][:, trained] & valid.unsqueeze(-1)
        return (q - target)[learn]


def test_the_maddpg_critic_step_moves_q_towards_its_td_targets(maddpg_batch) -> None:
    cfg, nets, batch = maddpg_batch
    opt = Optimisers(torch.optim.Adam(nets.actor.parameters(), lr=0.0),
                            torch.optim.Adam(nets.critic.parameters(), lr=1e-2))
    cfg = dataclasses.replace(cfg, tau=1e-9)  # the targets stay (almost) where they were
    before = float(_td_errors(nets, batch, cfg).square().mean())
    torch.manual_seed(5)
    maddpg.maddpg_update(nets, opt, batch, cfg)
    after = float(_td_errors(nets, batch, cfg).square().mean())
    assert after < before - 1e-4, f"squared TD error {before:.5f} -> {after:.5f}"


@pytest.mark.parametrize("huber_delta", [0.5, 1e6])
def test_the_maddpg_critic_loss_is_the_huber_loss_of_its_td_errors_at_huber_delta(maddpg_batch,
                                                                                   huber_delta: float) -> None:
    cfg, nets, batch = maddpg_batch
    cfg = dataclasses.replace(cfg, huber_delta=huber_delta)
    batch = {**batch, "reward": 3 * torch.randn(batch["reward"].shape, generator=torch.Generator().manual_seed(0))}
    err = _td_errors(nets, batch, cfg).abs().double()
    assert (err < 1).any() and (err > 2).any()
    opt = Optimisers(torch.optim.Adam(nets.actor.parameters(), lr=0.0), torch.optim.Adam(nets.critic.parameters(), lr=0.0))
    torch.manual_seed(5)
    out = maddpg.maddpg_update(nets, opt, batch, cfg)
    d = huber_delta
    expected = torch.where(err <= d, 0.5 * err.square(), d * (err - 0.5 * d)).mean()
    assert out["loss/critic"] == pytest.approx(float(expected), rel=1e-5)


@pytest.mark.parametrize("target_engage,target_noise", [("greedy", 0.0), ("sampled", 0.3), ("greedy", 0.3)])
def test_the_maddpg_td_targets_take_greedy_engagements_and_smoothed_moves_when_asked(maddpg_batch, target_engage: str,
                                                                                     target_noise: float) -> None:
    """``target_engage=greedy`` and ``target_noise`` change the targets the critic's loss is measured against, and
    only them: the loss equals the Huber loss of the TD errors against targets built that way."""
    cfg, nets, batch = maddpg_batch
    batch = {**batch, "engage_mask": torch.ones_like(batch["engage_mask"])}  # every target allowed: choices to differ
    cfg = dataclasses.replace(cfg, target_engage=target_engage, target_noise=target_noise, target_noise_clip=0.4)
    err = _td_errors(nets, batch, cfg).abs().double()
    default = _td_errors(nets, batch, dataclasses.replace(cfg, target_engage="sampled", target_noise=0.0))
    assert not torch.equal(err, default.abs().double())
    opt = Optimisers(torch.optim.Adam(nets.actor.parameters(), lr=0.0), torch.optim.Adam(nets.critic.parameters(), lr=0.0))
    torch.manual_seed(5)
    out = maddpg.maddpg_update(nets, opt, batch, cfg)
    d = cfg.huber_delta
    expected = torch.where(err <= d, 0.5 * err.square(), d * (err - 0.5 * d)).mean()
    assert out["loss/critic"] == pytest.approx(float(expected), rel=1e-5)


def test_greedy_target_engagements_are_the_one_hot_of_the_deterministic_choice(maddpg_batch) -> None:
    cfg, nets, batch = maddpg_batch
    mask = torch.rand(batch["engage_mask"].shape, generator=torch.Generator().manual_seed(0)) < 0.6
    batch = {**batch, "engage_mask": mask | (torch.arange(mask.shape[-1]) == 0)}  # some targets allowed, "none" always
    steps = slice(cfg.burn_in, batch["move"].shape[1])
    with torch.no_grad():
        move, engage, mean = maddpg.unroll_actions(nets.target_actor, batch, steps, cfg.gumbel_tau, greedy=True)
        again = maddpg.unroll_actions(nets.target_actor, batch, steps, cfg.gumbel_tau, greedy=True)[1]
        sampled = maddpg.unroll_actions(nets.target_actor, batch, steps, cfg.gumbel_tau)[0]
    torch.testing.assert_close(move, sampled, rtol=0, atol=0)  # the move is the same tanh(mean) either way
    assert torch.equal(engage, again)  # no noise
    assert torch.equal(engage.sum(-1), torch.ones_like(engage.sum(-1)))
    assert not (engage.bool() & ~batch["engage_mask"][:, steps]).any()
    K = cfg.burn_in + engage.shape[1]
    obs_entities = batch["entities"][:, :K] * batch["entity_mask"][:, :K].unsqueeze(-1)
    with torch.no_grad():
        mu, log_std, logits = unroll_steps(nets.target_actor, batch["own"][:, :K], obs_entities,
                                           batch["entity_mask"][:, :K], batch["starts"][:, :K], batch["hidden"][:, 0])
    mode = HybridActionDist(mu[:, steps], log_std[:, steps], logits[:, steps], batch["engage_mask"][:, steps]).mode()
    assert torch.equal(engage.argmax(-1), mode.engage) and (mode.engage > 0).any() and (mode.engage == 0).any()


def test_target_smoothing_perturbs_each_move_by_at_most_its_clip_and_stays_a_valid_command() -> None:
    torch.manual_seed(0)
    move = torch.rand(20000, 2) * 2 - 1
    out = maddpg.smoothed(move, std=0.3, clip=0.2)
    assert ((out - move).abs() <= 0.2 + 1e-7).all() and (out.abs() <= 1).all()
    inside = (move.abs() < 0.5).all(-1)  # far from the bounds: the clip binds ((0.2 / 0.3) std: 50% clipped)
    assert ((out - move)[inside].abs() > 0.2 - 1e-6).float().mean() == pytest.approx(0.505, abs=0.02)
    wide = maddpg.smoothed(torch.zeros(20000, 2), std=0.1, clip=10.0)
    assert float(wide.std()) == pytest.approx(0.1, rel=0.03)


def test_the_action_regulariser_pulls_the_actors_pre_squash_means_towards_zero(maddpg_batch) -> None:
    cfg, nets, batch = maddpg_batch
    cfg = dataclasses.replace(cfg, action_reg=1e3)  # dominates the critic's term
    trained = slice(cfg.burn_in, batch["move"].shape[1])

    def mean_square() -> float:
        with torch.no_grad():
            return float(maddpg.unroll_actions(nets.actor, batch, trained, cfg.gumbel_tau)[2].square().mean())

    before = mean_square()
    opt = Optimisers(torch.optim.Adam(nets.actor.parameters(), lr=1e-3), torch.optim.Adam(nets.critic.parameters(), lr=0.0))
    maddpg.maddpg_update(nets, opt, batch, cfg)
    after = mean_square()
    assert after < 0.9 * before, f"mean squared pre-squash move mean {before:.4f} -> {after:.4f}"


def test_the_action_regulariser_counts_the_alive_learners_only(maddpg_batch) -> None:
    cfg, nets, batch = maddpg_batch
    batch = {**batch, "active": batch["active"].clone()}
    batch["active"][:, :, 0] = False  # learner 0 is dead: its means are no part of the loss
    trained = slice(cfg.burn_in, batch["move"].shape[1])
    opt = Optimisers(torch.optim.Adam(nets.actor.parameters(), lr=0.0), torch.optim.Adam(nets.critic.parameters(), lr=0.0))

    def actor_loss(action_reg: float) -> float:
        torch.manual_seed(5)
        return maddpg.maddpg_update(nets, opt, batch, dataclasses.replace(cfg, action_reg=action_reg, tau=0.0))["loss/actor"]

    with torch.no_grad():
        square = maddpg.unroll_actions(nets.actor, batch, trained, cfg.gumbel_tau)[2].square().mean(-1)
    alive = batch["active"][:, trained]
    assert actor_loss(1e4) - actor_loss(0.0) == pytest.approx(1e4 * float(square[alive].mean()), rel=1e-4)


def test_a_non_finite_maddpg_loss_skips_the_update_and_changes_nothing(maddpg_batch) -> None:
    cfg, nets, batch = maddpg_batch
    batch = {**batch, "reward": batch["reward"].clone()}
    batch["reward"][0, cfg.burn_in] = float("nan")
    opt = Optimisers(torch.optim.Adam(nets.actor.parameters(), lr=1e-3), torch.optim.Adam(nets.critic.parameters(), lr=1e-3))
    before = copy.deepcopy(nets)
    assert maddpg.maddpg_update(nets, opt, batch, cfg) == {"stats/updates": 0, "stats/skipped_updates": 1}
    for net in ("actor", "critic", "target_actor", "target_critic"):
        for (name, a), b in zip(getattr(nets, net).state_dict().items(), getattr(before, net).state_dict().values()):
            assert torch.equal(a, b), f"{net}.{name} changed"


@pytest.mark.parametrize("shape", [(64, 5), (4, 16, 5)], ids=["B,K", "U,l,K"])
def test_straight_through_gradient_is_the_softmax_jacobian_of_the_allowed_options(shape: tuple[int, ...]) -> None:
    """``∂(w·y)/∂z_k = s_k (w_k − s·w) / tau`` with ``s = softmax((z + g) / tau)`` over the allowed options, and
    0 on masked ones: gradient ascent on ``w·y`` raises the best option's probability."""
    torch.manual_seed(0)
    logits = torch.randn(shape, dtype=torch.float64, requires_grad=True)
    mask = torch.rand(shape) < 0.6
    w = torch.randn(shape, dtype=torch.float64)
    tau = 0.7
    y = gumbel_softmax_st(logits, mask, tau, generator=torch.Generator().manual_seed(3))
    (y * w).sum().backward()

    allowed = mask.clone()
    allowed[..., 0] = True
    u = torch.rand(logits.shape, generator=torch.Generator().manual_seed(3), dtype=logits.dtype)
    exponential = -torch.log(u.clamp(min=1e-20))
    g = -torch.log(exponential.clamp(min=1e-20))
    s = torch.softmax(((logits.detach() + g) / tau).masked_fill(~allowed, -torch.inf), -1)
    expected = s * (w - (s * w).sum(-1, keepdim=True)) / tau
    torch.testing.assert_close(logits.grad, expected.masked_fill(~allowed, 0.0))
    assert torch.equal(y.detach().argmax(-1), s.argmax(-1))


def _noisy_moves(actor, correlation: float, steps: int, std: float = 0.3, seed: int = 0):
    """Runs MADDPG's exploration ``steps`` times on one fixed batch of arena_3v3 observations; returns the inputs'
    deterministic action, and per step the noise, the env's move and engage commands."""
    env = hgap_mj.make_vec_env("arena_3v3", 8, nthread=1, opponent="static")
    obs, _ = env.reset(seed=0)
    inputs = {k: torch.as_tensor(obs[k]).flatten(0, 1) for k in ("own", "entities", "entity_mask", "engage_mask")}
    inputs["engage_mask"] = torch.ones_like(inputs["engage_mask"])  # every option open: the draws show
    hidden = actor.initial_state(inputs["own"].shape[0])
    gen = torch.Generator().manual_seed(seed)
    explore = maddpg.NoisyMoves(actor, env.num_agents, std, torch.randn(inputs["own"].shape[0], 2, generator=gen),
                                correlation)
    with torch.no_grad():
        mode = maddpg.act(actor, inputs, hidden, deterministic=True).action
        out = []
        for _ in range(steps):
            _, move, engage = explore(inputs, hidden, gen)
            out.append((explore.noise.clone(), move.flatten(0, 1), engage.flatten()))
    return mode, out


def test_maddpgs_exploration_noise_is_a_unit_variance_ar1_process_of_its_correlation(maddpg_batch) -> None:
    _, nets, _ = maddpg_batch
    _, out = _noisy_moves(nets.actor, correlation=0.9, steps=400)
    noise = torch.stack([n for n, _, _ in out]).double()  # (T, B·N, 2), started at unit variance
    assert noise.var().item() == pytest.approx(1.0, abs=0.15)
    lag1 = (noise[1:] * noise[:-1]).mean() / noise.square().mean()
    assert lag1.item() == pytest.approx(0.9, abs=0.03)


def test_maddpgs_exploring_move_is_the_deterministic_move_plus_scaled_noise_clipped(maddpg_batch) -> None:
    _, nets, _ = maddpg_batch
    mode, out = _noisy_moves(nets.actor, correlation=0.5, steps=3, std=0.3)
    for noise, move, engage in out:
        torch.testing.assert_close(move, (mode.move + 0.3 * noise).clamp(-1.0, 1.0))
        assert move.abs().max() <= 1.0


def test_maddpgs_exploring_engagements_come_from_the_collectors_generator(maddpg_batch) -> None:
    _, nets, _ = maddpg_batch
    torch.manual_seed(1)
    _, a = _noisy_moves(nets.actor, correlation=0.5, steps=5)
    torch.manual_seed(2)  # another state of torch's global RNG: the same draws
    _, b = _noisy_moves(nets.actor, correlation=0.5, steps=5)
    assert all(torch.equal(x[2], y[2]) for x, y in zip(a, b))
    assert len({tuple(e.tolist()) for _, _, e in a}) > 1  # engagements are sampled, not the mode


@pytest.mark.parametrize("shape", [(3, 2), (2, 3, 4, 2)], ids=["N,D", "U,l,N,D"])
def test_every_learner_sees_the_joint_action_with_gradient_through_its_own_only(shape: tuple[int, ...]) -> None:
    """MADDPG's per-agent policy gradient: view ``i`` of ``own_gradient_only`` holds every learner's action, and
    only learner ``i``'s action carries gradient in it."""
    torch.manual_seed(0)
    x = torch.randn(shape, dtype=torch.float64, requires_grad=True)
    views = maddpg.own_gradient_only(x)
    n = shape[-2]
    assert views.shape == (*shape[:-2], n, n, shape[-1])
    assert torch.equal(views.detach(), x.detach().unsqueeze(-3).expand_as(views))
    for i in range(n):
        (grad,) = torch.autograd.grad(views[..., i, :, :].sum(), x, retain_graph=True)
        own = torch.zeros(n, 1, dtype=x.dtype)
        own[i] = 1.0
        torch.testing.assert_close(grad, own.expand(shape).clone(), rtol=0, atol=0)


def test_the_exploration_noise_decays_linearly_from_its_start_to_its_end_then_holds() -> None:
    cfg = maddpg.MADDPGConfig(noise_start=0.5, noise_end=0.1, noise_decay_steps=1000)
    assert [maddpg.noise_std(cfg, s) for s in (0, 250, 500, 1000, 5000)] == pytest.approx([0.5, 0.4, 0.3, 0.1, 0.1])


def test_the_maddpg_update_replays_what_the_actor_observed_from_its_recorded_hidden_state(maddpg_batch) -> None:
    """``unroll_actions`` re-acts on a replayed sequence as the actor acted on it: on the sensed rows only (the replay
    holds the true rows), from the hidden state recorded at the sequence's first step, reset at episode starts.
    The reference steps ``AgentNet.forward`` one env step at a time."""
    cfg, nets, batch = maddpg_batch
    batch = dict(batch)
    g = torch.Generator().manual_seed(0)
    batch["entity_mask"] = batch["entity_mask"] & (torch.rand(batch["entity_mask"].shape, generator=g) < 0.7)
    batch["starts"] = batch["starts"].clone()
    batch["starts"][::2, cfg.burn_in + 1] = True  # an episode that starts inside the trained steps of some units
    assert (~batch["entity_mask"]).any()
    U, S, N = batch["own"].shape[:3]
    trained = slice(cfg.burn_in, S)
    with torch.no_grad():
        move, _, mean = maddpg.unroll_actions(nets.actor, batch, trained, cfg.gumbel_tau)
        h = batch["hidden"][:, 0].reshape(U * N, -1)
        means = []
        for t in range(S):
            h = h * (~batch["starts"][:, t]).repeat_interleave(N).unsqueeze(-1)
            out = nets.actor(batch["own"][:, t].reshape(U * N, -1), batch["entities"][:, t].flatten(0, 1),
                             batch["entity_mask"][:, t].flatten(0, 1), h)
            means.append(out.move_mean.view(U, N, 2))
            h = out.hidden
    expected = torch.stack(means, 1)[:, trained]
    torch.testing.assert_close(mean, expected)
    torch.testing.assert_close(move, torch.tanh(expected))


def test_a_dead_learners_move_does_not_reach_the_critic(maddpg_batch) -> None:
    """A dead robot's wheels are braked whatever its actor outputs, so ``q_values`` must not see that output."""
    cfg, nets, batch = maddpg_batch
    batch = dict(batch)
    batch["active"] = batch["active"].clone()
    batch["active"][:, :, 0] = False  # learner 0 is dead at every step
    S = batch["move"].shape[1]
    trained = slice(cfg.burn_in, S)
    g = torch.Generator().manual_seed(0)
    engage = torch.nn.functional.one_hot(batch["engage"][:, trained], batch["engage_mask"].shape[-1]).float()
    move = torch.rand(batch["move"][:, trained].shape, generator=g) * 2 - 1
    braked = move.clone()
    braked[:, :, 0] = 0.0
    with torch.no_grad():
        q = maddpg.q_values(nets.critic, batch, trained, move, engage)
        q_braked = maddpg.q_values(nets.critic, batch, trained, braked, engage)
        batch["active"][:, :, 0] = True
        q_alive = maddpg.q_values(nets.critic, batch, trained, move, engage)
    torch.testing.assert_close(q, q_braked, rtol=0, atol=0)
    assert not torch.allclose(q_alive, q)  # the move does reach it while the learner lives


def test_the_value_losss_huber_is_quadratic_within_delta_and_linear_beyond() -> None:
    from hgap_mj.algos.mappo import huber

    err = torch.tensor([-3.0, -1.0, 0.0, 0.5, 2.0, 4.0], dtype=torch.float64)
    assert huber(err, 2.0).tolist() == [4.0, 0.5, 0.0, 0.125, 2.0, 6.0]  # 2·(|e| − 1) beyond |e| = 2
