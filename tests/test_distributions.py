"""Hybrid action distribution Beta(move) × MaskedCategorical(engage)."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch
from hypothesis import given, settings
from hypothesis import strategies as st

from hgap_mj.nets.distributions import LOG_STD_RANGE, ActionTerms, HybridActionDist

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


def reference_beta(mean: torch.Tensor, log_std: torch.Tensor) -> torch.distributions.Beta:
    """The move law on [0, 1] from the documented parameterisation, built independently of the class."""
    mode01 = (np.tanh(mean.detach().numpy()) + 1) / 2
    kappa = np.exp(-2 * np.clip(log_std.detach().numpy(), *LOG_STD_RANGE))
    return torch.distributions.Beta(torch.from_numpy(1 + kappa * mode01), torch.from_numpy(1 + kappa * (1 - mode01)))


@settings(max_examples=20, deadline=None)
@given(seed=seeds)
def test_log_prob_and_entropy_match_torch_beta_and_numpy_categorical(seed: int) -> None:
    """Total log-prob = Beta log-density on [-1, 1] (torch.distributions) + masked categorical (numpy)."""
    dist, (mean, log_std, logits, mask), gen = random_dist(seed)
    ref = reference_beta(mean, log_std)
    move = torch.rand(mean.shape, generator=gen, dtype=torch.float64) * 1.98 - 0.99
    engage = torch.multinomial(dist.engage_probs, 1, generator=gen).squeeze(-1)
    ok = allowed(mask).numpy()
    x = np.where(ok, logits.detach().numpy(), -np.inf)
    log_p = x - x.max(-1, keepdims=True)
    log_p = log_p - np.log(np.exp(log_p).sum(-1, keepdims=True))
    expected_move = (ref.log_prob((move + 1) / 2) - math.log(2)).sum(-1)
    expected_total = expected_move.numpy() + log_p[np.arange(4), engage.numpy()]
    lp = dist.log_prob(move, engage)
    np.testing.assert_allclose(lp.total.detach().numpy(), expected_total, rtol=1e-9, atol=1e-9)
    torch.testing.assert_close(dist.entropy().move, (ref.entropy() + math.log(2)).sum(-1))


@settings(max_examples=10, deadline=None)
@given(seed=seeds)
def test_move_density_matches_monte_carlo_histogram(seed: int) -> None:
    """P(a ∈ bin) from 40k samples agrees with the integral of exp(log_prob) over the bin (each wheel)."""
    _, (mean, log_std, logits, _), gen = random_dist(seed, batch=1)
    n = 40_000
    big = HybridActionDist(mean.repeat(n, 1), log_std.repeat(n, 1), logits.repeat(n, 1))
    move = big.sample(generator=gen).move
    edges = torch.linspace(-1, 1, 11, dtype=torch.float64)
    grid = torch.linspace(-1, 1, 2001, dtype=torch.float64)[1:-1]
    for d in range(2):
        one = HybridActionDist(mean[:, d:d + 1].expand(len(grid), 1), log_std[:, d:d + 1].expand(len(grid), 1),
                               torch.zeros(len(grid), 1))
        density = one.log_prob(grid.unsqueeze(-1), torch.zeros(len(grid), dtype=torch.long)).move.exp()
        for lo, hi in zip(edges[:-1], edges[1:]):
            inside = (grid >= lo) & (grid < hi)
            mass = float(density[inside].sum() * (grid[1] - grid[0]))
            freq = float(((move[:, d] >= lo) & (move[:, d] < hi)).double().mean())
            assert abs(freq - mass) < 0.015, (d, float(lo), freq, mass)


@settings(max_examples=10, deadline=None)
@given(seed=seeds)
def test_entropy_matches_monte_carlo_of_sample_log_probs(seed: int) -> None:
    """H = -E[log p(a)] per part, estimated over 20k samples of each batch element."""
    dist, (mean, log_std, logits, mask), gen = random_dist(seed, batch=3)
    n = 20_000
    big = HybridActionDist(mean.repeat(n, 1), log_std.repeat(n, 1), logits.repeat(n, 1), mask.repeat(n, 1))
    action = big.sample(generator=gen)
    lp = big.log_prob(action.move, action.engage)
    mc_move = -lp.move.view(n, 3).mean(0)
    mc_engage = -lp.engage.view(n, 3).mean(0)
    ent = dist.entropy()
    torch.testing.assert_close(mc_move, ent.move, atol=0.05, rtol=0)
    torch.testing.assert_close(mc_engage, ent.engage, atol=0.05, rtol=0)


@settings(max_examples=20, deadline=None)
@given(seed=seeds)
def test_deterministic_move_is_the_density_mode(seed: int) -> None:
    """mode().move = tanh(move_mean), and no command on a fine grid is more likely (per wheel)."""
    dist, (mean, log_std, _, _), _ = random_dist(seed)
    mode = dist.mode().move
    torch.testing.assert_close(mode, torch.tanh(mean))
    grid = torch.linspace(-1 + 1e-4, 1 - 1e-4, 4001, dtype=torch.float64)
    for b in range(mean.shape[0]):
        for d in range(2):
            one = HybridActionDist(mean[b, d].expand(len(grid), 1), log_std[b, d].expand(len(grid), 1),
                                   torch.zeros(len(grid), 1))
            on_grid = one.log_prob(grid.unsqueeze(-1), torch.zeros(len(grid), dtype=torch.long)).move
            at_mode = HybridActionDist(mean[b, d].view(1, 1), log_std[b, d].view(1, 1), torch.zeros(1, 1))
            lp_mode = at_mode.log_prob(mode[b, d].view(1, 1), torch.zeros(1, dtype=torch.long)).move
            assert float(lp_mode) >= float(on_grid.max()) - 1e-9


def test_samples_are_valid_commands_and_saturated_commands_are_reachable() -> None:
    """Every sample lies in [-1, 1] (nothing to clip); a confident policy puts its mass next to full speed."""
    dist = HybridActionDist(torch.full((5000, 2), 4.0), torch.full((5000, 2), -3.0), torch.zeros(5000, 3))
    move = dist.sample(generator=torch.Generator().manual_seed(0)).move
    assert move.min() >= -1 and move.max() <= 1 and torch.isfinite(move).all()
    assert move.mean() > 0.99 and dist.mode().move.min() > 0.999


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
    lp, ent = dist.log_prob(action.move, action.engage), dist.entropy()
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
    terms = dist.log_prob(action.move, action.engage)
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
