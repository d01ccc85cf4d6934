"""Builders of agent networks and critics by name."""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any, TypeVar

from hgap_mj.nets.base import AgentNet, ObsDims, build_config
from hgap_mj.nets.critics import (
    Critic,
    HGAPQCritic,
    HGAPValueCritic,
    JointQCritic,
    MLPQCritic,
    MLPValueCritic,
    QCritic,
    ValueCritic,
)
from hgap_mj.nets.deepset import DeepSetAgent
from hgap_mj.nets.gru import GRUAgent
from hgap_mj.nets.hgap import HGAPAgent
from hgap_mj.nets.hpn import HPNAgent
from hgap_mj.nets.updet import UPDeTAgent

AGENTS: Mapping[str, type[AgentNet]] = {
    cls.name: cls for cls in (HGAPAgent, GRUAgent, HPNAgent, UPDeTAgent, DeepSetAgent)
}
"""Agent networks by name."""
CRITICS: Mapping[str, type[ValueCritic]] = {cls.name: cls for cls in (HGAPValueCritic, MLPValueCritic)}
"""Value critics by name."""
Q_CRITICS: Mapping[str, type[QCritic]] = {cls.name: cls for cls in (HGAPQCritic, MLPQCritic)}
"""Q critics by name."""
JOINT_Q_CRITICS: Mapping[str, type[JointQCritic]] = {cls.name: cls for cls in (JointQCritic,)}
"""Joint-action Q critics (MADDPG's) by name."""

_Net = TypeVar("_Net", bound=AgentNet | Critic)


def _build(kind: str, registry: Mapping[str, type[_Net]], name: str, obs_space: Any, cfg: Mapping[str, Any]) -> _Net:
    if name not in registry:
        raise ValueError(f"unknown {kind} {name!r}; valid choices: {sorted(registry)}")
    cls = registry[name]
    return cls(ObsDims.from_space(obs_space), build_config(cls.config_cls, name, cfg))  # type: ignore[arg-type]


def build_agent(name: str, obs_space: Any, **cfg: Any) -> AgentNet:
    """Builds an agent network.

    Args:
        name: One of ``hgap``, ``gru``, ``hpn``, ``updet``, ``deepset``.
        obs_space: The agent's observation space, a ``gymnasium.spaces.Dict`` with ``own (d_own,)``
            and ``entities (M, d_ent)``.
        **cfg: Fields of the net's config dataclass (e.g. ``embed_dim``, ``hidden_dim``,
            ``feature_names``); ``net.config`` holds them all, so
            ``build_agent(net.name, obs_space, **net.config)`` rebuilds the same architecture.

    Returns:
        The network.

    Raises:
        ValueError: On an unknown name or config key (listing the valid ones), or invalid values.
    """
    return _build("agent network", AGENTS, name, obs_space, cfg)


def build_critic(name: str, obs_space: Any, **cfg: Any) -> ValueCritic:
    """Builds a state-value critic ``V(own, entities, entity_mask) -> (B,)``.

    Args:
        name: ``hgap`` or ``mlp``.
        obs_space: The agent-specific global-state space, in the observation's ``own``/``entities`` layout.
        **cfg: Fields of the critic's config dataclass.

    Raises:
        ValueError: On an unknown name or config key, or invalid values.
    """
    return _build("critic", CRITICS, name, obs_space, cfg)


def build_q_critic(name: str, obs_space: Any, **cfg: Any) -> QCritic:
    """Builds an action-value critic ``Q(own, entities, entity_mask, own_action, entity_actions) -> (B,)``.

    Args:
        name: ``hgap`` or ``mlp``.
        obs_space: The agent-specific global-state space.
        **cfg: Fields of the critic's config dataclass; ``action_dim`` is required.

    Raises:
        ValueError: On an unknown name or config key, a missing ``action_dim``, or invalid values.
    """
    return _build("Q critic", Q_CRITICS, name, obs_space, cfg)


def build_joint_q_critic(name: str, obs_space: Any, **cfg: Any) -> JointQCritic:
    """Builds MADDPG's joint-action critic ``Q(own, entities, entity_mask, move, engage) -> (B, N)``.

    Args:
        name: ``hgap``.
        obs_space: The agent-specific global-state space.
        **cfg: Fields of the critic's config dataclass (the value critic's of the same name).

    Raises:
        ValueError: On an unknown name or config key, or invalid values.
    """
    return _build("joint Q critic", JOINT_Q_CRITICS, name, obs_space, cfg)
