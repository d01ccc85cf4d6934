"""The agent-network interface shared by HGAP and the baselines."""

from __future__ import annotations

import abc
import dataclasses
import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import Any, ClassVar

import torch
from torch import Tensor, nn

from hgap_mj.nets.layers import POLICY_HEAD_GAIN, orthogonal_linear

Encoded = dict[str, Tensor]
"""What ``AgentNet.encode`` hands to ``decode``: named tensors, each with the batch as leading dimension."""

MOVE_DIM = 2
"""Size of the ``move`` action (left and right wheel command), fixed by the action contract."""


@dataclass(frozen=True)
class ObsDims:
    """Sizes read from an agent's observation space.

    Attributes:
        own_dim: ``d_own``, size of the agent's own feature vector.
        num_entities: ``M``, number of entity rows the space was built for.
        entity_dim: ``d_ent``, size of one entity row.
    """

    own_dim: int
    num_entities: int
    entity_dim: int

    @classmethod
    def from_space(cls, obs_space: Any) -> ObsDims:
        """Reads the sizes from a ``gymnasium.spaces.Dict`` (or a mapping of spaces).

        The space needs ``own (d_own,)`` and ``entities (M, d_ent)``; other keys are ignored.

        Raises:
            ValueError: If a key is missing or a shape has the wrong rank.
        """
        keys = set(obs_space.keys())  # not `in obs_space`: for a gymnasium Space that tests membership of a sample
        for key, rank in (("own", 1), ("entities", 2)):
            if key not in keys:
                raise ValueError(f"observation space needs key {key!r}; got keys {sorted(keys)}")
            shape = tuple(obs_space[key].shape)
            if len(shape) != rank:
                raise ValueError(f"observation space {key!r} must have rank {rank}; got shape {shape}")
        (own_dim,) = obs_space["own"].shape
        num_entities, entity_dim = obs_space["entities"].shape
        return cls(int(own_dim), int(num_entities), int(entity_dim))


@dataclass
class NetConfig:
    """Fields every agent and critic config has; subclasses add their hyperparameters.

    Every positive-int field is validated in ``__post_init__``.
    """

    feature_names: dict[str, list[str]] | None = None
    """``env.feature_names()``: column names of ``own`` and ``entities``. Checked against the
    observation sizes when given; required by nets that look columns up by name (HPN)."""

    def __post_init__(self) -> None:
        for field in dataclasses.fields(self):
            value = getattr(self, field.name)
            if isinstance(value, int) and not isinstance(value, bool) and value < 1:
                raise ValueError(f"{type(self).__name__}.{field.name} must be >= 1; got {value}")


@dataclass
class AgentConfig(NetConfig):
    """Fields every agent network has."""

    hidden_dim: int = 64
    """``H``, size of the GRU hidden state."""
    init_log_std: float = -0.5
    """Initial log-std of the pre-squash move Gaussian: the bias of its state-dependent head (``distributions``)."""


def check_feature_names(feature_names: Mapping[str, list[str]] | None, dims: ObsDims) -> None:
    """Checks that ``feature_names`` (if given) matches the observation sizes.

    Raises:
        ValueError: On a missing key or a length mismatch.
    """
    if feature_names is None:
        return
    for key, size in (("own", dims.own_dim), ("entities", dims.entity_dim)):
        if key not in feature_names:
            raise ValueError(f"feature_names needs key {key!r}; got keys {sorted(feature_names)}")
        if len(feature_names[key]) != size:
            raise ValueError(
                f"feature_names[{key!r}] has {len(feature_names[key])} names but the observation has {size} columns"
            )


def build_config(config_cls: Callable[..., NetConfig], net_name: str, cfg: Mapping[str, Any]) -> NetConfig:
    """Instantiates ``config_cls(**cfg)``, turning unknown keys into a ValueError listing valid ones."""
    valid = sorted(f.name for f in dataclasses.fields(config_cls))  # type: ignore[arg-type]
    unknown = sorted(set(cfg) - set(valid))
    if unknown:
        raise ValueError(f"unknown config key(s) {unknown} for {net_name!r}; valid keys: {valid}")
    return config_cls(**cfg)


@dataclass
class AgentOut:
    """Output of ``AgentNet.forward`` for a batch of ``B`` agents observing ``M`` entities.

    Attributes:
        move_mean: ``(B, 2)`` mean of the pre-squash Gaussian: the deterministic command is ``tanh(move_mean)``.
        move_log_std: ``(B, 2)`` its log-std (``HybridActionDist``).
        engage_logits: ``(B, M+1)`` unmasked logits; index 0 is "none", ``j+1`` targets row ``j``.
        hidden: ``(B, H)`` new recurrent state.
        attention: ``(B, M+1, M+1)`` node-to-node weights of the last attention layer averaged
            over heads (node 0 is the agent itself), or None for nets without attention.
    """

    move_mean: Tensor
    move_log_std: Tensor
    engage_logits: Tensor
    hidden: Tensor
    attention: Tensor | None = None


