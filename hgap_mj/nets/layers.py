"""Layer builders shared by the agent networks and critics.

Orthogonal initialisation follows the MAPPO convention: hidden layers use gain sqrt(2) (ReLU),
policy output heads a small gain so the initial policy is near uniform / centred, and value
heads gain 1. Biases start at zero.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Sequence

import torch
from torch import Tensor, nn
from torch.nn import functional as F

RELU_GAIN = math.sqrt(2.0)
"""Gain for layers followed by a ReLU (``nn.init.calculate_gain("relu")``)."""
POLICY_HEAD_GAIN = 0.01
"""Gain for policy output heads: near-zero initial logits and move means."""
VALUE_HEAD_GAIN = 1.0
"""Gain for value / Q output heads."""


def orthogonal_linear(in_dim: int, out_dim: int, gain: float = RELU_GAIN, bias: bool = True) -> nn.Linear:
    """A ``nn.Linear`` with orthogonal weights of the given gain and zero bias."""
    layer = nn.Linear(in_dim, out_dim, bias=bias)
    nn.init.orthogonal_(layer.weight, gain=gain)
    if bias:
        nn.init.zeros_(layer.bias)
    return layer


def mlp(dims: Sequence[int], out_gain: float = RELU_GAIN, activate_last: bool = True) -> nn.Sequential:
    """A ReLU MLP through ``dims`` (``dims[0]`` is the input size).

    Args:
        dims: Layer sizes, at least two.
        out_gain: Orthogonal gain of the last layer.
        activate_last: Whether a ReLU follows the last layer (False for output heads).
    """
    layers: list[nn.Module] = []
    for i, (d_in, d_out) in enumerate(itertools.pairwise(dims)):
        last = i == len(dims) - 2
        layers.append(orthogonal_linear(d_in, d_out, gain=out_gain if last else RELU_GAIN))
        if not last or activate_last:
            layers.append(nn.ReLU())
    return nn.Sequential(*layers)


def orthogonal_gru_cell(input_dim: int, hidden_dim: int) -> nn.GRUCell:
    """A ``nn.GRUCell`` with orthogonal input/recurrent weights and zero biases (MAPPO)."""
    cell = nn.GRUCell(input_dim, hidden_dim)
    nn.init.orthogonal_(cell.weight_ih)
    nn.init.orthogonal_(cell.weight_hh)
    nn.init.zeros_(cell.bias_ih)
    nn.init.zeros_(cell.bias_hh)
    return cell


class Hypernet(nn.Module):
    """A two-layer MLP that maps a row's raw features to a flat parameter vector.

    Args:
        in_dim: Size of the conditioning features.
        hyper_hidden_dim: Hidden width of the hypernetwork.
        out_dim: Number of generated parameters.
        out_gain: Orthogonal gain of the output layer.
    """

    def __init__(self, in_dim: int, hyper_hidden_dim: int, out_dim: int, out_gain: float = 1.0) -> None:
        super().__init__()
        self.trunk = orthogonal_linear(in_dim, hyper_hidden_dim)
        self.head = orthogonal_linear(hyper_hidden_dim, out_dim, gain=out_gain)

    def forward(self, x: Tensor) -> Tensor:
        """Maps ``x (..., in_dim)`` to parameters ``(..., out_dim)``."""
        return self.head(F.relu(self.trunk(x)))


class HyperLinear(nn.Module):
    """A per-row linear map whose weight and bias are generated from the row itself.

    ``y = W(x)ᵀ x + b(x)`` with ``[W(x); b(x)] = U ĝ(x)``, ``ĝ(x) = [relu(trunk(x)), 1]``,
    ``W(x) ∈ R^{in×out}``: a two-layer hypernetwork with a linear output layer ``U``. This is the
    HPN/HGAP input layer: every entity gets its own weight matrix, so the layer is shared across
    rows (permutation equivariant) while still specialising per entity.

    ``U`` is stored as ``table[(i, h), o]`` (``i`` over ``x̂ = [x, 1]``, ``h`` over ``ĝ``), so that
    ``y = (x̂ ⊗ ĝ) table`` is one large GEMM instead of materialising ``W(x)`` for every row and
    doing a batched vector-matrix product. ``generate`` gives ``W(x)`` and ``b(x)`` explicitly.

    Args:
        in_dim: Row feature size.
        out_dim: Output size.
        hyper_hidden_dim: Hidden width of the hypernetwork (the rank of the family of ``W``).
    """

    def __init__(self, in_dim: int, out_dim: int, hyper_hidden_dim: int) -> None:
        super().__init__()
        self.in_dim, self.out_dim, self.hyper_hidden_dim = in_dim, out_dim, hyper_hidden_dim
        self.trunk = orthogonal_linear(in_dim, hyper_hidden_dim)
        head = orthogonal_linear(hyper_hidden_dim, (in_dim + 1) * out_dim, gain=1.0)  # initialised as a Linear
        table = torch.cat([head.weight, head.bias.unsqueeze(1)], dim=1)  # ((in+1)·out, hh+1)
        table = table.view(in_dim + 1, out_dim, hyper_hidden_dim + 1).transpose(1, 2)
        self.table = nn.Parameter(table.reshape(-1, out_dim).contiguous())  # ((in+1)(hh+1), out)

    def _hidden(self, x: Tensor) -> Tensor:
        return F.pad(F.relu(self.trunk(x)), (0, 1), value=1.0)  # ĝ = [relu(trunk(x)), 1]

    def generate(self, x: Tensor) -> tuple[Tensor, Tensor]:
        """Returns the generated ``W(x) (..., in, out)`` and ``b(x) (..., out)`` for rows ``x (..., in)``."""
        table = self.table.view(self.in_dim + 1, self.hyper_hidden_dim + 1, self.out_dim)
        params = torch.einsum("...h,iho->...io", self._hidden(x), table)
        return params[..., : self.in_dim, :], params[..., self.in_dim, :]

    def _product(self, x_hat: Tensor, g_hat: Tensor) -> Tensor:
        """``(x̂ ⊗ ĝ) table`` for rows ``x̂ (n, in+1)`` and ``ĝ (n, hh+1)``."""
        return OuterProductLinear.apply(x_hat, g_hat, self.table)

    def forward(self, x: Tensor) -> Tensor:
        """Maps rows ``x (..., in)`` to ``W(x)ᵀ x + b(x)``, shape ``(..., out)``."""
        rows = x.reshape(-1, self.in_dim)
        return self._product(F.pad(rows, (0, 1), value=1.0), self._hidden(rows)).view(*x.shape[:-1], self.out_dim)


class OuterProductLinear(torch.autograd.Function):
    """``y = (x̂ ⊗ ĝ) table`` for rows ``x̂ (n, I)``, ``ĝ (n, H)`` and ``table (I·H, out)``: autograd's own
    product, except that the backward's ``∂y/∂(x̂ ⊗ ĝ)`` GEMM gets a width padded to a multiple of 8 (its
    ``I·H`` = 19·17 columns took twice the time of 328 on an AVX2 CPU, the largest GEMM of HGAP's backward)
    and the outer product's gradient goes straight to the factors that need one."""

    @staticmethod
    def forward(ctx, x_hat: Tensor, g_hat: Tensor, table: Tensor) -> Tensor:  # noqa: D102
        outer = (x_hat.unsqueeze(-1) * g_hat.unsqueeze(-2)).flatten(-2)
        ctx.save_for_backward(x_hat, g_hat, outer, table)
        return outer @ table

    @staticmethod
    def backward(ctx, grad: Tensor) -> tuple[Tensor | None, Tensor | None, Tensor | None]:  # noqa: D102
        x_hat, g_hat, outer, table = ctx.saved_tensors
        width = outer.shape[-1]
        padded = F.pad(table.t(), (0, -width % 8))
        d_outer = (grad @ padded)[:, :width].unflatten(-1, (x_hat.shape[-1], g_hat.shape[-1]))
        need_x, need_g, need_table = ctx.needs_input_grad
        return ((d_outer * g_hat.unsqueeze(-2)).sum(-1) if need_x else None,
                (d_outer * x_hat.unsqueeze(-1)).sum(-2) if need_g else None,
                outer.t() @ grad if need_table else None)


