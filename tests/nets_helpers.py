"""Synthetic observations and small nets for the hgap_mj.nets tests (no env needed).

Imported by the test modules as ``nets_helpers`` (pytest puts ``tests/`` on ``sys.path``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import gymnasium as gym
import numpy as np
import torch
from torch import Tensor, nn

from hgap_mj.nets import AgentOut, build_agent
from hgap_mj.nets.base import AgentNet

ENTITY_COLUMNS = (
    "rel_x rel_y dist rel_vx rel_vy rel_sin_heading rel_cos_heading health cooldown "
    "team_ally team_enemy team_landmark unit_trooper unit_scout unit_tank unit_sniper unit_medic alive"
).split()
TEAM = ENTITY_COLUMNS.index("team_ally")
UNIT = ENTITY_COLUMNS.index("unit_trooper")
ALIVE = ENTITY_COLUMNS.index("alive")
NUM_UNITS = 5
OWN_DIM = 13
ENTITY_DIM = len(ENTITY_COLUMNS)
AGENT_NAMES = ("hgap", "gru", "hpn", "updet", "deepset")
SET_NETS = ("hgap", "hpn", "updet", "deepset")
"""Nets whose parameters do not depend on M (entity-set nets)."""
ATTENTION_NETS = ("hgap", "updet")

SMALL_CFG: dict[str, dict[str, Any]] = {
    "hgap": {"embed_dim": 16, "hidden_dim": 12, "hyper_hidden_dim": 8, "num_layers": 2, "num_heads": 2},
    "gru": {"hidden_dim": 12, "mlp_hidden_dim": 16},
    "hpn": {"hidden_dim": 12, "hyper_hidden_dim": 8, "num_heads": 2},
    "updet": {"embed_dim": 12, "hidden_dim": 12, "ff_dim": 16},
    "deepset": {"embed_dim": 16, "hidden_dim": 12},
}
"""Small configs (two layers / heads where the net has them) to keep the suite fast."""




def feature_names(own_dim: int = OWN_DIM) -> dict[str, list[str]]:
    """``env.feature_names()`` for the synthetic layout."""
    return {"own": [f"own_{i}" for i in range(own_dim)], "entities": list(ENTITY_COLUMNS)}


def obs_space(num_entities: int, own_dim: int = OWN_DIM) -> gym.spaces.Dict:
    """Per-agent observation space in the env's layout."""
    return gym.spaces.Dict(
        {
            "own": gym.spaces.Box(-1.0, 1.0, (own_dim,), np.float32),
            "entities": gym.spaces.Box(-1.0, 1.0, (num_entities, ENTITY_DIM), np.float32),
            "entity_mask": gym.spaces.MultiBinary(num_entities),
            "engage_mask": gym.spaces.MultiBinary(num_entities + 1),
        }
    )


@dataclass(frozen=True)
class Layout:
    """Entity rows: allies, then enemies, then landmarks."""

    allies: int
    enemies: int
    landmarks: int

    @property
    def m(self) -> int:
        return self.allies + self.enemies + self.landmarks

    @property
    def groups(self) -> list[range]:
        """Row ranges of the three team groups."""
        a, e = self.allies, self.allies + self.enemies
        return [range(0, a), range(a, e), range(e, self.m)]


def build(name: str, num_entities: int = 6, seed: int = 0, **overrides: Any) -> AgentNet:
    """A small agent net, with feature names, in float64 so invariance checks are exact to 1e-5.

    Freshly initialised: every bias is zero and the output heads have a small gain, which hides
    masking leaks (``φ(0) = 0`` for a bias-free ReLU MLP). Property tests use ``build_random``.
    """
    torch.manual_seed(seed)
    cfg = {**SMALL_CFG[name], **overrides}
    return build_agent(name, obs_space(num_entities), feature_names=feature_names(), **cfg).double()


BIAS_STD = 0.5
"""Std of the randomised 1-D parameters (biases, LayerNorm scales and shifts)."""


def randomise_parameters(module: torch.nn.Module, seed: int) -> torch.nn.Module:
    """Redraws every parameter of ``module`` in place from a seeded normal; returns ``module``.

    1-D parameters (biases, LayerNorm affine) get std ``BIAS_STD``; matrices get std
    ``1/sqrt(fan_in)`` so pre-activations stay O(1) (outputs of the small nets are O(1), GRU
    states mostly unsaturated, attention far from one-hot). ``fan_in`` is the input dimension
    of a ``(out, in)`` weight; for ``HyperLinear.table`` (``y = (x̂ ⊗ ĝ) table``) it is dim 0.
    Non-zero biases make ``f(0) ≠ 0`` for every layer, so a row that is zeroed but not masked
    (or masked before a layer but not after it) changes the outputs.
    """
    gen = torch.Generator().manual_seed(seed)
    with torch.no_grad():
        for pname, p in module.named_parameters():
            if p.ndim == 1:
                std = BIAS_STD
            else:
                fan_in = p.shape[0] if pname.endswith("table") else math.prod(p.shape[1:])
                std = 1.0 / math.sqrt(fan_in)
            p.copy_(torch.randn(p.shape, generator=gen, dtype=torch.float64).to(p.dtype) * std)
    return module