NO_CAP = float(torch.finfo(torch.float32).max)
"""The move log-std bound that bounds nothing (finite, so that weight checks pass it)."""


class EgoHeads(nn.Module):
    """Move location and spread, and the "none" logit, from the recurrent state ``h``.

    The move log-std is state-dependent: a linear head with a small-gain weight and bias
    ``init_log_std``. A state-independent log-std parameter stepped by Adam at the actor's learning
    rate barely moved in training (0.60 → 0.56 in 300k env steps), which left the sampled policy
    far noisier than its mode; a head lets the policy sharpen where it is sure.

    Args:
        hidden_dim: ``H``.
        init_log_std: Initial log-std.
    """

    def __init__(self, hidden_dim: int, init_log_std: float) -> None:
        super().__init__()
        self.move_mean = orthogonal_linear(hidden_dim, MOVE_DIM, gain=POLICY_HEAD_GAIN)
        self.move_log_std = orthogonal_linear(hidden_dim, MOVE_DIM, gain=POLICY_HEAD_GAIN)
        nn.init.constant_(self.move_log_std.bias, float(init_log_std))
        self.none_logit = orthogonal_linear(hidden_dim, 1, gain=POLICY_HEAD_GAIN)
        # an upper bound on the move log-std that a trainer may lower as it goes (AgentNet.cap_move_std); a buffer,
        # so that it travels with the weights to rollout workers and into checkpoints
        self.register_buffer("max_move_log_std", torch.tensor(NO_CAP))

    def forward(self, h: Tensor) -> tuple[Tensor, Tensor, Tensor]:
        """Maps ``h (B, H)`` to ``move_mean (B, 2)``, ``move_log_std (B, 2)``, ``none_logit (B, 1)``."""
        return self.move_mean(h), torch.minimum(self.move_log_std(h), self.max_move_log_std), self.none_logit(h)

    def _load_from_state_dict(self, state_dict: dict[str, Any], prefix: str, *args: Any) -> None:
        # weights saved before the cap existed have none: they load uncapped
        state_dict.setdefault(prefix + "max_move_log_std", torch.tensor(NO_CAP))
        super()._load_from_state_dict(state_dict, prefix, *args)


class AgentNet(nn.Module, abc.ABC):
    """Base class of the agent networks: recurrent, per-agent, shared across agents.

    Subclasses set ``name`` and ``config_cls`` and implement a step as two halves: ``encode`` (everything that
    does not depend on the recurrent state) and ``decode`` (the recurrent update and the heads).

    Args:
        dims: Observation sizes.
        cfg: The net's config dataclass.
    """

    name: ClassVar[str]
    config_cls: ClassVar[type[AgentConfig]]

    def __init__(self, dims: ObsDims, cfg: AgentConfig) -> None:
        super().__init__()
        check_feature_names(cfg.feature_names, dims)
        self.dims = dims
        self.cfg = cfg

    @property
    def hidden_dim(self) -> int:
        """``H``, size of the recurrent state."""
        return self.cfg.hidden_dim

    @property
    def config(self) -> dict[str, Any]:
        """The hyperparameters as a plain dict: ``build_agent(net.name, space, **net.config)`` rebuilds the net."""
        return dataclasses.asdict(self.cfg)

    def cap_move_std(self, std: float | None) -> None:
        """Bound the move's pre-squash std by ``std`` in every forward from now on (None: no bound). The bound is
        written in place, so processes that share the weights' memory see it too."""
        self.ego.max_move_log_std.fill_(NO_CAP if std is None else math.log(std))

    def initial_state(self, batch: int) -> Tensor:
        """Zero recurrent state ``(batch, H)`` on the parameters' device and dtype."""
        p = next(self.parameters())
        return torch.zeros(batch, self.hidden_dim, device=p.device, dtype=p.dtype)

    def prepare_inputs(self, own: Tensor, entities: Tensor, entity_mask: Tensor) -> tuple[Tensor, Tensor]:
        """Validates shapes, and zeroes unsensed rows so their features cannot reach any output.

        Returns:
            ``entities (B, M, d_ent)`` with unsensed rows zeroed, and ``entity_mask (B, M)`` as bool.

        Raises:
            ValueError: With expected vs got shapes.
        """
        check_entity_inputs(self.dims, own, entities, entity_mask)
        mask = entity_mask.to(torch.bool)
        return entities * mask.unsqueeze(-1).to(entities.dtype), mask

    def forward(self, own: Tensor, entities: Tensor, entity_mask: Tensor, hidden: Tensor) -> AgentOut:
        """One recurrent step: ``decode(encode(own, entities, entity_mask), hidden)``.

        Args:
            own: ``(B, d_own)`` own features.
            entities: ``(B, M, d_ent)`` entity rows (allies, enemies, landmarks).
            entity_mask: ``(B, M)`` bool, true where the row is sensed.
            hidden: ``(B, H)`` previous recurrent state.

        Returns:
            The step's ``AgentOut``.

        Raises:
            ValueError: With expected vs got shapes.
        """
        if hidden.shape != (own.shape[0], self.hidden_dim):
            raise ValueError(f"hidden: expected shape {(own.shape[0], self.hidden_dim)}, got {tuple(hidden.shape)}")
        return self.decode(self.encode(own, entities, entity_mask), hidden)

    @abc.abstractmethod
    def encode(self, own: Tensor, entities: Tensor, entity_mask: Tensor) -> Encoded:
        """The part of a step that does not depend on the recurrent state (shapes as in ``forward``).

        Training runs it once over every step of a sequence batch (``unroll_steps``), which costs far less
        than ``L`` small calls; only ``decode`` runs step by step.

        Returns:
            Tensors whose leading dimension is ``B``, for ``decode``.
        """

    @abc.abstractmethod
    def decode(self, encoded: Encoded, hidden: Tensor) -> AgentOut:
        """The rest of the step: the recurrent update and the heads, from ``encode``'s output and ``hidden (B, H)``."""


