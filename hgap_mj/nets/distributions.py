"""Hybrid action distribution ``TanhNormal(move) × MaskedCategorical(engage)``.

Move: each wheel command is ``tanh(u)`` with ``u ~ Normal(move_mean, exp(move_log_std))``. Every
sample is a valid command, so nothing is clipped and the log-prob of what the robot executes is exact:
``log p(a) = log N(u) − Σ log(1 − tanh²(u))`` (the Jacobian of the squash, computed stably from
``u``, which the rollout stores as ``move_raw``). The deterministic action is ``tanh(move_mean)``,
the **median** of each wheel's command (tanh is monotone), which the sampled commands scatter around
and average to for any spread. (A Beta parameterised by its mode was tried: with a command std of
0.28 its mode sat far beyond its mean, and the deterministic policy won 3% where the sampled one won
23%; docs/training_defaults.md.) The entropy of the squashed law is that of the Gaussian plus ``E[log(1 − tanh²(u))]``,
computed by Gauss–Hermite quadrature (deterministic, differentiable, accurate to ~1e-6).

Engage: a categorical over ``K = M + 1`` options (0 = "none") restricted by ``engage_mask``.
Masked logits are replaced by the dtype's most negative finite value, so masked options get
probability exactly zero while every log-prob, entropy and gradient stays finite. Option 0 is
always allowed, so no row is empty. The same joint law read as ``Bernoulli(fire) ×
Categorical(target | fire)`` defines the deterministic choice: fire when firing is more likely than
not, at the most likely allowed target. (The flat argmax would choose "none" whenever the firing
mass is split over several targets.)

MADDPG's update differentiates through the engagement with ``gumbel_softmax_st``, a straight-through
Gumbel-softmax sample of the same masked categorical.

Sizes come from the tensors' last dimensions; any leading batch shape ``(...)`` works.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import torch
from torch import Tensor
from torch.nn import functional as F

LOG_STD_RANGE = (-5.0, 2.0)
"""``move_log_std`` is clamped to this range."""
_HALF_LOG_2PI = 0.5 * math.log(2.0 * math.pi)
_LOG_2 = math.log(2.0)
_HERMITE_X, _HERMITE_W = (torch.from_numpy(v) for v in np.polynomial.hermite.hermgauss(24))


@dataclass
class HybridAction:
    """A hybrid action.

    Attributes:
        move: ``(..., D)`` wheel commands in ``[-1, 1]`` (what the env is given).
        engage: ``(...)`` int64 option index; 0 = none, ``j+1`` targets entity row ``j``.
        move_raw: ``(..., D)`` the Gaussian sample before the squash, ``move = tanh(move_raw)``
            (what ``log_prob`` takes: it keeps the log-prob exact where ``tanh`` saturates).
    """

    move: Tensor
    engage: Tensor
    move_raw: Tensor


@dataclass
class ActionTerms:
    """Per-part log-probs or entropies.

    Attributes:
        move: ``(...)`` squashed-Gaussian term, summed over move dimensions.
        engage: ``(...)`` categorical term.
    """

    move: Tensor
    engage: Tensor

    @property
    def total(self) -> Tensor:
        """``(...)`` sum of both parts (the parts are independent given the observation)."""
        return self.move + self.engage


def log1m_tanh_sq(u: Tensor) -> Tensor:
    """``log(1 − tanh²(u)) = 2·(log 2 − u − softplus(−2u))``, finite for every finite ``u``."""
    return 2.0 * (_LOG_2 - u - F.softplus(-2.0 * u))


class HybridActionDist:
    """``tanh(Normal(move_mean, exp(move_log_std))) × MaskedCategorical(engage_logits, engage_mask)``.

    Args:
        move_mean: ``(..., D)`` mean of the pre-squash Gaussian; the deterministic command is its tanh.
        move_log_std: ``(..., D)`` or broadcastable to it; clamped to ``LOG_STD_RANGE``.
        engage_logits: ``(..., K)`` unmasked logits.
        engage_mask: ``(..., K)`` bool, true where allowed; None allows everything. Entry 0 is
            always treated as allowed.

    Raises:
        ValueError: If the shapes disagree (expected vs got).
    """

    def __init__(
        self, move_mean: Tensor, move_log_std: Tensor, engage_logits: Tensor, engage_mask: Tensor | None = None
    ) -> None:
        if move_mean.shape[:-1] != engage_logits.shape[:-1]:
            raise ValueError(
                f"batch shapes differ: move_mean {tuple(move_mean.shape)} vs engage_logits {tuple(engage_logits.shape)}"
            )
        try:
            move_log_std = move_log_std.expand_as(move_mean)
        except RuntimeError as err:
            raise ValueError(
                f"move_log_std {tuple(move_log_std.shape)} does not broadcast to move_mean {tuple(move_mean.shape)}"
            ) from err
        if engage_mask is None:
            allowed = torch.ones_like(engage_logits, dtype=torch.bool)
        elif engage_mask.shape != engage_logits.shape:
            raise ValueError(
                f"engage_mask: expected shape {tuple(engage_logits.shape)}, got {tuple(engage_mask.shape)}"
            )
        else:
            allowed = engage_mask.to(torch.bool).clone()
            allowed[..., 0] = True
        self.move_mean = move_mean
        self.move_log_std = move_log_std.clamp(*LOG_STD_RANGE)
        self.engage_allowed = allowed
        masked = engage_logits.masked_fill(~allowed, torch.finfo(engage_logits.dtype).min)
        self.engage_log_probs = torch.log_softmax(masked, dim=-1)

    @property
    def engage_probs(self) -> Tensor:
        """``(..., K)`` categorical probabilities; exactly zero where masked."""
        return self.engage_log_probs.exp()

    @property
    def move_std(self) -> Tensor:
        """``(..., D)`` standard deviation of the pre-squash Gaussian."""
        return self.move_log_std.exp()

    def sample(self, generator: torch.Generator | None = None) -> HybridAction:
        """Draws one action per batch element.

        Args:
            generator: Optional RNG for reproducible sampling.
        """
        mean = self.move_mean.detach()
        noise = torch.randn(mean.shape, generator=generator, device=mean.device, dtype=mean.dtype)
        raw = mean + self.move_log_std.detach().exp() * noise
        probs = self.engage_probs.detach()
        flat = probs.reshape(-1, probs.shape[-1])
        engage = torch.multinomial(flat, 1, generator=generator).view(probs.shape[:-1])
        return HybridAction(move=torch.tanh(raw), engage=engage, move_raw=raw)

    def mode(self) -> HybridAction:
        """The deterministic action: each wheel's median command ``tanh(move_mean)``, and fire (at the likeliest
        allowed target) iff ``P(fire) > ½``."""
        probs = self.engage_probs
        if probs.shape[-1] > 1:
            target = probs[..., 1:].argmax(-1) + 1
        else:
            target = torch.zeros(probs.shape[:-1], dtype=torch.long, device=probs.device)
        fire = probs[..., 0] < 0.5
        return HybridAction(move=torch.tanh(self.move_mean), engage=torch.where(fire, target, torch.zeros_like(target)),
                            move_raw=self.move_mean)

    def log_prob(self, move_raw: Tensor, engage: Tensor) -> ActionTerms:
        """Log-probabilities of the command ``tanh(move_raw)`` (``move_raw (..., D)``, the pre-squash sample) and of
        ``engage (...)`` int. A masked ``engage`` gets a huge negative (finite) log-prob.
        """
        if move_raw.shape != self.move_mean.shape:
            raise ValueError(f"move: expected shape {tuple(self.move_mean.shape)}, got {tuple(move_raw.shape)}")
        if engage.shape != self.engage_log_probs.shape[:-1]:
            raise ValueError(
                f"engage: expected shape {tuple(self.engage_log_probs.shape[:-1])}, got {tuple(engage.shape)}"
            )
        z = (move_raw - self.move_mean) * torch.exp(-self.move_log_std)
        gauss = -0.5 * z.square() - self.move_log_std - _HALF_LOG_2PI
        move_lp = (gauss - log1m_tanh_sq(move_raw)).sum(-1)
        engage_lp = self.engage_log_probs.gather(-1, engage.long().unsqueeze(-1)).squeeze(-1)
        return ActionTerms(move=move_lp, engage=engage_lp)

    def entropy(self) -> ActionTerms:
        """Entropies: the squashed Gaussian's (Gaussian entropy + ``E[log(1 − tanh²(u))]`` by 24-node
        Gauss–Hermite quadrature) summed over move dimensions, and the categorical's over allowed options.

        Against dense integration, per dimension (mean 0): the error is 1e-6 nats at std 1 and 1.4e-4 at
        e^0.5; wider Gaussians resolve the curvature of ``log(1 − tanh²)`` near 0 with too few nodes: 4e-3 at
        std e, 0.03 at e^1.5 and 0.13 at the clamp's top e^2."""
        x = _HERMITE_X.to(self.move_mean)
        w = _HERMITE_W.to(self.move_mean) / math.sqrt(math.pi)
        u = self.move_mean.unsqueeze(-1) + math.sqrt(2.0) * self.move_log_std.exp().unsqueeze(-1) * x
        jacobian = (log1m_tanh_sq(u) * w).sum(-1)
        move_ent = (0.5 + _HALF_LOG_2PI + self.move_log_std + jacobian).sum(-1)
        log_p = self.engage_log_probs.masked_fill(~self.engage_allowed, 0.0)  # p = 0 there; keep 0·log p = 0
        engage_ent = -(self.engage_probs * log_p).sum(-1)
        return ActionTerms(move=move_ent, engage=engage_ent)


