"""Hybrid action distribution Normal(move) × MaskedCategorical(engage)."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch
from hypothesis import given, settings
from hypothesis import strategies as st

from hgap_mj.nets.distributions import ActionTerms, HybridActionDist, clip_move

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


@settings(max_examples=20, deadline=None)
@given(seed=seeds)
def test_gaussian_log_prob_and_entropy_match_torch(seed: int) -> None:
    dist, (mean, log_std, _, _), gen = random_dist(seed)
    move = torch.randn(mean.shape, generator=gen, dtype=torch.float64) * 2
    ref = torch.distributions.Normal(mean, log_std.exp())
    torch.testing.assert_close(dist.log_prob(move, torch.zeros(4, dtype=torch.long)).move, ref.log_prob(move).sum(-1))
    torch.testing.assert_close(dist.entropy().move, ref.entropy().sum(-1))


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
    torch.testing.assert_close(lp.total, lp.move + lp.engage)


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


def test_mode_is_mean_and_best_allowed_option() -> None:
    mean = torch.tensor([[0.3, -2.0]])
    logits = torch.tensor([[0.0, 9.0, 1.0, 2.0]])
    dist = HybridActionDist(mean, torch.zeros(1, 2), logits, torch.tensor([[True, False, True, True]]))
    mode = dist.mode()
    torch.testing.assert_close(mode.move, mean)
    assert mode.engage.item() == 3


def test_clip_move_bounds_to_action_space() -> None:
    dist = HybridActionDist(torch.full((1000, 2), 0.9), torch.zeros(1000, 2), torch.zeros(1000, 3))
    move = dist.sample(generator=torch.Generator().manual_seed(0)).move
    assert (move.abs() > 1).any(), "samples are unbounded; log-probs are those of the plain Gaussian"
    clipped = clip_move(move)
    assert clipped.min() >= -1 and clipped.max() <= 1 and torch.isfinite(clipped).all()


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
