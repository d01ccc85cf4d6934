"""TorchRL, the path into BenchMARL, wraps every task preset as a PettingZoo parallel env.

Skipped without torchrl (``pip install torchrl``; tested with 0.15). The wrapper's arguments are
torchrl 0.15's ``PettingZooWrapper(env, return_state, group_map, use_mask, categorical_actions,
seed, done_on_any)``. Agents named ``agent_i`` form one group ``"agent"`` by default.
"""

from __future__ import annotations

import numpy as np
import pytest
import torch

pytest.importorskip("torchrl")

from torchrl.data import Bounded, Categorical  # noqa: E402
from torchrl.envs.libs.pettingzoo import PettingZooWrapper  # noqa: E402
from torchrl.envs.utils import check_env_specs  # noqa: E402

import hgap_mj  # noqa: E402
from hgap_mj.env.task import list_tasks  # noqa: E402

pytestmark = pytest.mark.filterwarnings("ignore:PettingZoo in TorchRL is tested using version")

TASKS = list_tasks()
OBS_KEYS = ("own", "entities", "entity_mask", "engage_mask")


def benchmarl_wrapper(task: str, seed: int = 0, **overrides) -> PettingZooWrapper:
    """The wrapper a BenchMARL task needs for this env.

    * ``use_mask=True``: dead learners leave ``agents`` mid-episode; ``("agent", "mask")`` marks the
      live ones. Without a mask torchrl cannot step on past a death ("Dead agents found").
    * ``done_on_any=False``: the episode is done when every agent is. torchrl's parallel default
      (``any``) makes the first learner death end the episode, and reset the arena mid-battle.
    * ``return_state=True``: the flat global state (``state_space``) for centralised critics.
    * ``categorical_actions=True`` (the default): ``engage`` is an integer in ``[0, M]``.
    """
    return PettingZooWrapper(
        hgap_mj.make_env(task, **overrides), use_mask=True, done_on_any=False, return_state=True, seed=seed
    )


@pytest.mark.parametrize("task", TASKS)
def test_check_env_specs_for_every_task(task: str) -> None:
    """torchrl's own consistency check of specs against a short random rollout, plain and as for BenchMARL."""
    check_env_specs(PettingZooWrapper(hgap_mj.make_env(task)), seed=0)
    check_env_specs(benchmarl_wrapper(task), seed=0)


@pytest.mark.parametrize("task", TASKS)
def test_20_step_rollout_carries_the_pettingzoo_env_data(task: str) -> None:
    """Specs have the env's shapes, and a 20-step random rollout replays on the raw env step for step."""
    env = benchmarl_wrapper(task)
    raw = hgap_mj.make_env(task)
    agents, n = raw.possible_agents, len(raw.possible_agents)
    m, d_own, d_ent = raw.vec.num_entities, raw.vec.own_dim, raw.vec.entity_dim
    assert env.group_map == {"agent": agents}

    action = env.full_action_spec["agent", "action"]
    assert isinstance(action["move"], Bounded) and action["move"].shape == (n, 2)
    assert (action["move"].space.low == -1).all() and (action["move"].space.high == 1).all()
    assert isinstance(action["engage"], Categorical) and action["engage"].shape == (n,)
    assert action["engage"].space.n == m + 1
    obs_spec = env.full_observation_spec["agent", "observation"]
    assert {k: tuple(obs_spec[k].shape) for k in OBS_KEYS} == {
        "own": (n, d_own), "entities": (n, m, d_ent), "entity_mask": (n, m), "engage_mask": (n, m + 1)
    }
    assert env.full_observation_spec["state"].shape == raw.state_space.shape

    torch.manual_seed(0)
    td = env.rollout(20, tensordict=env.reset(seed=3), auto_reset=False)
    assert td.batch_size == (20,)
    assert env.full_observation_spec.is_in(td["next"].select(*env.full_observation_spec.keys(True, True)))
    assert td["next", "agent", "mask"].all() and not td["next", "done"].any()  # nobody dies in 20 steps

    first, _ = raw.reset(seed=3)
    for key in OBS_KEYS:
        expected = np.stack([first[a][key] for a in agents])
        np.testing.assert_array_equal(td["agent", "observation", key][0].numpy(), expected)
    for t in range(20):
        move, engage = td["agent", "action", "move"][t].numpy(), td["agent", "action", "engage"][t].numpy()
        obs, rewards, term, trunc, _ = raw.step(
            {a: {"move": move[i], "engage": int(engage[i])} for i, a in enumerate(agents)}
        )
        nxt = td["next"][t]
        for key in OBS_KEYS:
            expected = np.stack([obs[a][key] for a in agents])
            np.testing.assert_array_equal(nxt["agent", "observation", key].numpy(), expected)
        np.testing.assert_allclose(nxt["agent", "reward"].squeeze(-1).numpy(), [rewards[a] for a in agents], rtol=1e-6)
        assert nxt["agent", "terminated"].squeeze(-1).tolist() == [term[a] for a in agents]
        assert nxt["agent", "truncated"].squeeze(-1).tolist() == [trunc[a] for a in agents]
        np.testing.assert_array_equal(nxt["state"].numpy(), raw.state())


def test_truncated_episode_ends_the_torchrl_episode() -> None:
    """At ``episode_limit`` every agent is truncated and the wrapped env is done; its next step is a reset."""
    env = benchmarl_wrapper("arena_3v3", episode_limit=10)
    torch.manual_seed(0)
    td = env.rollout(25, tensordict=env.reset(seed=0), auto_reset=False, break_when_any_done=False)
    done = td["next", "done"].squeeze(-1)
    assert done.nonzero().squeeze(-1).tolist() == [9, 19]
    last = td["next"][9]
    assert last["truncated"].item() and not last["terminated"].item()
    assert last["agent", "truncated"].all() and not last["agent", "mask"].any()  # no agent acts after the end
    assert td["agent", "mask"][10].all()  # the reset brought every agent back


def test_rollout_goes_on_past_an_agent_death() -> None:
    """With ``use_mask`` the episode goes on when one learner dies: it is masked out and done, the others act."""
    env = benchmarl_wrapper("arena_3v3")
    torch.manual_seed(0)
    td = env.rollout(400, tensordict=env.reset(seed=0), auto_reset=False, break_when_any_done=True)
    mask = td["next", "agent", "mask"]
    done = td["next", "done"].squeeze(-1)
    assert done[-1] and not done[:-1].any()
    dying = [t for t in range(len(td) - 1) if not mask[t].all()]
    assert dying, "random learners lose someone before the episode ends (seed 0)"
    t = dying[0]
    dead = ~mask[t]
    assert td["next", "agent", "done"][t].squeeze(-1)[dead].all()
    assert not td["next", "agent", "done"][t].squeeze(-1)[~dead].any()
    assert (td["next", "agent", "reward"][t + 1 :, dead] == 0).all()  # the dead stay out
    assert not mask[t:, dead].any()


def test_episode_statistics_reach_torchrl() -> None:
    """BenchMARL logs win rates from ``("next", group, "info")``: the episode's stats must arrive there."""
    env = benchmarl_wrapper("arena_3v3", episode_limit=10)
    torch.manual_seed(0)
    td = env.rollout(10, tensordict=env.reset(seed=0), auto_reset=False)
    info = td["next", "agent", "info"]
    assert info["episode_length"][-1].tolist() == [10.0] * 3
    assert not info["battle_won"][-1].any()
    assert "invalid_engagements" in info.keys()