def build_random(name: str, num_entities: int = 6, seed: int = 0, **overrides: Any) -> AgentNet:
    """``build`` with every parameter randomised (``randomise_parameters``): for PI/PE and masking tests."""
    return randomise_parameters(build(name, num_entities, seed, **overrides), seed)  # type: ignore[return-value]


def random_obs(layout: Layout, batch: int, gen: torch.Generator, sensed: float = 0.7) -> tuple[Tensor, Tensor, Tensor]:
    """``own (B, d_own)``, ``entities (B, M, 18)`` with team/unit one-hots, ``mask (B, M)`` bool.

    Unsensed rows are zero, as the env gives them.
    """
    m = layout.m
    own = torch.rand(batch, OWN_DIM, generator=gen, dtype=torch.float64) * 2 - 1
    entities = torch.rand(batch, m, ENTITY_DIM, generator=gen, dtype=torch.float64) * 2 - 1
    entities[..., TEAM : UNIT + NUM_UNITS] = 0.0
    for team, rows in enumerate(layout.groups):
        entities[:, rows.start : rows.stop, TEAM + team] = 1.0
    units = torch.randint(NUM_UNITS, (batch, m), generator=gen)
    entities[..., UNIT : UNIT + NUM_UNITS] = torch.nn.functional.one_hot(units, NUM_UNITS).double()
    entities[:, layout.allies + layout.enemies :, UNIT : UNIT + NUM_UNITS] = 0.0  # landmarks have no unit
    entities[..., ALIVE] = (torch.rand(batch, m, generator=gen) < 0.8).double()
    mask = torch.rand(batch, m, generator=gen) < sensed
    return own, entities * mask.unsqueeze(-1), mask


def group_permutation(layout: Layout, batch: int, gen: torch.Generator) -> Tensor:
    """``(B, M)`` row permutations that shuffle rows within each team group, one per batch element."""
    perms = []
    for _ in range(batch):
        perm = torch.cat(
            [torch.tensor(list(g), dtype=torch.long)[torch.randperm(len(g), generator=gen)] for g in layout.groups]
        )
        perms.append(perm)
    return torch.stack(perms)


def any_permutation(m: int, batch: int, gen: torch.Generator) -> Tensor:
    """``(B, M)`` arbitrary row permutations, one per batch element."""
    return torch.stack([torch.randperm(m, generator=gen) for _ in range(batch)])


def permute_rows(x: Tensor, perm: Tensor) -> Tensor:
    """Reorders dim 1 of ``x (B, M, ...)`` by ``perm (B, M)``: ``out[b, i] = x[b, perm[b, i]]``."""
    index = perm.view(*perm.shape, *([1] * (x.ndim - 2))).expand(*perm.shape, *x.shape[2:])
    return torch.gather(x, 1, index)


def padded_rows(real: Layout, padded: Layout) -> Tensor:
    """``(real.m,)`` row of each real entity in the padded layout: each team group's rows first, then padding.

    The env's layout for a larger task: a 3v3 agent's 2 allies and 3 enemies laid out as an 8v9
    agent's 7 ally and 9 enemy slots, with the extra slots unsensed.
    """
    rows = []
    for src, dst in zip(real.groups, padded.groups, strict=True):
        if len(dst) < len(src):
            raise ValueError(f"padded layout {padded} has fewer rows than {real} in a group")
        rows.extend(range(dst.start, dst.start + len(src)))
    return torch.tensor(rows, dtype=torch.long)


def pad_rows(x: Tensor, rows: Tensor, m: int, fill: Tensor | None = None) -> Tensor:
    """Scatters dim 1 of ``x (B, M, ...)`` to ``rows`` of a ``(B, m, ...)`` tensor.

    The other rows are zero (False for bool), as the env gives unsensed rows, or taken from ``fill``.
    """
    out = x.new_zeros(x.shape[0], m, *x.shape[2:]) if fill is None else fill.clone()
    out[:, rows] = x
    return out


class CounterActor(nn.Module):
    """A stand-in AgentNet: hidden' = hidden + 1, and move_mean reports the hidden state it was fed."""

    hidden_dim = 2

    def __init__(self, num_entities: int) -> None:
        super().__init__()
        self.m = num_entities
        self.dummy = nn.Parameter(torch.zeros(()))

    def initial_state(self, batch: int) -> torch.Tensor:
        return torch.zeros(batch, self.hidden_dim)

    def encode(self, own, entities, entity_mask):
        return {"own": own}

    def decode(self, encoded, hidden):
        b = encoded["own"].shape[0]
        return AgentOut(move_mean=hidden.clone() + 0 * self.dummy, move_log_std=torch.zeros(b, 2),
                        engage_logits=torch.zeros(b, self.m + 1), hidden=hidden + 1)

    def forward(self, own, entities, entity_mask, hidden):
        return self.decode(self.encode(own, entities, entity_mask), hidden)


def tree_equal(a: Any, b: Any) -> bool:
    """Exact equality of nested dicts, tuples and lists of arrays (seeded-determinism tests)."""
    if isinstance(a, dict):
        return a.keys() == b.keys() and all(tree_equal(a[k], b[k]) for k in a)
    if isinstance(a, (tuple, list)):
        return len(a) == len(b) and all(tree_equal(x, y) for x, y in zip(a, b))
    return np.array_equal(a, b)
