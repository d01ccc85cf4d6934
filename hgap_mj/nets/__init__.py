"""Agent networks (HGAP and baselines), centralised critics, and the hybrid action distribution.

Public API (DESIGN §2): ``build_agent``, ``build_critic``, ``build_q_critic``, ``AgentNet``,
``AgentOut``, ``HybridActionDist``.
"""

from hgap_mj.nets.base import MOVE_DIM, AgentNet, AgentOut, ObsDims
from hgap_mj.nets.critics import QCritic, ValueCritic
from hgap_mj.nets.distributions import ActionTerms, HybridAction, HybridActionDist, clip_move
from hgap_mj.nets.factory import AGENTS, CRITICS, Q_CRITICS, build_agent, build_critic, build_q_critic

__all__ = [
    "AGENTS",
    "CRITICS",
    "MOVE_DIM",
    "Q_CRITICS",
    "ActionTerms",
    "AgentNet",
    "AgentOut",
    "HybridAction",
    "HybridActionDist",
    "ObsDims",
    "QCritic",
    "ValueCritic",
    "build_agent",
    "build_critic",
    "build_q_critic",
    "clip_move",
]
