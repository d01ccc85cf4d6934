"""Hybrid action distribution TanhNormal(move) × MaskedCategorical(engage)."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch
from hypothesis import given, settings
from hypothesis import strategies as st

from hgap_mj.nets.distributions import ActionTerms, HybridActionDist

seeds = st.integers(0, 2**31 - 1)


def random_dist(seed: int, batch: int = 4, options: int = 6, mask_p: float = 0.5, requires_grad: bool = False):
    gen = torch.Generator().manual_seed(seed)
    mean = (torch.randn(batch, 2, generator=gen, dtype=torch.float64)).requires_grad_(requires_grad)
    log_std = (torch.randn(batch, 2, generator=gen, dtype=torch.float64) * 0.5 - 0.5).requires_grad_(requires_grad)
    logits = (torch.randn(batch, options, generator=gen, dtype=torch.float64) * 2).requires_grad_(requires_grad)
    mask = torch.rand(batch, options, generator=gen) < mask_p
    return HybridActionDist(mean, log_std, logits, mask), (mean, log_std, logits, mask), gen


def allowed(mask: torch.Tensor) -> torch.Tensor:
    out = mask.clone()
    out[..., 0] = True
    return out


@settings(max_examples=40, deadline=None)
@given(seed=seeds, options=st.integers(1, 9))
def test_categorical_entropy_and_probs_match_closed_form(seed: int, options: int) -> None:
    dist, (_, _, logits, mask), _ = random_dist(seed, options=options)
    ok = allowed(mask).numpy()
    x = np.where(ok, logits.numpy(), -np.inf)
    p = np.exp(x - x.max(-1, keepdims=True))
    p /= p.sum(-1, keepdims=True)
    np.testing.assert_allclose(dist.engage_probs.numpy(), p, atol=1e-12)
    assert (dist.engage_probs.numpy()[~ok] == 0.0).all(), "masked options have exactly zero probability"
    entropy = -np.where(ok, p * np.log(np.where(ok, p, 1.0)), 0.0).sum(-1)
    np.testing.assert_allclose(dist.entropy().engage.numpy(), entropy, atol=1e-12)


def reference_move(mean: torch.Tensor, log_std: torch.Tensor) -> torch.distributions.Distribution:
    """The move law built independently of the class: torch's Normal pushed through its TanhTransform."""
    base = torch.distributions.Normal(mean.detach(), log_std.detach().exp())
    return torch.distributions.TransformedDistribution(base, [torch.distributions.TanhTransform()])


@settings(max_examples=20, deadline=None)
@given(seed=seeds)
def test_log_prob_matches_torch_tanh_normal_and_numpy_categorical(seed: int) -> None:
    """Total log-prob = log-density of tanh(Normal) (torch.distributions) + masked categorical (numpy)."""
    dist, (mean, log_std, logits, mask), gen = random_dist(seed)
    raw = torch.randn(mean.shape, generator=gen, dtype=torch.float64) * 1.5
    engage = torch.multinomial(dist.engage_probs, 1, generator=gen).squeeze(-1)
    ok = allowed(mask).numpy()
    x = np.where(ok, logits.detach().numpy(), -np.inf)
    log_p = x - x.max(-1, keepdims=True)
    log_p = log_p - np.log(np.exp(log_p).sum(-1, keepdims=True))
    expected_move = reference_move(mean, log_std).log_prob(torch.tanh(raw)).sum(-1)
    expected_total = expected_move.numpy() + log_p[np.arange(4), engage.numpy()]
    lp = dist.log_prob(raw, engage)
    np.testing.assert_allclose(lp.total.detach().numpy(), expected_total, rtol=1e-7, atol=1e-7)


