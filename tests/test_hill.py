"""The hill scenario (king of the hill over battle's combat) on hand-placed scenes: holding, contesting, losing,
the hill's row, its engage column, the damage term, the battle AI's goal, and state."""

from __future__ import annotations

import numpy as np
import pytest

import hgap_mj
from nets_helpers import tree_equal
from hgap_mj.env import VecEnv, load_task
from hgap_mj.env.scenarios.hill import REWARD_TERMS

FAR_LEFT, FAR_RIGHT = (-2.5, -1.8, 0.0), (2.5, 1.8, np.pi)  # off the hill, out of each other's weapon range
ON_HILL = (0.0, 0.0, 0.0)


def _scene(poses: list, **rules) -> VecEnv:
    """One hill_3v3 arena with the six troopers at `poses` (learners first), at rest; static opponents."""
    env = VecEnv(load_task("hill_3v3", opponent="static", rules=rules), 1, 1)
    env.reset(0)
    env.reset_to(np.asarray(poses, float)[None])
    return env


def _still(env: VecEnv) -> tuple[np.ndarray, np.ndarray]:
    return np.zeros((1, env.num_agents, 2)), np.zeros((1, env.num_agents), int)


def test_a_learner_alone_on_the_hill_wins_after_hold_steps_and_earns_each_term_as_named():
    env = _scene([ON_HILL, FAR_LEFT, (-2.5, 1.8, 0.0), FAR_RIGHT, (2.5, -1.8, np.pi), (2.5, 0.0, np.pi)],
                 hold_steps=5, hold_reward=0.2, win_reward=3.0)
    rewards = []
    for t in range(5):
        _, reward, terminated, _, info = env.step(*_still(env))
        rewards.append(reward[0, 0])
        assert info["reward/damage"][0] == 0.0 and sum(info[f"reward/{k}"][0] for k in REWARD_TERMS) == \
            pytest.approx(reward[0, 0])
        assert terminated[0, 0] == (t == 4) and info["battle_won"][0] == (t == 4)
    assert rewards == pytest.approx([0.2] * 4 + [3.2])
    assert info["hill_held"][0] == 5


def test_a_contested_hill_is_nobodys_and_an_opponent_alone_on_it_wins_for_its_team():
    contested = _scene([(0.2, 0.0, 0.0), FAR_LEFT, (-2.5, 1.8, 0.0), (-0.2, 0.1, np.pi), FAR_RIGHT, (2.5, 0.0, np.pi)],
                       hold_steps=3, damage_reward=0.0)
    for _ in range(6):
        _, reward, terminated, _, info = contested.step(*_still(contested))
        assert reward[0, 0] == 0.0 and not terminated[0, 0] and info["hill_held"][0] == 0
    lost = _scene([FAR_LEFT, (-2.5, 1.8, 0.0), (-2.5, 0.0, 0.0), ON_HILL, FAR_RIGHT, (2.5, -1.8, np.pi)],
                  hold_steps=3, hold_reward=0.5)
    out = [lost.step(*_still(lost)) for _ in range(3)]
    assert [o[1][0, 0] for o in out] == pytest.approx([-0.5] * 3)
    assert out[2][2][0, 0] and not out[2][4]["battle_won"][0]


def test_the_hill_is_an_entity_row_every_living_learner_knows_and_never_a_target():
    env = _scene([(1.0, 0.0, np.pi / 2), FAR_LEFT, (-2.5, 1.8, 0.0), FAR_RIGHT, (2.5, -1.8, np.pi), (2.5, 0.0, np.pi)])
    obs = env.observe()
    hill = env.num_entities - 1
    names = env.feature_names()["entities"]
    assert obs["entity_mask"][0, :, hill].all() and not obs["engage_mask"][0, :, hill + 1].any()
    row = dict(zip(names, obs["entities"][0, 0, hill].tolist()))
    sight = float(env.stats.sight[0, 0])
    # facing +y from (1, 0): the centre lies 1 m to the left, body y +1
    np.testing.assert_allclose([row["rel_x"], row["rel_y"]], [0.0, 1.0 / sight], atol=1e-3)
    assert row["team_landmark"] == 1.0
    engage = np.zeros((1, 3), int)
    engage[0, 0] = hill + 1
    info = env.step(np.zeros((1, 3, 2)), engage)[4]
    assert info["invalid_engagements"][0].tolist() == [1, 0, 0] and not info["engaged"][0].any()


def test_the_damage_term_is_damage_over_the_enemies_total_health():
    """Learner 0 shoots the opponent in front of it once: damage_reward x damage / (3 x 100)."""
    env = _scene([(-0.5, 1.5, 0.0), FAR_LEFT, (-2.5, 1.8, 0.0), (0.5, 1.5, np.pi), FAR_RIGHT, (2.5, -1.8, np.pi)],
                 damage_reward=6.0)
    obs = env.observe()
    target = 2  # entity rows: 2 allies, then the enemies; the first enemy is robot 3
    assert obs["engage_mask"][0, 0, target + 1]
    engage = np.zeros((1, 3), int)
    engage[0, 0] = target + 1
    health = env.health[0, 3]
    _, reward, _, _, info = env.step(np.zeros((1, 3, 2)), engage)
    dealt = health - env.health[0, 3]
    assert dealt > 0 and reward[0, 0] == pytest.approx(6.0 * dealt / env.stats.max_health[0, 3:].sum())


def test_the_battle_ai_heads_for_the_hill_and_a_scripted_team_takes_it():
    """With no enemy known both sides rally on the hill; scripted learners against static opponents far from it
    win some episodes by holding it (not only by wiping the opponents out)."""
    env = hgap_mj.make_vec_env("hill_3v3", 8, seed=2, opponent="static")
    env.reset(2)
    np.testing.assert_array_equal(env.scenario.rally_point(0), 0.0)
    wins, held = 0, []
    for _ in range(300):
        info = env.step(*env.team_actions(0, "scripted"))[4]
        done = info["episode_done"]
        wins += int(info["battle_won"][done].sum())
        held += info["hill_held"][done].tolist()
    assert wins >= 4 and max(held) >= env.task.rules.hold_steps


def test_a_saved_state_continues_bit_identically():
    env = hgap_mj.make_vec_env("hill_3v3", 3, seed=5)
    env.reset(5)
    for _ in range(90):
        env.step(*env.team_actions(0, "scripted"))
    state = env.get_state()
    assert state["scenario/held"].any()  # some arena has held the hill: the saved counts matter
    other = hgap_mj.make_vec_env("hill_3v3", 3, seed=0)
    other.reset(0)
    other.set_state(state)
    runs = [[e.step(*e.team_actions(0, "scripted"))[1:] for _ in range(30)] for e in (env, other)]
    assert tree_equal(runs[0], runs[1])
