"""Hybrid action distribution ``Normal(move) × MaskedCategorical(engage)`` (DESIGN §5).

Move: a diagonal Gaussian that is sampled unbounded; the env-facing command is the sample clipped
to ``[-1, 1]`` (``clip_move``). This is the MAPPO convention: log-probs, entropies and PPO ratios
are those of the plain Gaussian, which has a closed-form entropy and no tanh saturation; the
clip only shapes what the env sees, and a finite Gaussian sample never produces the NaN/inf the
env rejects. (A tanh squash would need a Jacobian correction and a Monte-Carlo entropy.)

Engage: a categorical over ``K = M + 1`` options (0 = "none") restricted by ``engage_mask``.
Masked logits are replaced by the dtype's most negative finite value, so masked options get
probability exactly zero while every log-prob, entropy and gradient stays finite (a ``-inf``
would give ``0 · -inf = NaN`` in the entropy). Option 0 is always allowed, so no row is empty.

Sizes come from the tensors' last dimensions; any leading batch shape ``(...)`` works.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import torch
from torch import Tensor

_HALF_LOG_2PI = 0.5 * math.log(2.0 * math.pi)


@dataclass
class HybridAction:
    """A hybrid action.

    Attributes:
        move: ``(..., D)`` unbounded Gaussian sample (clip with ``clip_move`` for the env).
        engage: ``(...)`` int64 option index; 0 = none, ``j+1`` targets entity row ``j``.
    """

    move: Tensor
    engage: Tensor


@dataclass
class ActionTerms:
    """Per-part log-probs or entropies.

    Attributes:
        move: ``(...)`` Gaussian term, summed over move dimensions.
        engage: ``(...)`` categorical term.
    """

    move: Tensor
    engage: Tensor

    @property
    def total(self) -> Tensor:
        """``(...)`` sum of both parts (the parts are independent given the observation)."""
        return self.move + self.engage


def clip_move(move: Tensor) -> Tensor:
    """Clips an unbounded move sample to the action space ``[-1, 1]``."""
    return move.clamp(-1.0, 1.0)


class HybridActionDist:
    """``Normal(move_mean, exp(move_log_std)) × MaskedCategorical(engage_logits, engage_mask)``.

    Args:
        move_mean: ``(..., D)``.
        move_log_std: ``(..., D)`` or broadcastable to it.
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
        self.move_log_std = move_log_std
        self.engage_allowed = allowed
        masked = engage_logits.masked_fill(~allowed, torch.finfo(engage_logits.dtype).min)
        self.engage_log_probs = torch.log_softmax(masked, dim=-1)

    @property
    def engage_probs(self) -> Tensor:
        """``(..., K)`` categorical probabilities; exactly zero where masked."""
        return self.engage_log_probs.exp()

    def sample(self, generator: torch.Generator | None = None) -> HybridAction:
        """Draws one action per batch element.

        Args:
            generator: Optional RNG for reproducible sampling.
        """
        mean = self.move_mean.detach()
        noise = torch.randn(mean.shape, generator=generator, device=mean.device, dtype=mean.dtype)
        move = mean + self.move_log_std.detach().exp() * noise
        probs = self.engage_probs.detach()
        flat = probs.reshape(-1, probs.shape[-1])
        engage = torch.multinomial(flat, 1, generator=generator).view(probs.shape[:-1])
        return HybridAction(move=move, engage=engage)

    def mode(self) -> HybridAction:
        """Deterministic action for evaluation: the Gaussian mean and the most likely allowed option."""
        return HybridAction(move=self.move_mean, engage=self.engage_log_probs.argmax(-1))

    def log_prob(self, move: Tensor, engage: Tensor) -> ActionTerms:
        """Log-probabilities of ``move (..., D)`` (unclipped sample) and ``engage (...)`` int.

        A masked ``engage`` gets a huge negative (finite) log-prob.
        """
        if move.shape != self.move_mean.shape:
            raise ValueError(f"move: expected shape {tuple(self.move_mean.shape)}, got {tuple(move.shape)}")
        if engage.shape != self.engage_log_probs.shape[:-1]:
            raise ValueError(
                f"engage: expected shape {tuple(self.engage_log_probs.shape[:-1])}, got {tuple(engage.shape)}"
            )
        z = (move - self.move_mean) * torch.exp(-self.move_log_std)
        move_lp = (-0.5 * z.square() - self.move_log_std - _HALF_LOG_2PI).sum(-1)
        engage_lp = self.engage_log_probs.gather(-1, engage.long().unsqueeze(-1)).squeeze(-1)
        return ActionTerms(move=move_lp, engage=engage_lp)

    def entropy(self) -> ActionTerms:
        """Closed-form entropies: Gaussian summed over move dimensions, categorical over allowed options."""
        move_ent = (0.5 + _HALF_LOG_2PI + self.move_log_std).sum(-1)
        log_p = self.engage_log_probs.masked_fill(~self.engage_allowed, 0.0)  # p = 0 there; keep 0·log p = 0
        engage_ent = -(self.engage_probs * log_p).sum(-1)
        return ActionTerms(move=move_ent, engage=engage_ent)
