"""Hybrid action distribution ``Beta(move) × MaskedCategorical(engage)`` (DESIGN §5).

Move: each wheel command follows a Beta distribution stretched to ``[-1, 1]``, parameterised by its
**mode** ``m = tanh(move_mean)`` and a concentration ``κ = exp(-2·move_log_std)``:
``α = 1 + κ(1+m)/2``, ``β = 1 + κ(1-m)/2``. Since ``α, β > 1`` the density is unimodal with its mode
exactly at ``m``, so the deterministic action (``mode()``) is the most likely command, and every
sample is a valid command: nothing is clipped, so the log-prob of what the robot executes is exact,
and a policy can put its mass on saturated commands (``m → ±1``). ``move_log_std`` is about the log
of the standard deviation at the centre (``std ≈ exp(move_log_std)`` for large ``κ``). Log-probs and
entropies are closed-form (densities are taken on ``[-1, 1]``, hence the ``log 2`` terms).

Engage: a categorical over ``K = M + 1`` options (0 = "none") restricted by ``engage_mask``.
Masked logits are replaced by the dtype's most negative finite value, so masked options get
probability exactly zero while every log-prob, entropy and gradient stays finite. Option 0 is
always allowed, so no row is empty. The same joint law read as ``Bernoulli(fire) ×
Categorical(target | fire)`` defines the mode: fire when firing is more likely than not, at the
most likely allowed target. (The flat argmax would choose "none" whenever the firing mass is split
over several targets.)

Sizes come from the tensors' last dimensions; any leading batch shape ``(...)`` works.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import torch
from torch import Tensor

LOG_STD_RANGE = (-5.0, 2.0)
"""``move_log_std`` is clamped to this range: concentrations from ``e^-4`` (nearly uniform) to ``e^10``."""
_LOG_2 = math.log(2.0)
_EPS = 1e-6  # Beta coordinates are kept in [eps, 1 - eps] where a log is taken


@dataclass
class HybridAction:
    """A hybrid action.

    Attributes:
        move: ``(..., D)`` wheel commands in ``[-1, 1]``.
        engage: ``(...)`` int64 option index; 0 = none, ``j+1`` targets entity row ``j``.
    """

    move: Tensor
    engage: Tensor


@dataclass
class ActionTerms:
    """Per-part log-probs or entropies.

    Attributes:
        move: ``(...)`` Beta term, summed over move dimensions.
        engage: ``(...)`` categorical term.
    """

    move: Tensor
    engage: Tensor

    @property
    def total(self) -> Tensor:
        """``(...)`` sum of both parts (the parts are independent given the observation)."""
        return self.move + self.engage


def _standard_gamma(concentration: Tensor, generator: torch.Generator | None) -> Tensor:
    """Gamma(concentration, 1) samples; drawn from ``generator`` when one is given.

    ``torch._standard_gamma`` has no generator argument, so with a generator the global stream is
    forked and seeded from it: the draw is then a function of the generator alone.
    """
    if generator is None:
        return torch._standard_gamma(concentration)
    seed = int(torch.randint(0, 2**62, (), generator=generator))
    with torch.random.fork_rng(devices=[]):
        torch.manual_seed(seed)
        return torch._standard_gamma(concentration)


class HybridActionDist:
    """``Beta(mode=tanh(move_mean), κ=exp(-2 move_log_std)) × MaskedCategorical(engage_logits, engage_mask)``.

    Args:
        move_mean: ``(..., D)`` unbounded location; the mode of the move is ``tanh(move_mean)``.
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
        self.move_mode = torch.tanh(move_mean)
        kappa = torch.exp(-2.0 * move_log_std.clamp(*LOG_STD_RANGE))
        half = 0.5 * (1.0 + self.move_mode)  # the mode in Beta coordinates [0, 1]
        self.alpha = 1.0 + kappa * half
        self.beta = 1.0 + kappa * (1.0 - half)
        self.engage_allowed = allowed
        masked = engage_logits.masked_fill(~allowed, torch.finfo(engage_logits.dtype).min)
        self.engage_log_probs = torch.log_softmax(masked, dim=-1)

    @property
    def engage_probs(self) -> Tensor:
        """``(..., K)`` categorical probabilities; exactly zero where masked."""
        return self.engage_log_probs.exp()

    @property
    def move_std(self) -> Tensor:
        """``(..., D)`` standard deviation of each wheel command."""
        a, b = self.alpha, self.beta
        return 2.0 * torch.sqrt(a * b / ((a + b).square() * (a + b + 1.0)))

    def sample(self, generator: torch.Generator | None = None) -> HybridAction:
        """Draws one action per batch element (a Beta sample as a ratio of two Gamma samples).

        Args:
            generator: Optional RNG for reproducible sampling.
        """
        a, b = _standard_gamma(torch.stack([self.alpha.detach(), self.beta.detach()]), generator)
        move = (2.0 * a / (a + b) - 1.0).clamp(-1.0, 1.0)
        probs = self.engage_probs.detach()
        flat = probs.reshape(-1, probs.shape[-1])
        engage = torch.multinomial(flat, 1, generator=generator).view(probs.shape[:-1])
        return HybridAction(move=move, engage=engage)

    def mode(self) -> HybridAction:
        """The deterministic action: the move's mode, and fire (at the likeliest allowed target) iff ``P(fire) > ½``."""
        probs = self.engage_probs
        target = probs[..., 1:].argmax(-1) + 1 if probs.shape[-1] > 1 else torch.zeros_like(probs[..., 0], dtype=torch.long)
        fire = probs[..., 0] < 0.5
        return HybridAction(move=self.move_mode, engage=torch.where(fire, target, torch.zeros_like(target)))

    def log_prob(self, move: Tensor, engage: Tensor) -> ActionTerms:
        """Log-probabilities of ``move (..., D)`` in ``[-1, 1]`` and ``engage (...)`` int.

        A masked ``engage`` gets a huge negative (finite) log-prob.
        """
        if move.shape != self.move_mode.shape:
            raise ValueError(f"move: expected shape {tuple(self.move_mode.shape)}, got {tuple(move.shape)}")
        if engage.shape != self.engage_log_probs.shape[:-1]:
            raise ValueError(
                f"engage: expected shape {tuple(self.engage_log_probs.shape[:-1])}, got {tuple(engage.shape)}"
            )
        x = (0.5 * (move + 1.0)).clamp(_EPS, 1.0 - _EPS)
        a, b = self.alpha, self.beta
        log_beta_fn = torch.lgamma(a) + torch.lgamma(b) - torch.lgamma(a + b)
        move_lp = ((a - 1.0) * torch.log(x) + (b - 1.0) * torch.log1p(-x) - log_beta_fn - _LOG_2).sum(-1)
        engage_lp = self.engage_log_probs.gather(-1, engage.long().unsqueeze(-1)).squeeze(-1)
        return ActionTerms(move=move_lp, engage=engage_lp)

    def entropy(self) -> ActionTerms:
        """Closed-form entropies: Beta on ``[-1, 1]`` summed over move dimensions, categorical over allowed options."""
        a, b = self.alpha, self.beta
        log_beta_fn = torch.lgamma(a) + torch.lgamma(b) - torch.lgamma(a + b)
        move_ent = (log_beta_fn - (a - 1.0) * torch.digamma(a) - (b - 1.0) * torch.digamma(b)
                    + (a + b - 2.0) * torch.digamma(a + b) + _LOG_2).sum(-1)
        log_p = self.engage_log_probs.masked_fill(~self.engage_allowed, 0.0)  # p = 0 there; keep 0·log p = 0
        engage_ent = -(self.engage_probs * log_p).sum(-1)
        return ActionTerms(move=move_ent, engage=engage_ent)
