"""The critics' targets, apart from the losses (as TorchRL's ``objectives.value`` keeps its estimators).

MAPPO (``compute_targets``): the centralised critic's values of a whole rollout, their bootstrap at truncations,
terminations and physics faults, GAE, and the value and advantage normalisers. Bootstrapping: an episode that ends
by *termination* (a team wiped out) has value 0 after its last step; one that is *truncated* by the time limit
bootstraps with the critic's value of its final state (``info["final_state"]``); the last step of a rollout
bootstraps with the value of the state the next rollout continues from. An arena whose physics *faulted* is never
bootstrapped from its (non-finite) state: its last step gets no advantage and counts in no loss or statistic (it is
marked inactive).

MADDPG (``n_step_targets``): n-step TD targets over replayed sequences, cut at sequence and episode ends.
"""

from __future__ import annotations

import math

import torch
from torch import Tensor

from hgap_mj.algos.acting import RolloutStats, on_device
from hgap_mj.algos.buffers import Rollout, compute_gae
from hgap_mj.algos.normalizers import ValueNorm, normalize_advantages
from hgap_mj.nets import ValueCritic


def explained_variance(pred: Tensor, target: Tensor, mask: Tensor) -> float:
    """``1 - Var(target - pred) / Var(target)`` over the masked entries (nan if Var(target) is 0)."""
    m = mask.to(torch.bool)
    y, p = target[m].double(), pred[m].double()
    var_y = y.var(unbiased=False) if y.numel() else torch.tensor(0.0)
    return math.nan if var_y.item() == 0 else float(1.0 - (y - p).var(unbiased=False) / var_y)


def critic_values(critic: ValueCritic, own: Tensor, entities: Tensor, batch: int = 8192) -> Tensor:
    """Critic outputs for states ``own (..., d_own)``, ``entities (..., M, d_ent)`` in slices of ``batch``."""
    lead = own.shape[:-1]
    own, entities = own.reshape(-1, own.shape[-1]), entities.reshape(-1, *entities.shape[-2:])
    mask = torch.ones(entities.shape[:2], dtype=torch.bool, device=entities.device)
    out = [critic(own[i:i + batch], entities[i:i + batch], mask[i:i + batch]) for i in range(0, own.shape[0], batch)]
    return torch.cat(out).view(lead)


@torch.inference_mode()
def compute_targets(buf: Rollout, stats: RolloutStats, critic: ValueCritic, value_norm: ValueNorm | None,
                    gamma: float, gae_lambda: float, norm_advantages: bool = True) -> float:
    """Fills ``buf.values`` (normalised critic outputs), ``buf.advantages`` and ``buf.returns``.

    Bootstraps with ``V(final state)`` where an episode was truncated by the time limit, 0 where it
    terminated, and ``V(state after the last step)`` at the end of the rollout. A step whose physics
    faulted is cut out: the episode ends before it, bootstrapped with ``V`` of the last finite state,
    and the (non-finite) state after it never reaches the critic; the step itself is inactive. Then updates the
    value normaliser with the new returns of active agents and normalises the advantages over them.

    Args:
        gamma, gae_lambda: GAE's discount and λ.
        norm_advantages: Normalise the advantages over the active agents.

    Returns:
        The explained variance of the returns by the values (active agents).
    """
    T, dev = buf.length, buf.values.device
    denorm = value_norm.denormalize if value_norm is not None else (lambda x: x)
    v = critic_values(critic, buf.state_own, buf.state_entities)  # (T+1, B, N), normalised
    buf.values.copy_(v[:T])
    values = denorm(v[:T])
    next_values = denorm(v[1:]).clone()
    next_values[buf.terminated] = 0.0
    for t, ids, own, ents in stats.finals:
        next_values[t, on_device(ids, dev)] = denorm(critic_values(critic, own, ents))
    cuts = buf.done.clone()
    for t, ids in stats.faults:  # the faulted step is inactive; the episode is cut (and bootstrapped) before it
        next_values[t, on_device(ids, dev)] = 0.0
        if t > 0:
            cuts[t - 1, on_device(ids, dev)] = True
    adv, ret = compute_gae(buf.reward, values, next_values, cuts.unsqueeze(-1), gamma, gae_lambda)
    buf.returns.copy_(ret)
    buf.advantages.copy_(normalize_advantages(adv, buf.active) if norm_advantages else adv)
    if value_norm is not None:
        value_norm.update(ret, buf.active)
    return explained_variance(values, ret, buf.active)


def n_step_targets(reward: Tensor, terminated: Tensor, truncated: Tensor, q_next: Tensor, gamma: float, n: int
                   ) -> tuple[Tensor, Tensor]:
    """n-step TD targets of ``l`` consecutive steps.

    Step ``t``'s window is steps ``t .. t+m−1``, ``m ≤ n``, cut at the last step and before a truncated step
    (whose successor belongs to another episode); it ends with a terminated step, without bootstrap.

    Args:
        reward, terminated, truncated: ``(U, l)`` of the steps.
        q_next: ``(U, l, N)``: ``Q'(s_{t+1})`` of each step's successor state.
        gamma: Discount.
        n: Longest window.

    Returns:
        ``targets (U, l, N)`` and ``valid (U, l)``: false where step ``t`` itself is truncated (no target).
    """
    U, l = reward.shape
    steps = torch.arange(l, device=reward.device)
    ret = torch.zeros_like(reward)
    discount = torch.ones_like(reward)
    running = torch.ones_like(terminated)  # the window of t is still open at offset j
    ended = torch.zeros_like(terminated)  # it reached a terminated step
    last = steps.expand(U, l).clone()  # the window's last step: the bootstrap is q_next there
    for j in range(n):
        at = (steps + j).clamp(max=l - 1)
        running = running & (steps + j < l) & ~(truncated[:, at] & (j > 0))
        ret = ret + torch.where(running, discount * reward[:, at], 0.0)
        discount = torch.where(running, discount * gamma, discount)
        last = torch.where(running, at, last)
        ended = ended | (running & terminated[:, at])
        running = running & ~terminated[:, at] & ~truncated[:, at]
    bootstrap = q_next.gather(1, last.unsqueeze(-1).expand_as(q_next))
    return ret.unsqueeze(-1) + (discount * ~ended).unsqueeze(-1) * bootstrap, ~truncated
