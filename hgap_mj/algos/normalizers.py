"""Running normalisers shared by the on- and off-policy trainers.

``ValueNorm`` is the value normaliser of the MAPPO reference implementation (Yu et al. 2022,
``onpolicy/algorithms/utils/valuenorm.py``): a debiased exponential moving average of the mean and
the mean square of the value targets. The critic predicts normalised values; GAE works on
``denormalize(prediction)``, and the value loss compares the prediction with ``normalize(return)``.
"""

from __future__ import annotations

import torch
from torch import Tensor


class ValueNorm:
    """Debiased EMA of the first two moments of the value targets.

    After updates with batches ``x_1 .. x_k`` (weights ``w = beta``):
    ``mean = Σ_i beta^(k-i) (1-beta) mean(x_i) / Σ_i beta^(k-i) (1-beta)``, likewise for the mean
    square, and ``var = max(mean_sq - mean², min_var)``. With the default ``beta`` close to 1 this is
    close to the plain average over every batch seen so far, and a single batch gives exactly its
    own mean and (population) variance.

    Args:
        beta: EMA decay per update.
        epsilon: Floor of the debiasing term (guards the division before the first update).
        min_var: Floor of the variance (MAPPO: 1e-2), so rare near-constant targets do not blow up.
        device: Where the moments live (the learner's device).
    """

    def __init__(self, beta: float = 0.99999, epsilon: float = 1e-5, min_var: float = 1e-2,
                 device: torch.device | str = "cpu") -> None:
        self.beta, self.epsilon, self.min_var = beta, epsilon, min_var
        self.running_mean = torch.zeros((), dtype=torch.float64, device=device)
        self.running_mean_sq = torch.zeros((), dtype=torch.float64, device=device)
        self.debiasing_term = torch.zeros((), dtype=torch.float64, device=device)

    def update(self, x: Tensor, mask: Tensor | None = None) -> None:
        """Folds in one batch of targets ``x (...)``; only entries where ``mask (...)`` is true count."""
        x = x.detach().to(torch.float64)
        if mask is not None:
            x = x[mask.to(torch.bool)]
        if x.numel() == 0:
            return
        w = self.beta
        self.running_mean = self.running_mean * w + x.mean() * (1.0 - w)
        self.running_mean_sq = self.running_mean_sq * w + x.square().mean() * (1.0 - w)
        self.debiasing_term = self.debiasing_term * w + (1.0 - w)

    @property
    def mean(self) -> Tensor:
        """Debiased running mean (0-d float64)."""
        return self.running_mean / self.debiasing_term.clamp(min=self.epsilon)

    @property
    def var(self) -> Tensor:
        """Debiased running variance, floored at ``min_var`` (0-d float64)."""
        mean_sq = self.running_mean_sq / self.debiasing_term.clamp(min=self.epsilon)
        return (mean_sq - self.mean.square()).clamp(min=self.min_var)

    @property
    def std(self) -> Tensor:
        """``sqrt(var)``."""
        return self.var.sqrt()

    def normalize(self, x: Tensor) -> Tensor:
        """``(x - mean) / std`` in ``x``'s dtype."""
        return ((x.to(torch.float64) - self.mean) / self.std).to(x.dtype)

    def denormalize(self, x: Tensor) -> Tensor:
        """``x * std + mean`` in ``x``'s dtype."""
        return (x.to(torch.float64) * self.std + self.mean).to(x.dtype)

    def state_dict(self) -> dict[str, Tensor]:
        """Tensors only, so checkpoints load with ``weights_only=True``."""
        return {
            "running_mean": self.running_mean.clone(),
            "running_mean_sq": self.running_mean_sq.clone(),
            "debiasing_term": self.debiasing_term.clone(),
        }

    def load_state_dict(self, state: dict[str, Tensor]) -> None:
        """Restores ``state_dict()``'s tensors (from any device) onto this normaliser's device."""
        dev = self.running_mean.device
        self.running_mean = state["running_mean"].to(dev, torch.float64, copy=True)
        self.running_mean_sq = state["running_mean_sq"].to(dev, torch.float64, copy=True)
        self.debiasing_term = state["debiasing_term"].to(dev, torch.float64, copy=True)


def masked_mean(x: Tensor, mask: Tensor) -> Tensor:
    """Mean of ``x`` over the entries where ``mask`` is true (0 if none is)."""
    m = mask.to(x.dtype)
    return (x * m).sum() / m.sum().clamp(min=1.0)


def normalize_advantages(adv: Tensor, mask: Tensor, eps: float = 1e-5) -> Tensor:
    """``(adv - mean) / (std + eps)`` with the moments taken over active entries only.

    Inactive entries (dead agents) neither shift nor scale the others, and are set to 0.

    Args:
        adv: ``(...)`` advantages.
        mask: ``(...)`` bool, true where the agent was alive (active).
    """
    active = adv[mask.to(torch.bool)]
    if active.numel() == 0:
        return torch.zeros_like(adv)
    mean = active.mean()
    std = active.std(unbiased=False) if active.numel() > 1 else adv.new_zeros(())
    return torch.where(mask.to(torch.bool), (adv - mean) / (std + eps), torch.zeros_like(adv))