def test_log_prob_stays_exact_where_tanh_saturates() -> None:
    """At u = 12, tanh(u) rounds to 1 in float32, but the log-prob from the pre-squash sample is finite and exact."""
    mean, log_std = torch.full((1, 2), 11.0), torch.zeros(1, 2)
    dist = HybridActionDist(mean, log_std, torch.zeros(1, 3))
    raw = torch.full((1, 2), 12.0)
    lp = dist.log_prob(raw, torch.zeros(1, dtype=torch.long)).move
    expected = 2 * (-0.5 - 0.5 * math.log(2 * math.pi) - math.log(4 * math.exp(-24) / (1 + math.exp(-24)) ** 2))
    assert torch.isfinite(lp).all() and lp.item() == pytest.approx(expected, rel=1e-6)


@settings(max_examples=10, deadline=None)
@given(seed=seeds)
def test_move_density_matches_monte_carlo_histogram(seed: int) -> None:
    """P(a ∈ bin) from 40k sampled commands agrees with the integral of exp(log_prob) over the bin (each wheel)."""
    _, (mean, log_std, logits, _), gen = random_dist(seed, batch=1)
    n = 40_000
    big = HybridActionDist(mean.repeat(n, 1), log_std.repeat(n, 1), logits.repeat(n, 1))
    move = big.sample(generator=gen).move
    edges = torch.linspace(-1, 1, 11, dtype=torch.float64)
    u = torch.linspace(-12, 12, 40_001, dtype=torch.float64)  # integrate in pre-squash space: exact bins in a = tanh(u)
    for d in range(2):
        one = HybridActionDist(mean[:, d:d + 1].expand(len(u), 1), log_std[:, d:d + 1].expand(len(u), 1),
                               torch.zeros(len(u), 1))
        density_u = (one.log_prob(u.unsqueeze(-1), torch.zeros(len(u), dtype=torch.long)).move.exp()
                     * (1 - torch.tanh(u) ** 2))  # p(a) da = p(a(u)) a'(u) du
        for lo, hi in zip(edges[:-1], edges[1:]):
            inside = (torch.tanh(u) >= lo) & (torch.tanh(u) < hi)
            mass = float(density_u[inside].sum() * (u[1] - u[0]))
            freq = float(((move[:, d] >= lo) & (move[:, d] < hi)).double().mean())
            assert abs(freq - mass) < 0.015, (d, float(lo), freq, mass)


@settings(max_examples=10, deadline=None)
@given(seed=seeds)
def test_entropy_matches_monte_carlo_of_sample_log_probs(seed: int) -> None:
    """H = -E[log p(a)] per part, estimated over 20k samples of each batch element, within 5 standard errors of
    the estimate (a wide move std has heavy-tailed log-probs: at std 2.4 one standard error is ~0.02)."""
    dist, (mean, log_std, logits, mask), gen = random_dist(seed, batch=3)
    n = 20_000
    big = HybridActionDist(mean.repeat(n, 1), log_std.repeat(n, 1), logits.repeat(n, 1), mask.repeat(n, 1))
    action = big.sample(generator=gen)
    lp = big.log_prob(action.move_raw, action.engage)
    ent = dist.entropy()
    for part in ("move", "engage"):
        samples = -getattr(lp, part).view(n, 3)
        error = (samples.mean(0) - getattr(ent, part)).abs()
        bound = 5 * samples.std(0) / n ** 0.5 + 1e-3
        assert (error <= bound).all(), (part, error, bound)


@settings(max_examples=20, deadline=None)
@given(mean=st.floats(-3, 3), log_std=st.floats(-5, 0.5))
def test_move_entropy_quadrature_matches_dense_integration(mean: float, log_std: float) -> None:
    """The squashed Gaussian's entropy (24-node Gauss-Hermite) against a trapezoid rule on 400k points over
    ±12 std, for stds up to e^0.5 ≈ 1.65 (beyond, the quadrature's error grows: see HybridActionDist.entropy)."""
    dist = HybridActionDist(torch.tensor([[mean, mean]], dtype=torch.float64),
                            torch.tensor([[log_std, log_std]], dtype=torch.float64), torch.zeros(1, 1))
    std = math.exp(log_std)
    u = torch.linspace(mean - 12 * std, mean + 12 * std, 400_001, dtype=torch.float64)
    density = torch.exp(-0.5 * ((u - mean) / std) ** 2) / (std * math.sqrt(2 * math.pi))
    log_jacobian = 2 * (math.log(2) - u - torch.nn.functional.softplus(-2 * u))  # log(1 - tanh(u)^2), stably
    jacobian = float(torch.trapezoid(density * log_jacobian, u))
    exact = 2 * (0.5 + 0.5 * math.log(2 * math.pi) + log_std + jacobian)
    assert abs(float(dist.entropy().move[0]) - exact) < 1e-3


