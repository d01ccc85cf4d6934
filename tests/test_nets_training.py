"""Gradients reach every parameter, and one optimiser step fits a toy target."""

from __future__ import annotations

import pytest
import torch
from nets_helpers import (
    AGENT_NAMES,
    Layout,
    build,
    random_obs,
)

from hgap_mj.nets import AgentOut
from hgap_mj.nets.distributions import HybridActionDist

LAYOUT = Layout(2, 3, 2)


def batch_for(name: str, seed: int = 0, batch: int = 16):
    gen = torch.Generator().manual_seed(seed)
    net = build(name, num_entities=LAYOUT.m, seed=seed)
    own, entities, mask = random_obs(LAYOUT, batch, gen, sensed=0.7)
    mask[0] = True  # every team type sensed somewhere (HPN has one hypernetwork per type)
    hidden = torch.randn(batch, net.hidden_dim, generator=gen, dtype=torch.float64)  # non-zero: W_hh gets gradient
    return net, own, entities, mask, hidden


def everything(out: AgentOut) -> torch.Tensor:
    """A loss that touches every output."""
    total = out.move_mean.sin().sum() + out.move_log_std.sum() + out.engage_logits.sin().sum() + out.hidden.sin().sum()
    return total if out.attention is None else total + (out.attention * torch.randn_like(out.attention)).sum()


@pytest.mark.parametrize("name", AGENT_NAMES)
def test_gradients_reach_every_parameter(name: str) -> None:
    net, own, entities, mask, hidden = batch_for(name)
    everything(net(own, entities, mask, hidden)).backward()
    for pname, p in net.named_parameters():
        assert p.grad is not None, f"{pname} gets no gradient"
        assert torch.isfinite(p.grad).all(), pname
        assert p.grad.abs().sum() > 0, f"{pname} gets an all-zero gradient"


@pytest.mark.parametrize("name", AGENT_NAMES)
def test_one_adam_step_lowers_a_supervised_loss(name: str) -> None:
    """Behaviour cloning of random targets through the hybrid distribution's log-likelihood."""
    net, own, entities, mask, hidden = batch_for(name, seed=1)
    gen = torch.Generator().manual_seed(2)
    engage_mask = torch.cat([torch.ones(mask.shape[0], 1, dtype=torch.bool), mask], dim=1)
    target_move = torch.rand(mask.shape[0], 2, generator=gen, dtype=torch.float64) * 2 - 1
    target_engage = torch.multinomial(engage_mask.double(), 1, generator=gen).squeeze(-1)

    def loss() -> torch.Tensor:
        out = net(own, entities, mask, hidden)
        dist = HybridActionDist(out.move_mean, out.move_log_std, out.engage_logits, engage_mask)
        return -dist.log_prob(target_move, target_engage).total.mean()

    opt = torch.optim.Adam(net.parameters(), lr=1e-3)
    before = loss()
    opt.zero_grad()
    before.backward()
    opt.step()
    with torch.no_grad():
        after = loss()
    assert after < before - 1e-4, (before.item(), after.item())