def unroll_steps(net: nn.Module, own: Tensor, entities: Tensor, entity_mask: Tensor, starts: Tensor,
                 hidden0: Tensor) -> tuple[Tensor, Tensor, Tensor]:
    """Runs a recurrent net over chunks, resetting the hidden state at episode starts: ``encode`` once over
    all ``U·L·N`` observations, then ``decode`` step by step.

    Args:
        net: An ``AgentNet`` (anything with its ``encode`` and ``decode``).
        own: ``(U, L, N, d_own)``; entities ``(U, L, N, M, d_ent)``; entity_mask ``(U, L, N, M)``.
        starts: ``(U, L)`` bool, step ``l`` of unit ``u`` starts an episode (its arena's agents reset).
        hidden0: ``(U, N, H)`` hidden state fed into step 0.

    Returns:
        ``move_mean (U, L, N, 2)``, ``move_log_std (U, L, N, 2)``, ``engage_logits (U, L, N, M+1)``.
    """
    U, L, N = own.shape[:3]
    width = U * N

    def steps_first(x: Tensor) -> Tensor:  # (U, L, N, ...) -> (L·U·N, ...): step l is rows [l·U·N, (l+1)·U·N)
        return x.transpose(0, 1).reshape(L * width, *x.shape[3:])

    encoded = net.encode(steps_first(own), steps_first(entities), steps_first(entity_mask))
    per_step = {k: v.split(width) for k, v in encoded.items()}  # one backward for all L pieces (slicing: L)
    h = hidden0.reshape(width, -1)
    means, log_stds, logits = [], [], []
    for step in range(L):
        out = net.decode({k: v[step] for k, v in per_step.items()}, h * episode_keep(starts[:, step], N, h.dtype))
        h = out.hidden
        means.append(out.move_mean.view(U, N, -1))
        log_stds.append(out.move_log_std.view(U, N, -1))
        logits.append(out.engage_logits.view(U, N, -1))
    return torch.stack(means, 1), torch.stack(log_stds, 1), torch.stack(logits, 1)


def episode_keep(starts: Tensor, num_agents: int, dtype: torch.dtype) -> Tensor:
    """``(U·N, 1)`` 0 for the agents of units whose episode starts now (``starts (U,)``), else 1."""
    return (~starts).repeat_interleave(num_agents).unsqueeze(-1).to(dtype)


def check_entity_inputs(dims: ObsDims, own: Tensor, entities: Tensor, entity_mask: Tensor) -> None:
    """Raises ValueError unless ``own (B, d_own)``, ``entities (B, M, d_ent)``, ``entity_mask (B, M)``."""
    batch = own.shape[0]
    if own.ndim != 2 or own.shape[1] != dims.own_dim:
        raise ValueError(f"own: expected shape (B, {dims.own_dim}), got {tuple(own.shape)}")
    if entities.ndim != 3 or entities.shape[0] != batch or entities.shape[2] != dims.entity_dim:
        raise ValueError(f"entities: expected shape ({batch}, M, {dims.entity_dim}), got {tuple(entities.shape)}")
    if entity_mask.shape != entities.shape[:2]:
        raise ValueError(f"entity_mask: expected shape {tuple(entities.shape[:2])}, got {tuple(entity_mask.shape)}")


def with_none_logit(none_logit: Tensor, entity_logits: Tensor) -> Tensor:
    """Joins ``none_logit (B, 1)`` and ``entity_logits (B, M)`` into ``(B, M+1)``, "none" first."""
    return torch.cat([none_logit, entity_logits], dim=-1)
