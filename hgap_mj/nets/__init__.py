"""Agent networks (HGAP and baselines), centralised critics, and the hybrid action distribution.

Public API: ``build_agent``, ``build_critic``, ``build_q_critic``, ``build_joint_q_critic``, ``AgentNet``,
``AgentOut``, ``HybridActionDist``.

Choices, each documented where it is made:

* Move log-std: a state-dependent head (``base.EgoHeads``).
* Move distribution: a tanh-squashed Gaussian with the exact Jacobian; the deterministic command
  ``tanh(move_mean)`` is each wheel's median, and no sample is clipped (``distributions``).
* HPN entity type: the team one-hot (``team_ally/team_enemy/team_landmark``); unit type stays a
  feature of the hypernetworks' input (``hpn``).
* HGAP attention vectors: ``Γ[k,j] = H_atten(o_j)``, generated per node from its raw features,
  which keeps the attention dynamic (``graph_attention``).
"""

from hgap_mj.nets.base import MOVE_DIM, AgentNet, AgentOut, ObsDims
from hgap_mj.nets.critics import JointQCritic, QCritic, ValueCritic
from hgap_mj.nets.distributions import ActionTerms, HybridAction, HybridActionDist
from hgap_mj.nets.factory import (
    AGENTS,
    CRITICS,
    JOINT_Q_CRITICS,
    Q_CRITICS,
    build_agent,
    build_critic,
    build_joint_q_critic,
    build_q_critic,
)

__all__ = [
    "AGENTS",
    "CRITICS",
    "JOINT_Q_CRITICS",
    "MOVE_DIM",
    "Q_CRITICS",
    "ActionTerms",
    "AgentNet",
    "AgentOut",
    "HybridAction",
    "HybridActionDist",
    "JointQCritic",
    "ObsDims",
    "QCritic",
    "ValueCritic",
    "build_agent",
    "build_critic",
    "build_joint_q_critic",
    "build_q_critic",
]