class FactorisedHyperLinear(nn.Module):
    """``HyperLinear`` with a factorised (low-rank) output layer: ``W(x) = A diag(c(x)) B``.

    ``c(x) = V ĝ(x) ∈ R^r`` comes from the same two-layer hypernetwork trunk, so every row still gets
    its own weight matrix (of rank at most ``r``) and bias ``b(x) = Bᵀ (c(x) ⊙ a₀)``, where ``a₀`` is the row
    of ``A`` for the constant input 1. ``y = Bᵀ (c(x) ⊙ (Aᵀ x̂))`` costs ``((in+1) + (hh+1) + out)·r``
    multiply-adds per row instead of ``(in+1)(hh+1)·out``.

    Args:
        in_dim: Row feature size.
        out_dim: Output size.
        hyper_hidden_dim: Hidden width of the hypernetwork.
        rank: ``r``.
    """

    def __init__(self, in_dim: int, out_dim: int, hyper_hidden_dim: int, rank: int) -> None:
        super().__init__()
        self.in_dim, self.out_dim = in_dim, out_dim
        self.trunk = orthogonal_linear(in_dim, hyper_hidden_dim)
        self.scale = orthogonal_linear(hyper_hidden_dim, rank, gain=1.0)  # V (its bias: the constant of ĝ)
        nn.init.ones_(self.scale.bias)  # start as a fixed rank-r linear map, modulated per row
        self.left = orthogonal_linear(in_dim + 1, rank, gain=1.0, bias=False)  # Aᵀ
        self.right = orthogonal_linear(rank, out_dim, gain=1.0, bias=False)  # Bᵀ

    def _scales(self, x: Tensor) -> Tensor:
        return self.scale(F.relu(self.trunk(x)))

    def generate(self, x: Tensor) -> tuple[Tensor, Tensor]:
        """Returns the generated ``W(x) (..., in, out)`` and ``b(x) (..., out)`` for rows ``x (..., in)``."""
        a, b = self.left.weight.t(), self.right.weight.t()  # (in+1, r), (r, out)
        params = torch.einsum("ir,...r,ro->...io", a, self._scales(x), b)
        return params[..., : self.in_dim, :], params[..., self.in_dim, :]

    def forward(self, x: Tensor) -> Tensor:
        """Maps rows ``x (..., in)`` to ``W(x)ᵀ x + b(x)``, shape ``(..., out)``."""
        return self.right(self._scales(x) * self.left(F.pad(x, (0, 1), value=1.0)))