@settings(max_examples=20, deadline=None)
@given(seed=seeds)
def test_deterministic_move_is_each_wheels_median_command(seed: int) -> None:
    """mode().move = tanh(move_mean): half of 20k sampled commands lie below it, per wheel."""
    dist, (mean, log_std, logits, _), gen = random_dist(seed, batch=1)
    torch.testing.assert_close(dist.mode().move, torch.tanh(mean))
    n = 20_000
    big = HybridActionDist(mean.repeat(n, 1), log_std.repeat(n, 1), logits.repeat(n, 1))
    below = (big.sample(generator=gen).move < dist.mode().move).double().mean(0)
    torch.testing.assert_close(below, torch.full((2,), 0.5, dtype=torch.float64), atol=0.015, rtol=0)


def test_samples_are_valid_commands_and_saturated_commands_are_reachable() -> None:
    """Every sample lies in [-1, 1] (nothing to clip); a confident policy puts its mass next to full speed."""
    dist = HybridActionDist(torch.full((5000, 2), 4.0), torch.full((5000, 2), -1.0), torch.zeros(5000, 3))
    action = dist.sample(generator=torch.Generator().manual_seed(0))
    assert action.move.min() >= -1 and action.move.max() <= 1 and torch.isfinite(action.move).all()
    torch.testing.assert_close(action.move, torch.tanh(action.move_raw))
    assert action.move.mean() > 0.99 and dist.mode().move.min() > 0.999


def test_mask_respected_over_many_samples_and_frequencies_match() -> None:
    logits = torch.tensor([[0.0, 3.0, 1.0, 5.0, -1.0]], dtype=torch.float64).repeat(10_000, 1)
    mask = torch.tensor([[False, True, False, False, True]]).repeat(10_000, 1)  # option 0 is allowed anyway
    dist = HybridActionDist(torch.zeros(10_000, 2), torch.zeros(10_000, 2), logits, mask)
    engage = dist.sample(generator=torch.Generator().manual_seed(0)).engage
    assert engage.dtype == torch.int64
    assert set(engage.unique().tolist()) <= {0, 1, 4}
    freq = torch.bincount(engage, minlength=5).double() / 10_000
    torch.testing.assert_close(freq, dist.engage_probs[0], atol=0.02, rtol=0)  # ~4σ at n=10k


def test_none_is_always_allowed() -> None:
    logits = torch.tensor([[-50.0, 1.0, 2.0]])
    dist = HybridActionDist(torch.zeros(1, 2), torch.zeros(1, 2), logits, torch.zeros(1, 3, dtype=torch.bool))
    torch.testing.assert_close(dist.engage_probs, torch.tensor([[1.0, 0.0, 0.0]]))
    assert dist.mode().engage.item() == 0
    assert dist.entropy().engage.item() == 0.0


@settings(max_examples=30, deadline=None)
@given(seed=seeds, mask_p=st.floats(0.0, 1.0))
def test_gradients_are_finite_and_zero_on_masked_logits(seed: int, mask_p: float) -> None:
    dist, (mean, log_std, logits, mask), gen = random_dist(seed, mask_p=mask_p, requires_grad=True)
    action = dist.sample(generator=gen)
    lp, ent = dist.log_prob(action.move_raw, action.engage), dist.entropy()
    (lp.total.sum() + ent.total.sum()).backward()
    for tensor in (mean, log_std, logits):
        assert torch.isfinite(tensor.grad).all()
    assert (logits.grad[~allowed(mask)] == 0).all()
    assert torch.isfinite(lp.total).all() and torch.isfinite(ent.total).all()