def gumbel_softmax_st(logits: Tensor, mask: Tensor, tau: float, generator: torch.Generator | None = None) -> Tensor:
    """A straight-through Gumbel-softmax sample over the allowed options: one-hot forward, softmax gradient.

    Args:
        logits: ``(..., K)`` unmasked engagement logits.
        mask: ``(..., K)`` bool, allowed options (option 0, "none", always is).
        tau: Temperature of the softmax.
        generator: RNG of the Gumbel noise (torch's global one if None).

    Returns:
        ``(..., K)``: exactly one-hot in value, never on a masked option; ``∂/∂logits`` is that of
        ``softmax((logits + g) / tau)`` restricted to the allowed options.
    """
    allowed = mask.to(torch.bool).clone()
    allowed[..., 0] = True
    u = torch.rand(logits.shape, generator=generator, dtype=logits.dtype, device=logits.device)
    exponential = -torch.log(u.clamp(min=1e-20))
    gumbel = -torch.log(exponential.clamp(min=1e-20))
    noisy = ((logits + gumbel) / tau).masked_fill(~allowed, torch.finfo(logits.dtype).min)
    soft = torch.softmax(noisy, dim=-1)
    hard = F.one_hot(soft.argmax(-1), logits.shape[-1]).to(soft.dtype)
    return hard - soft.detach() + soft