def test_masked_action_gets_huge_but_finite_log_prob() -> None:
    mask = torch.tensor([[True, False, True]])
    dist = HybridActionDist(torch.zeros(1, 2), torch.zeros(1, 2), torch.zeros(1, 3), mask)
    lp = dist.log_prob(torch.zeros(1, 2), torch.tensor([1])).engage
    assert torch.isfinite(lp).all() and lp.item() < -1e30


def test_mode_fires_when_firing_is_more_likely_than_not() -> None:
    """Firing mass 0.6 split over two targets: the mode fires (at the likelier one), though "none" has the largest
    single probability; at firing mass 0.4 it holds fire; masked targets are never the mode."""
    p_fire = torch.tensor([[0.4, 0.35, 0.25, 0.0], [0.6, 0.3, 0.1, 0.0]], dtype=torch.float64)
    logits = torch.log(p_fire.clamp_min(1e-12))
    logits[:, 3] = 50.0  # the most likely option by far, but masked
    mask = torch.tensor([[True, True, True, False]] * 2)
    dist = HybridActionDist(torch.zeros(2, 2), torch.zeros(2, 2), logits, mask)
    assert dist.mode().engage.tolist() == [1, 0]


def test_arbitrary_leading_shape_and_broadcast_log_std() -> None:
    """(T, B) batches and a state-independent (2,) log-std; sizes come from the tensors."""
    mean, logits = torch.zeros(5, 3, 2), torch.zeros(5, 3, 8)
    dist = HybridActionDist(mean, torch.full((2,), -1.0), logits, torch.ones(5, 3, 8, dtype=torch.bool))
    action = dist.sample()
    assert action.move.shape == (5, 3, 2) and action.engage.shape == (5, 3)
    terms = dist.log_prob(action.move_raw, action.engage)
    assert isinstance(terms, ActionTerms) and terms.total.shape == (5, 3)
    assert dist.entropy().engage[0, 0].item() == pytest.approx(math.log(8))


def test_shape_errors() -> None:
    with pytest.raises(ValueError, match="batch shapes differ"):
        HybridActionDist(torch.zeros(4, 2), torch.zeros(4, 2), torch.zeros(3, 5))
    with pytest.raises(ValueError, match="engage_mask: expected shape \\(4, 5\\), got \\(4, 6\\)"):
        HybridActionDist(torch.zeros(4, 2), torch.zeros(4, 2), torch.zeros(4, 5), torch.ones(4, 6, dtype=torch.bool))
    with pytest.raises(ValueError, match="does not broadcast"):
        HybridActionDist(torch.zeros(4, 2), torch.zeros(3), torch.zeros(4, 5))
    dist = HybridActionDist(torch.zeros(4, 2), torch.zeros(4, 2), torch.zeros(4, 5))
    with pytest.raises(ValueError, match="engage: expected shape \\(4,\\)"):
        dist.log_prob(torch.zeros(4, 2), torch.zeros(4, 1, dtype=torch.long))


def test_sampling_is_reproducible_with_a_generator() -> None:
    dist, _, _ = random_dist(0)
    a = dist.sample(generator=torch.Generator().manual_seed(7))
    b = dist.sample(generator=torch.Generator().manual_seed(7))
    torch.testing.assert_close(a.move, b.move)
    assert torch.equal(a.engage, b.engage)


def test_log_prob_refuses_actions_of_another_shape_naming_both() -> None:
    d = HybridActionDist(torch.zeros(2, 4, 2), torch.zeros(2, 4, 2), torch.zeros(2, 4, 6))
    with pytest.raises(ValueError, match=r"move: expected shape \(2, 4, 2\), got \(2, 4, 3\)"):
        d.log_prob(torch.zeros(2, 4, 3), torch.zeros(2, 4, dtype=torch.long))
    with pytest.raises(ValueError, match=r"engage: expected shape \(2, 4\), got \(2, 5\)"):
        d.log_prob(torch.zeros(2, 4, 2), torch.zeros(2, 5, dtype=torch.long))
