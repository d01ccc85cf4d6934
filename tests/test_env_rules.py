"""Game rules on hand-placed scenes: sensing edges, engagement, episode ends, auto-reset, the PettingZoo
adapter and the scripted controller. Each test pins one rule with exact outcomes (issue 15)."""

from __future__ import annotations

import math

import numpy as np
import pytest

import hgap_mj
from nets_helpers import tree_equal
from hgap_mj.env import ArenaParallelEnv, VecEnv, load_task
from hgap_mj.sim import UNIT_NAMES, get_unit
from hgap_mj.sim.builder import SPAWN_CLEARANCE, WHEEL_RADIUS

FAR = (-3.5, -2.5, 0.0)  # a pose beyond everyone's sight in the scenes below
STILL = {"move": np.zeros(2), "engage": 0}


Units = tuple[str, ...]


def _scene(learners: Units, opponents: Units, poses: list, num_envs: int = 1, **overrides) -> VecEnv:
    """`num_envs` arena_5v5-sized arenas with these units at `poses` (R, 3), at rest, full health; static opponents."""
    task = load_task("arena_5v5", learner_units=learners, opponent_units=opponents,
                     **{"opponent": "static", **overrides})
    env = VecEnv(task, num_envs, 1)
    env.reset(0)
    env.reset_to(np.repeat(np.asarray(poses, float)[None], num_envs, axis=0))
    return env


def _set_health(env: VecEnv, health: dict[int, float]) -> None:
    """Set robots' health in every arena (0 makes a wreck) and re-observe, as if it had happened in play."""
    for robot, hp in health.items():
        env.health[:, robot] = hp
    env.world.disable(env.health <= 0)
    env.observe()


def _col(env: VecEnv, name: str) -> int:
    return env.feature_names()["entities"].index(name)


def _one_hot(unit: str) -> list[float]:
    return [float(u == unit) for u in UNIT_NAMES]


# ---------------------------------------------------------------- sensing
def test_sensing_includes_a_robot_at_exactly_the_sight_radius():
    """Observer at (-1.5, -1.5) facing +x; enemy A exactly 3 m ahead, enemy B 3 m + 1 µm to its left."""
    env = _scene(("trooper",), ("trooper", "trooper"),
                 [(-1.5, -1.5, 0.0), (1.5, -1.5, math.pi), (-1.5, 1.5 + 1e-6, 0.0)])
    obs = env.observe()
    assert get_unit("trooper").sight_radius == 3.0
    assert obs["entity_mask"][0, 0].tolist() == [True, False]
    assert obs["entities"][0, 0, 0, _col(env, "dist")] == 1.0  # distances are in sight radii


def test_sensing_includes_a_robot_at_exactly_the_fov_edge():
    """Observer at the origin facing +x (180° FOV); A exactly abeam on its left, B 1 mm behind abeam on its right."""
    env = _scene(("trooper",), ("trooper", "trooper"), [(0.0, 0.0, 0.0), (0.0, 1.0, 0.0), (-0.001, -1.0, 0.0)])
    assert env.observe()["entity_mask"][0, 0].tolist() == [True, False]


def test_an_observer_facing_minus_x_senses_robots_ahead_on_both_sides():
    """Observer at the origin heading 180°; A and B 1.1 m ahead of it, 0.5 m to either side: the bearings wrap
    across ±180°."""
    env = _scene(("trooper",), ("trooper", "trooper"), [(0.0, 0.0, math.pi), (-1.0, -0.5, 0.0), (-1.0, 0.5, 0.0)])
    assert env.observe()["entity_mask"][0, 0].tolist() == [True, True]


def test_a_dead_robot_senses_nothing_and_is_seen_as_a_wreck():
    """Learner 0 is killed with an ally behind it and an enemy in front, both of which it saw alive."""
    env = _scene(("trooper", "trooper"), ("trooper",), [(0.0, 0.0, 0.0), (-1.0, 0.5, 0.0), (1.5, 0.0, math.pi)])
    assert env.observe()["entity_mask"][0, 0].tolist() == [False, True]  # the ally behind it is outside its FOV
    _set_health(env, {0: 0.0})
    obs = env.observe()
    assert obs["alive"][0].tolist() == [False, True]
    assert not obs["entity_mask"][0, 0].any()
    assert not obs["entities"][0, 0].any()
    assert not obs["own"][0, 0].any()
    assert obs["engage_mask"][0, 0].tolist() == [True, False, False]
    # the ally still senses it, flagged dead at zero health
    assert obs["entity_mask"][0, 1, 0]
    assert obs["entities"][0, 1, 0, _col(env, "alive")] == 0.0 and obs["entities"][0, 1, 0, _col(env, "health")] == 0.0


def test_a_sensed_robots_row_carries_its_team_health_cooldown_unit_and_motion():
    """A trooper and a faster scout ally beside it drive forward for 0.5 s; then the scout is at half health with
    half its cooldown left. The trooper senses the scout and an enemy tank ahead facing it."""
    env = _scene(("trooper", "scout"), ("tank",), [(0.0, 0.0, 0.0), (0.5, 0.8, 0.0), (2.0, -0.5, math.pi)])
    for _ in range(10):
        env.step(np.ones((1, 2, 2)), np.zeros((1, 2), int))
    env.health[0, 1], env.scenario.cooldown_left[0, 1] = 30.0, 0.25
    obs = env.observe()
    names = env.feature_names()["entities"]
    ally, enemy = (dict(zip(names, row.tolist())) for row in obs["entities"][0, 0])
    assert obs["entity_mask"][0, 0].tolist() == [True, True]
    keys = ("team_ally", "team_enemy", "team_landmark", "health", "cooldown", "alive")
    assert [ally[k] for k in keys] == [1, 0, 0, 0.5, 0.5, 1] and [enemy[k] for k in keys] == [0, 1, 0, 1, 0, 1]
    assert [ally[f"unit_{u}"] for u in UNIT_NAMES] == _one_hot("scout")
    assert [enemy[f"unit_{u}"] for u in UNIT_NAMES] == _one_hot("tank")
    pose, vel = env.robot_poses()[0], env.world.robot_velocities()[0]
    c, s = math.cos(pose[0, 2]), math.sin(pose[0, 2])
    for row, j in ((ally, 1), (enemy, 2)):  # body-frame offsets in sight radii, and velocities relative to the trooper
        d, dv = pose[j, :2] - pose[0, :2], vel[j, :2] - vel[0, :2]
        expected = [(c * d[0] + s * d[1]) / 3, (-s * d[0] + c * d[1]) / 3, math.hypot(*d) / 3,
                    c * dv[0] + s * dv[1], -s * dv[0] + c * dv[1]]
        got = [row[k] for k in ("rel_x", "rel_y", "dist", "rel_vx", "rel_vy")]
        np.testing.assert_allclose(got, expected, atol=1e-6)
    assert ally["rel_vx"] > 0.2 and enemy["rel_vx"] < -0.4  # the scout pulls ahead; the tank stands still
    assert enemy["rel_cos_heading"] == pytest.approx(-1.0, abs=1e-3)  # it faces the trooper


def test_own_features_describe_the_agent_itself():
    """A scout at (1, -1) heading 90° drives a left-hand curve for 0.5 s; then it is at half health with half its
    cooldown left."""
    env = _scene(("scout",), ("trooper",), [(1.0, -1.0, math.pi / 2), FAR])
    for _ in range(10):
        env.step(np.array([[[0.6, 1.0]]]), np.zeros((1, 1), int))
    env.health[0, 0], env.scenario.cooldown_left[0, 0] = 30.0, 0.25
    own = dict(zip(env.feature_names()["own"], env.observe()["own"][0, 0].tolist()))
    (x, y, yaw), (vx, vy, yaw_rate) = env.robot_poses()[0, 0], env.world.robot_velocities()[0, 0]
    c, s = math.cos(yaw), math.sin(yaw)
    expected = {"health": 0.5, "cooldown": 0.5, "vx": c * vx + s * vy, "vy": -s * vx + c * vy,
                "yaw_rate": yaw_rate / 6.0, "sin_yaw": s, "cos_yaw": c, "x": x / 4.0, "y": y / 3.0,
                "weapon_range": 1.6 / 3.0, "sight_radius": 4.5 / 5.0}
    np.testing.assert_allclose([own[k] for k in expected], list(expected.values()), atol=1e-6)
    assert [own[f"unit_{u}"] for u in UNIT_NAMES] == _one_hot("scout")
    assert own["vx"] > 0.4 and own["yaw_rate"] > 0.1  # driving forward in its own frame, turning left


def test_state_holds_the_true_rows_of_unsensed_robots():
    """The observer faces +x with an enemy behind it (outside its FOV): its observation masks that row; the
    critic's state carries it unmasked, with the same own features."""
    env = _scene(("trooper",), ("trooper",), [(0.0, 0.0, 0.0), (-1.0, 0.0, 0.0)])
    obs, state = env.observe(), env.state()
    assert not obs["entity_mask"][0, 0, 0] and not obs["entities"][0, 0, 0].any()
    row = dict(zip(env.feature_names()["entities"], state["entities"][0, 0, 0].tolist()))
    got = (row["rel_x"], row["rel_y"], row["dist"], row["team_enemy"], row["alive"])
    assert got == pytest.approx((-1 / 3, 0, 1 / 3, 1, 1), abs=1e-6)
    assert state["entities"].dtype == np.float32
    assert state["entity_mask"].shape == (1, 1, 1) and state["entity_mask"].all()
    np.testing.assert_array_equal(state["own"], obs["own"])
    np.testing.assert_array_equal(state["flat"][0, 0], np.concatenate([obs["own"][0, 0], state["entities"][0, 0, 0]]))


def test_lidar_rays_turn_counterclockwise_from_the_heading_in_every_arena():
    """Two arenas, lidar with 4 rays and a 5 m range; the robot stands 1 m left of the centre line of the
    8 x 6 m arena facing +x: walls 4 m ahead, 2 m to its left, 4 m behind, 4 m to its right."""
    env = _scene(("trooper",), ("trooper",), [(0.0, 1.0, 0.0), (-3.0, -2.0, 0.0)], num_envs=2,
                 lidar_rays=4, lidar_range=5.0)
    np.testing.assert_allclose(env.observe()["own"][:, 0, -4:] * 5.0, [[4.0, 2.0, 4.0, 4.0]] * 2, atol=0.02)


def test_lidar_reads_one_beyond_its_range():
    """Lidar with a 2 m range at the centre of the 8 x 6 m arena: every wall is farther away."""
    env = _scene(("trooper",), ("trooper",), [(0.0, 0.0, 0.0), (-3.0, 2.0, 0.0)], lidar_rays=4, lidar_range=2.0)
    assert env.observe()["own"][0, 0, -4:].tolist() == [1.0, 1.0, 1.0, 1.0]


# ------------------------------------------------------------- engagement
def test_medic_targets_damaged_allies_and_never_damaged_enemies():
    """Medic at the origin; a damaged ally and a damaged enemy both in range, arc and sight."""
    env = _scene(("medic", "trooper"), ("trooper", "trooper"),
                 [(0.0, 0.0, 0.0), (1.0, 0.3, 0.0), (1.0, -0.3, math.pi), FAR])
    _set_health(env, {1: 50.0, 2: 50.0})
    assert env.observe()["engage_mask"][0, 0].tolist() == [True, True, False, False]
    *_, info = env.step(np.zeros((1, 2, 2)), np.array([[2, 0]]))  # try to "heal" the enemy: ignored
    assert info["invalid_engagements"][0].tolist() == [1, 0] and env.health[0].tolist() == [90.0, 50.0, 50.0, 100.0]
    assert info["invalid_engagements"].dtype == np.int64


def test_writing_into_a_returned_engage_mask_leaves_the_rules_alone():
    """The medic's heal of its damaged ally stays valid after the caller zeroes the observation's engage mask."""
    env = _scene(("medic", "trooper"), ("trooper", "trooper"),
                 [(0.0, 0.0, 0.0), (1.0, 0.3, 0.0), (1.0, -0.3, math.pi), FAR])
    _set_health(env, {1: 50.0})
    env.observe()["engage_mask"][...] = False
    *_, info = env.step(np.zeros((1, 2, 2)), np.array([[1, 0]]))
    assert info["invalid_engagements"][0].tolist() == [0, 0] and env.health[0, 1] == 70.0  # a heal of 20

def test_attacker_targets_enemies_and_never_allies():
    """Trooper at the origin; a damaged ally and an enemy both in range, arc and sight."""
    env = _scene(("trooper", "trooper"), ("trooper", "trooper"),
                 [(0.0, 0.0, 0.0), (1.0, 0.3, 0.0), (1.0, -0.3, math.pi), FAR])
    _set_health(env, {1: 50.0})
    assert env.observe()["engage_mask"][0, 0].tolist() == [True, False, True, False]


def test_a_heal_never_raises_health_above_the_maximum():
    """Medic heals an ally missing 5 of its 100 health points with a 20-point heal."""
    env = _scene(("medic", "trooper"), ("trooper",), [(0.0, 0.0, 0.0), (1.0, 0.0, 0.0), FAR])
    _set_health(env, {1: 95.0})
    env.step(np.zeros((1, 2, 2)), np.array([[1, 0]]))
    assert env.health[0, 1] == 100.0


@pytest.mark.parametrize("shooter, target, engageable", [("sniper", "trooper", True), ("trooper", "sniper", False)])
def test_the_shooters_weapon_range_gates_an_engagement(shooter, target, engageable):
    """Shooter at the origin, target 2.5 m ahead: inside a sniper's 3.5 m range, beyond a trooper's 2 m."""
    env = _scene((shooter,), (target, "trooper"), [(0.0, 0.0, 0.0), (2.5, 0.0, math.pi), FAR])
    obs = env.observe()
    assert obs["entity_mask"][0, 0, 0]  # sensed either way
    assert obs["engage_mask"][0, 0].tolist() == [True, engageable, False]


def test_engagement_includes_a_target_at_exactly_the_weapon_range():
    """Trooper at the origin heading +y (90°), enemy exactly 2 m ahead of it (its weapon range)."""
    env = _scene(("trooper",), ("trooper", "trooper"), [(0.0, 0.0, math.pi / 2), (0.0, 2.0, 0.0), FAR])
    assert env.observe()["engage_mask"][0, 0].tolist() == [True, True, False]


def test_engagement_includes_a_target_at_exactly_the_firing_arc_edge():
    """Scout (90° arc) at the origin; enemy A exactly 45° to its left, enemy B just beyond 45° to its right."""
    env = _scene(("scout",), ("trooper", "trooper"), [(0.0, 0.0, 0.0), (1.0, 1.0, 0.0), (1.0, -1.001, 0.0)])
    obs = env.observe()
    assert obs["entity_mask"][0, 0].tolist() == [True, True]
    assert obs["engage_mask"][0, 0].tolist() == [True, True, False]


def test_a_shot_deals_the_shooters_damage_once_per_cooldown():
    """Sniper (45 damage, 2 s cooldown) fires at a trooper 2.5 m ahead every step it is allowed for 3 s."""
    env = _scene(("sniper",), ("trooper", "trooper"), [(0.0, 0.0, 0.0), (2.5, 0.0, math.pi), FAR])
    sniper, steps = get_unit("sniper"), round(3.0 / env.task.physics.control_dt)
    fired = []
    for _ in range(steps):
        *_, info = env.step(np.zeros((1, 1, 2)), np.array([[1]]))
        fired.append(bool(info["engaged"][0, 0]))
    assert sum(fired) == 2 and fired[0]  # at t = 0 and once the 2 s cooldown has run out
    assert env.health[0, 1] == 100.0 - 2 * sniper.damage


# ------------------------------------------------------------ episode end
def test_episode_limit_without_a_result_truncates_not_terminates():
    """Two robots far apart stand still for episode_limit = 3 steps."""
    env = _scene(("trooper",), ("trooper",), [(-2.0, 0.0, 0.0), (2.0, 0.0, math.pi)], episode_limit=3)
    ends = []
    for _ in range(3):
        _, _, term, trunc, info = env.step(np.zeros((1, 1, 2)), np.zeros((1, 1), int))
        ends.append((bool(term[0, 0]), bool(trunc[0, 0]), bool(info["episode_done"][0]), bool(info["battle_won"][0])))
    assert ends == [(False, False, False, False)] * 2 + [(False, True, True, False)]
    assert info["episode_length"][0] == 3 and info["episode_length"].dtype == np.int64


def test_killing_the_last_enemy_terminates_with_a_win_even_at_the_limit():
    """episode_limit = 1; the learner's shot kills the only enemy (20 health left) on that step."""
    env = _scene(("trooper",), ("trooper",), [(0.0, 0.0, 0.0), (1.5, 0.0, math.pi)], episode_limit=1)
    _set_health(env, {1: 20.0})
    _, reward, term, trunc, info = env.step(np.zeros((1, 1, 2)), np.array([[1]]))
    assert (term[0, 0], trunc[0, 0], info["battle_won"][0], info["dead_enemies"][0]) == (True, False, True, 1)
    assert info["engage_target"][0].tolist() == [1, -1]  # robot 0 shot robot 1
    # damage 20 + kill bonus 10 + win bonus 200, out of 100 + 10 + 200 for a perfect episode
    assert reward[0, 0] == pytest.approx(230 / 310 * env.task.rules.reward_scale, rel=1e-6)


def test_losing_the_last_learner_terminates_with_a_loss():
    """A hard scripted enemy 1.5 m ahead of the only learner (10 health left) shoots it on the first step."""
    env = _scene(("trooper",), ("trooper",), [(0.0, 0.0, 0.0), (1.5, 0.0, math.pi)],
                 opponent="scripted", opponent_difficulty="hard")
    _set_health(env, {0: 10.0})
    _, reward, term, trunc, info = env.step(np.zeros((1, 1, 2)), np.zeros((1, 1), int))
    assert (term[0, 0], trunc[0, 0], info["battle_won"][0], info["dead_allies"][0]) == (True, False, False, 1)
    assert reward[0, 0] == 0.0 and info["engage_target"][0].tolist() == [-1, 0]  # the enemy shot robot 0
    assert info["final_alive"][0].tolist() == [False, True] and info["final_health"][0].tolist() == [0.0, 100.0]


def test_a_simultaneous_last_kill_is_a_draw_not_a_win():
    """The only learner and the only (hard scripted) enemy, 10 health each, shoot each other on the same step."""
    env = _scene(("trooper",), ("trooper",), [(0.0, 0.0, 0.0), (1.5, 0.0, math.pi)],
                 opponent="scripted", opponent_difficulty="hard")
    _set_health(env, {0: 10.0, 1: 10.0})
    _, reward, term, trunc, info = env.step(np.zeros((1, 1, 2)), np.array([[1]]))
    assert (term[0, 0], trunc[0, 0], info["battle_won"][0]) == (True, False, False)
    assert (info["dead_allies"][0], info["dead_enemies"][0]) == (1, 1)
    assert reward[0, 0] == pytest.approx((10 + 10) / 310 * env.task.rules.reward_scale, rel=1e-6)  # no win bonus


def test_a_robot_with_one_health_point_left_is_alive():
    """A 20-damage shot hits an enemy with 21 health."""
    env = _scene(("trooper",), ("trooper",), [(0.0, 0.0, 0.0), (1.5, 0.0, math.pi)])
    _set_health(env, {1: 21.0})
    _, _, term, _, _ = env.step(np.zeros((1, 1, 2)), np.array([[1]]))
    assert env.health[0, 1] == 1.0 and env.alive[0].tolist() == [True, True] and not term[0, 0]


def test_rewards_and_episode_ends_are_per_arena():
    """Two arenas of one scene, two enemies each (one at 20 health): the learner in arena 1 kills it, the one in
    arena 0 holds fire. Only arena 1 is rewarded and has a wreck, and neither episode ends."""
    env = _scene(("trooper",), ("trooper", "trooper"), [(0.0, 0.0, 0.0), (1.5, 0.5, math.pi), (1.5, -0.5, math.pi)],
                 num_envs=2)
    _set_health(env, {2: 20.0})
    _, reward, term, trunc, info = env.step(np.zeros((2, 1, 2)), np.array([[0], [2]]))
    # damage 20 + kill bonus 10, out of 2 x 100 + 2 x 10 + 200 for a perfect episode
    assert reward.dtype == np.float32 and reward[:, 0] == pytest.approx([0.0, 30 / 420 * 20.0], rel=1e-6)
    assert info["engage_target"].tolist() == [[-1, -1, -1], [2, -1, -1]]
    assert info["dead_enemies"].tolist() == [0, 1] and info["dead_allies"].tolist() == [0, 0]
    assert env.world.disabled.tolist() == [[False, False, False], [False, False, True]]
    assert not term.any() and not trunc.any() and not info["episode_done"].any()


def test_a_perfect_episode_returns_exactly_the_reward_scale():
    """A trooper shoots the only enemy (100 health, 20 per shot) from 1.5 m whenever allowed until it dies,
    unhurt: no reward on the steps without damage, and the return is exactly reward_scale."""
    env = _scene(("trooper",), ("trooper",), [(0.0, 0.0, 0.0), (1.5, 0.0, math.pi)])
    obs, total, shots = env.observe(), 0.0, 0
    for _ in range(100):
        fire = int(obs["engage_mask"][0, 0, 1])
        obs, reward, term, _, info = env.step(np.zeros((1, 1, 2)), np.array([[fire]]))
        assert fire or reward[0, 0] == 0.0
        total, shots = total + float(reward[0, 0]), shots + fire
        if term[0, 0]:
            break
    assert info["battle_won"][0] and shots == 5
    assert total == pytest.approx(env.task.rules.reward_scale, rel=1e-5)
    assert info["episode_return"][0] == pytest.approx(total, rel=1e-6)


def test_a_physics_fault_truncates_the_arena_with_no_reward():
    """The learner's shot would earn a reward on the step its arena blows up."""
    env = _scene(("trooper",), ("trooper",), [(0.0, 0.0, 0.0), (1.5, 0.0, math.pi)])
    env.world.batch.bind("qvel")[0, 0] = np.nan
    _, reward, term, trunc, info = env.step(np.zeros((1, 1, 2)), np.array([[1]]))
    assert info["physics_faults"][0] and (term[0, 0], trunc[0, 0]) == (False, True)
    assert reward[0, 0] == 0.0 and info["episode_return"][0] == 0.0


def test_integral_float_engagements_are_accepted_and_fractional_ones_raise():
    """Policies may hand over engagements as floats: 1.0 means entity row 0; 0.5 is an error."""
    env = _scene(("trooper",), ("trooper",), [(0.0, 0.0, 0.0), (1.5, 0.0, math.pi)])
    *_, info = env.step(np.zeros((1, 1, 2)), np.array([[1.0]]))
    assert info["engaged"][0, 0] and env.health[0, 1] == 80.0
    with pytest.raises(ValueError, match="integers"):
        env.step(np.zeros((1, 1, 2)), np.array([[0.5]]))


def test_auto_reset_returns_the_new_episodes_observation():
    """episode_limit = 1 from a hand-placed scene away from every spawn: the step returns the new episode's
    observation, and info["final_obs"] holds the hand-placed scene's."""
    env = _scene(("trooper",), ("trooper",), [(-3.0, -2.0, 0.5), (3.0, 2.0, math.pi)], episode_limit=1)
    obs, _, _, trunc, info = env.step(np.zeros((1, 1, 2)), np.zeros((1, 1), int))
    assert trunc[0, 0] and env.steps[0] == 0
    own = env.feature_names()["own"]
    xy = [own.index("x"), own.index("y")]
    np.testing.assert_allclose(info["final_obs"]["own"][0, 0, xy], [-3.0 / 4.0, -2.0 / 3.0], atol=1e-6)
    np.testing.assert_allclose(info["final_poses"][0, :, :2], [[-3.0, -2.0], [3.0, 2.0]], atol=1e-6)
    fresh = env.observe()
    for key in obs:
        np.testing.assert_array_equal(obs[key], fresh[key])
    np.testing.assert_allclose(obs["own"][0, 0, xy] * [4.0, 3.0], env.robot_poses()[0, 0, :2], atol=1e-6)
    assert np.abs(obs["own"][0, 0, xy] - info["final_obs"]["own"][0, 0, xy]).min() > 0.1


def test_set_state_of_an_incomplete_state_raises():
    env = _scene(("trooper",), ("trooper",), [(0.0, 0.0, 0.0), FAR])
    state = env.get_state()
    del state["rng"]
    with pytest.raises(ValueError, match=r"env state lacks \['rng'\]"):
        env.set_state(state)



def test_set_state_names_the_key_and_both_shapes_of_a_state_that_does_not_fit():
    env = _scene(("trooper",), ("trooper",), [(0.0, 0.0, 0.0), FAR])
    state = env.get_state()
    state["scenario/health"] = np.zeros((1, 3))
    with pytest.raises(ValueError, match=r"env state 'scenario/health': expected shape \(1, 2\) \(this env\), "
                                         r"got \(1, 3\)"):
        env.set_state(state)


def test_a_state_saved_before_the_scenario_owned_its_arrays_continues_the_same_episode():
    """Checkpoints of earlier versions keep health, cooldowns, credited damage, rally points and held moves at the
    top level (and a never-read held engagement): they load into the battle scenario and step as the new state."""
    env = hgap_mj.make_vec_env("arena_3v3", 2, seed=1)
    env.reset(1)
    for _ in range(60):
        env.step(*env.team_actions(0, "scripted"))
    state = env.get_state()
    old = {k: v for k, v in state.items() if not k.startswith("scenario/")}
    old.update({"health": state["scenario/health"], "cooldown_left": state["scenario/cooldown_left"],
                "_credited": state["scenario/credited"], "_rally": state["scenario/rally"],
                "held_move": state["scenario/held_move"], "held_engage": np.zeros((2, 3), dtype=np.int64)})
    steps = []
    for s in (state, old):
        other = hgap_mj.make_vec_env("arena_3v3", 2, seed=9)
        other.reset(9)
        other.set_state(s)
        steps.append([other.step(*other.team_actions(0, "scripted"))[:2] for _ in range(10)])
    assert tree_equal(steps[0], steps[1])
    assert (env.scenario.health < env.stats.max_health).any()  # the compared episodes carry damage

# ------------------------------------------------------------------ wrecks
def test_a_wreck_does_not_move_under_full_wheel_commands():
    """Two learners side by side get full forward commands for 1 s; learner 0 is a wreck."""
    env = _scene(("trooper", "trooper"), ("trooper",), [(0.0, 0.0, 0.0), (0.0, 1.0, 0.0), FAR])
    _set_health(env, {0: 0.0})
    start = env.robot_poses()[0].copy()
    for _ in range(round(1.0 / env.task.physics.control_dt)):
        env.step(np.ones((1, 2, 2)), np.zeros((1, 2), int))
    moved = env.robot_poses()[0] - start
    np.testing.assert_allclose(moved[0], 0.0, atol=1e-9)
    assert moved[1, 0] > 0.4  # the living one drove off at about its 0.5 m/s top speed


def test_robot_readouts_of_height_and_uprightness():
    """Right after a reset robots rest at spawn height, upright (also when yawed); rolled or pitched 90° they
    read 0 up."""
    env = _scene(("trooper", "trooper"), ("trooper", "trooper"),
                 [(0.0, 0.0, 0.0), (1.0, 1.0, math.pi / 2), (-1.0, 1.0, 0.0), (1.0, -1.0, 0.0)])
    np.testing.assert_allclose(env.world.robot_heights()[0], WHEEL_RADIUS + SPAWN_CLEARANCE, atol=1e-12)
    np.testing.assert_allclose(env.world.robot_up()[0], 1.0, atol=1e-12)
    qpos, half = env.world.batch.bind("qpos"), math.sqrt(0.5)
    quat = env.world.arena.qpos_adr[2:, None] + np.arange(3, 7)  # robots 2 and 3: (w, x, y, z)
    qpos[0, quat[0]] = [half, half, 0.0, 0.0]  # rolled
    qpos[0, quat[1]] = [half, 0.0, half, 0.0]  # pitched
    np.testing.assert_allclose(env.world.robot_up()[0], [1.0, 1.0, 0.0, 0.0], atol=1e-12)


@pytest.mark.parametrize("ids", [[1], [-1]])
def test_resetting_an_arena_that_does_not_exist_raises(ids):
    env = _scene(("trooper",), ("trooper",), [(0.0, 0.0, 0.0), FAR])
    with pytest.raises(ValueError, match=r"arena ids must be in \[0, 1\)"):
        env.world.reset(np.array(ids))


def test_the_control_step_follows_the_tasks_substeps():
    """One robot drives forward for 1 s of control steps at 5 (default) and at 10 physics substeps per step."""
    def distance(substeps: int) -> float:
        env = _scene(("trooper",), ("trooper",), [(-3.0, 0.0, 0.0), FAR], substeps=substeps)
        for _ in range(20):
            env.step(np.ones((1, 1, 2)), np.zeros((1, 1), int))
        return float(env.robot_poses()[0, 0, 0] + 3.0)
    assert 1.8 < distance(10) / distance(5) < 2.2


def test_the_constructor_seed_fixes_spawns_until_reset_reseeds():
    """VecEnv(seed=s).reset() with no seed draws the same spawns for the same s and other spawns for another s."""
    task = load_task("arena_5v5")
    a, b, c = VecEnv(task, 1, 1, seed=7), VecEnv(task, 1, 1, seed=7), VecEnv(task, 1, 1, seed=8)
    for env in (a, b, c):
        env.reset()
    np.testing.assert_array_equal(a.robot_poses(), b.robot_poses())
    assert not np.array_equal(a.robot_poses(), c.robot_poses())


@pytest.mark.parametrize("probs, expected", [((1.0, 0.0), {"scout"}), ((), {"scout", "tank"})])
def test_unit_mixes_are_drawn_from_the_pool_with_its_probabilities(probs, expected):
    """arena_5v5 with a scout/tank pool in 8 arenas: all scouts when the tank has probability 0; both without probs."""
    env = hgap_mj.make_vec_env("arena_5v5", 8, nthread=1, seed=0, unit_pool=("scout", "tank"), unit_probs=probs)
    env.reset(0)
    assert {UNIT_NAMES[u] for u in env.units.ravel()} == expected


# ----------------------------------------------------- PettingZoo adapter
def _parallel_scene(learners: Units, opponents: Units, poses: list, **overrides) -> ArenaParallelEnv:
    """`_scene` behind the PettingZoo adapter, reset so that every agent is live."""
    env = hgap_mj.make_env("arena_5v5", learner_units=learners, opponent_units=opponents,
                           **{"opponent": "static", **overrides})
    env.reset(seed=0)
    env.vec.reset_to(np.asarray(poses, float)[None])
    return env


def test_parallel_env_terminates_an_agent_on_the_step_it_dies():
    """A hard scripted enemy shoots agent_0 (10 health left); agent_1 is far away and lives on."""
    env = _parallel_scene(("trooper", "trooper"), ("trooper",),
                          [(0.0, 0.0, 0.0), (-3.0, 2.0, 0.0), (1.5, 0.0, math.pi)],
                          opponent="scripted", opponent_difficulty="hard")
    assert env.state().shape == env.state_space.shape and env.state_space.contains(env.state())  # both agents' states
    _set_health(env.vec, {0: 10.0})
    obs, rewards, term, trunc, infos = env.step({"agent_0": STILL, "agent_1": STILL})
    assert term == {"agent_0": True, "agent_1": False} and trunc == {"agent_0": False, "agent_1": False}
    assert env.agents == ["agent_1"] and rewards == {"agent_0": 0.0, "agent_1": 0.0}
    assert not obs["agent_0"]["own"].any() and not obs["agent_0"]["entity_mask"].any()  # its last observation
    info = infos["agent_1"]  # the episode goes on: its running figures
    assert info["battle_won"] is False and info["dead_allies"] == 1 and info["episode_length"] == 1
    with pytest.raises(ValueError, match=r"missing \['agent_1'\], unknown \['agent_7'\]"):
        env.step({"agent_0": STILL, "agent_7": STILL})
    with pytest.raises(ValueError, match="move of agent_0"):  # a done agent's action is still checked
        env.step({"agent_0": {"move": np.array([2.0, 0.0]), "engage": 0}, "agent_1": STILL})
    before = env.vec.world.robot_poses().copy()
    obs, *_ = env.step({"agent_0": {"move": np.ones(2), "engage": 0}, "agent_1": STILL})  # ... and ignored
    assert list(obs) == ["agent_1"]
    assert np.allclose(env.vec.world.robot_poses()[0, 0], before[0, 0], atol=1e-3)  # the wreck did not drive


def test_parallel_env_terminates_every_agent_when_the_battle_is_won():
    """agent_0 kills the only enemy (20 health left); agent_1, alive, is terminated with it."""
    env = _parallel_scene(("trooper", "trooper"), ("trooper",),
                          [(0.0, 0.0, 0.0), (0.0, -1.0, 0.0), (1.5, 0.0, math.pi)])
    _set_health(env.vec, {2: 20.0})
    obs, rewards, term, trunc, infos = env.step({"agent_0": {"move": np.zeros(2), "engage": 2}, "agent_1": STILL})
    assert term == {"agent_0": True, "agent_1": True} and trunc == {"agent_0": False, "agent_1": False}
    assert env.agents == []
    info = infos["agent_1"]
    assert (info["battle_won"], info["dead_enemies"], info["dead_allies"]) == (True, 1, 0)
    assert rewards["agent_0"] == rewards["agent_1"] == pytest.approx(230 / 310 * 20.0, rel=1e-6)
    # the final observation: agent_0 still senses the enemy, now a wreck (a new episode would show it alive)
    assert obs["agent_0"]["entity_mask"][1] == 1 and obs["agent_0"]["entities"][1, _col(env.vec, "alive")] == 0.0


def test_parallel_env_truncates_at_the_limit_with_the_final_observation():
    """episode_limit = 2 from a hand-placed scene away from the spawns; both robots stand still."""
    env = _parallel_scene(("trooper",), ("trooper",), [(-3.0, 2.0, 0.0), (3.0, -2.0, math.pi)], episode_limit=2)
    np.testing.assert_allclose(env.robot_poses(), [[-3.0, 2.0, 0.0], [3.0, -2.0, math.pi]], atol=1e-9)
    obs, _, term, trunc, infos = env.step({"agent_0": {"move": np.zeros(2), "engage": 1}})  # forbidden: out of range
    assert (term, trunc, env.agents) == ({"agent_0": False}, {"agent_0": False}, ["agent_0"])
    assert infos["agent_0"]["invalid_engagements"] == 1
    assert obs["agent_0"]["entity_mask"].dtype == obs["agent_0"]["engage_mask"].dtype == np.int8
    obs, _, term, trunc, infos = env.step({"agent_0": STILL})
    assert (term, trunc, env.agents) == ({"agent_0": False}, {"agent_0": True}, [])
    assert infos["agent_0"]["episode_length"] == 2 and infos["agent_0"]["battle_won"] is False
    own = env.feature_names()["own"]
    xy = obs["agent_0"]["own"][[own.index("x"), own.index("y")]]
    np.testing.assert_allclose(xy, [-3.0 / 4.0, 2.0 / 3.0], atol=1e-6)  # the hand-placed scene, not a new spawn


def test_parallel_env_spaces_declare_what_it_returns():
    """Dtypes, bounds and sizes of the declared spaces match the observations, actions and state of arena_5v5."""
    env = hgap_mj.make_env("arena_5v5")
    assert env.agents == []  # until reset
    obs, _ = env.reset(seed=0)
    obs_space, act_space, M = env.observation_space("agent_0"), env.action_space("agent_0"), env.vec.num_entities
    assert obs_space.contains(obs["agent_0"])
    for key, value in obs["agent_0"].items():
        assert obs_space[key].dtype == value.dtype and obs_space[key].shape == value.shape, key
    assert act_space["move"].dtype == np.float32 and act_space["engage"].n == M + 1
    assert act_space["move"].low.tolist() == [-1.0, -1.0] and act_space["move"].high.tolist() == [1.0, 1.0]
    assert env.state_space.dtype == env.state().dtype == np.float32


def test_parallel_env_reset_seed_fixes_the_episode():
    """Two arena_3v3 adapters reset with seed 5 and stepped with the same actions for 20 steps stay identical;
    seed 6 starts elsewhere."""
    a, b, c = (hgap_mj.make_env("arena_3v3") for _ in range(3))
    a.reset(seed=5), b.reset(seed=5), c.reset(seed=6)
    assert not np.array_equal(a.state(), c.state())
    rng = np.random.default_rng(0)
    for _ in range(20):
        actions = {ag: {"move": rng.uniform(-1, 1, 2), "engage": int(rng.integers(0, a.vec.num_entities + 1))}
                   for ag in a.agents}
        a.step(actions)
        b.step(actions)
    np.testing.assert_array_equal(a.state(), b.state())


def test_parallel_env_runs_one_arena_on_any_thread_count_and_takes_any_two_element_move():
    """The adapter on two mujoco threads; agent_0's move arrives as a 2 x 1 column."""
    env = ArenaParallelEnv(load_task("arena_3v3"), nthread=2)
    env.reset(seed=0)
    actions = {a: STILL for a in env.agents} | {"agent_0": {"move": np.array([[0.5], [0.5]]), "engage": 0}}
    obs, *_ = env.step(actions)
    assert env.vec.num_envs == 1 and list(obs) == env.agents == ["agent_0", "agent_1", "agent_2"]


def test_parallel_env_rejects_an_action_without_move_and_engage():
    env = hgap_mj.make_env("arena_3v3")
    env.reset(seed=0)
    actions = {a: STILL for a in env.agents} | {"agent_0": {"move": np.zeros(2)}}
    with pytest.raises(ValueError, match="must be a dict with keys 'move' and 'engage'"):
        env.step(actions)


def test_parallel_env_infos_hold_only_numbers():
    """TorchRL's PettingZooWrapper needs every info value to be a number or a numeric array."""
    env = hgap_mj.make_env("arena_3v3", episode_limit=2)
    infos = [env.reset(seed=0)[1]]
    for _ in range(2):
        infos.append(env.step({a: STILL for a in env.agents})[-1])
    assert {"battle_won", "episode_return", "invalid_engagements"} <= set(infos[-1]["agent_0"])
    values = [v for by_agent in infos for info in by_agent.values() for v in info.values()]
    assert all(isinstance(v, (bool, int, float, np.number, np.ndarray)) for v in values)


# -------------------------------------------------------- scripted opponents
def _rotate(yaw: float, x: float, y: float) -> tuple[float, float, float]:
    c, s = math.cos(yaw), math.sin(yaw)
    return (c * x - s * y, s * x + c * y, yaw)


@pytest.mark.parametrize("team", [0, 1])
def test_scripted_controller_steers_toward_the_other_team_whichever_team_it_controls(team):
    """The controlled robot at the origin faces its side's forward direction; an enemy is 45° to its left,
    an ally 45° to its right, its other enemy behind it out of sight. Hard: no aim noise."""
    yaw = 0.0 if team == 0 else math.pi
    me, ally = _rotate(yaw, 0.0, 0.0), _rotate(yaw, 1.5, -1.5)
    enemy, unseen = _rotate(yaw, 1.5, 1.5), _rotate(yaw, -3.0, 0.0)
    poses = [me, ally, enemy, unseen] if team == 0 else [enemy, unseen, me, ally]
    env = _scene(("trooper", "trooper"), ("trooper", "trooper"), poses, opponent_difficulty="hard")
    move, engage = env.team_actions(team, "scripted")
    # full turn to the left (right wheel 1) and forward at cos 45°: left wheel (cos45 - 1) / (cos45 + 1)
    np.testing.assert_allclose(move[0, 0], [2 * math.sqrt(2) - 3, 1.0], atol=1e-9)
    assert engage[0, 0] == 0  # out of range (2.1 m > 2 m): no shot


@pytest.mark.parametrize("bearing", [0.2, -0.3, -math.pi / 4, 2.0])
def test_scripted_controller_steers_by_its_heading_error(bearing):
    """A hard scripted learner at (-1, 0.5) heading 0.3 rad sees an enemy 2.5 m away, `bearing` off its heading.
    Steering law: forward max(0, cos err) (full speed beyond the standoff), turn clip(2.5 err, -1, 1), wheels
    (forward - turn, forward + turn) scaled so that neither exceeds 1."""
    x, y, yaw = -1.0, 0.5, 0.3
    enemy = (x + 2.5 * math.cos(yaw + bearing), y + 2.5 * math.sin(yaw + bearing), 0.0)
    env = _scene(("trooper",), ("trooper",), [(x, y, yaw), enemy], opponent_difficulty="hard",
                 fov_deg=240.0)  # sees the enemy at 2 rad too
    forward, turn = max(0.0, math.cos(bearing)), max(-1.0, min(1.0, 2.5 * bearing))
    expected = np.array([forward - turn, forward + turn]) / max(1.0, forward + abs(turn))
    np.testing.assert_allclose(env.team_actions(0, "scripted")[0][0, 0], expected, atol=1e-9)


@pytest.mark.parametrize("distance, wheels", [(2.5, 1.0), (1.2, -0.4), (0.9, -0.5)])
def test_scripted_controller_closes_to_and_keeps_its_standoff_distance(distance, wheels):
    """A hard scripted learner faces an enemy straight ahead: it drives in from afar and backs off (at most at
    half speed) inside 0.7 of its weapon range, 1.4 m. A second learner far behind it steers on its own."""
    env = _scene(("trooper", "trooper"), ("trooper", "trooper"),
                 [(0.0, 0.0, 0.0), (-3.0, 2.0, 0.0), (distance, 0.0, math.pi), FAR], opponent_difficulty="hard")
    move, _ = env.team_actions(0, "scripted")
    np.testing.assert_allclose(move[0, 0], [wheels, wheels], atol=1e-9)


def test_scripted_controller_focuses_fire_on_the_weakest_engageable_enemy():
    """Hard scripted learner; enemies A (full health, nearest) and B (40%) both engageable, C (20%) sensed
    but 2.5 m away, out of range, D (10%) behind it, unsensed. It heads for C, the weakest it knows, and
    meanwhile shoots B."""
    env = _scene(("trooper",), ("trooper",) * 4,
                 [(0.0, 0.0, 0.0), (1.2, 0.3, math.pi), (1.6, -0.3, math.pi), (2.5, 0.0, math.pi), (-2.0, 0.0, 0.0)],
                 opponent_difficulty="hard")
    _set_health(env, {2: 40.0, 3: 20.0, 4: 10.0})
    move, engage = env.team_actions(0, "scripted")
    assert engage[0, 0] == 2
    np.testing.assert_allclose(move[0, 0], [1.0, 1.0], atol=1e-9)  # C is dead ahead, beyond the standoff
    _set_health(env, {3: 0.0})  # C dies: B becomes the target and is shot
    move, engage = env.team_actions(0, "scripted")
    assert engage[0, 0] == 2 and move[0, 0, 0] > move[0, 0, 1]  # B is to the right


def test_focus_fire_breaks_health_ties_by_distance():
    """Hard scripted learner at (-1, 0); two full-health enemies in reach, the nearer one to its right."""
    env = _scene(("trooper",), ("trooper", "trooper"), [(-1.0, 0.0, 0.0), (0.7, 0.5, math.pi), (0.1, -0.3, math.pi)],
                 opponent_difficulty="hard")
    move, engage = env.team_actions(0, "scripted")
    assert engage[0, 0] == 2 and move[0, 0, 0] > move[0, 0, 1]


def test_easy_scripted_controller_targets_the_nearest_enemy_and_holds_fire_at_random():
    """Easy (no focus fire) in 64 arenas; learner at (-1, 1); enemy A at 10% health 1.6 m away, B full health
    1.2 m ahead, both engageable. Each arena's robot shoots B or holds fire, independently, half of the time."""
    env = _scene(("trooper",), ("trooper", "trooper"), [(-1.0, 1.0, 0.0), (0.6, 0.7, math.pi), (0.2, 1.0, math.pi)],
                 num_envs=64, opponent_difficulty="easy")
    _set_health(env, {1: 10.0})
    engage = env.team_actions(0, "scripted")[1][:, 0]
    assert set(engage.tolist()) == {0, 2} and 0.3 < (engage == 2).mean() < 0.7


@pytest.mark.parametrize("difficulty", ["hard", "normal", "easy"])
def test_aim_noise_is_zero_mean_and_drawn_per_robot(difficulty):
    """64 arenas, two scripted learners each facing their own enemy 2.5 m straight ahead: hard drives straight
    at them; normal and easy add aim noise, independent per robot and arena, that turns them either way."""
    env = _scene(("trooper", "trooper"), ("trooper", "trooper"),
                 [(-1.5, 1.0, 0.0), (-1.5, -1.0, 0.0), (1.0, 1.0, math.pi), (1.0, -1.0, math.pi)],
                 num_envs=64, opponent_difficulty=difficulty)
    move = env.team_actions(0, "scripted")[0]
    if difficulty == "hard":
        np.testing.assert_array_equal(move, np.ones_like(move))
        return
    left_turns = move[..., 1] > move[..., 0]
    assert 0.3 < left_turns.mean() < 0.7
    assert len(np.unique(move.reshape(-1, 2), axis=0)) == 64 * 2  # no two robots drew the same aim error


def test_random_controller_moves_uniformly_and_engages_only_allowed_targets():
    """64 arenas; the learner has one engageable enemy ahead and one out of sight behind it."""
    env = _scene(("trooper",), ("trooper", "trooper"), [(0.0, 0.0, 0.0), (1.5, 0.0, math.pi), FAR], num_envs=64)
    move, engage = env.team_actions(0, "random")
    assert move.shape == (64, 1, 2) and -1.0 <= move.min() < -0.8 and 0.8 < move.max() <= 1.0
    assert abs(move.mean()) < 0.15
    assert set(engage[:, 0].tolist()) == {0, 1}


def test_scripted_controller_fires_exactly_when_allowed():
    """A hard scripted learner faces a static enemy 1.5 m ahead for 2 s: it shoots whenever its cooldown is
    ready and never makes a forbidden engagement; a second learner far away, with nothing in reach, never
    shoots; a learner that senses an enemy out of range holds fire."""
    env = _scene(("trooper", "trooper"), ("trooper", "trooper"),
                 [(0.0, 0.0, 0.0), (-3.0, 2.5, 0.0), (1.5, 0.0, math.pi), FAR], opponent_difficulty="hard")
    cooldown, dt = get_unit("trooper").cooldown, env.task.physics.control_dt
    expected, left = [], 0.0
    for t in range(round(2.0 / dt)):
        if left <= 0:
            expected.append(t)
            left = cooldown
        else:
            left -= dt
    fired = []
    for t in range(round(2.0 / dt)):
        move, engage = env.team_actions(0, "scripted")
        *_, info = env.step(move, engage)
        assert info["invalid_engagements"][0].tolist() == [0, 0] and engage[0, 1] == 0
        if info["engaged"][0, 0]:
            fired.append(t)
    assert fired == expected and len(fired) == 3
    far = _scene(("trooper",), ("trooper", "trooper"), [(0.0, 0.0, 0.0), (2.5, 0.0, math.pi), FAR],
                 opponent_difficulty="hard")
    assert far.observe()["entity_mask"][0, 0, 0] and far.team_actions(0, "scripted")[1][0, 0] == 0


def test_full_info_opponents_know_robots_out_of_sight_but_need_a_clear_shot():
    """opponent_full_info, hard: an enemy facing -x has learner 0 1.5 m ahead behind a thin wall and learner 1
    (10 health, the weakest) out of its sight behind it to its right."""
    env = _scene(("trooper", "trooper"), ("trooper",), [(-1.0, 0.0, 0.0), (2.0, 1.5, 0.0), (0.5, 0.0, math.pi)],
                 opponent_full_info=True, opponent_difficulty="hard",
                 obstacles=({"kind": "box", "x": -0.25, "y": 0.0, "size": [0.05, 0.4]},))
    _set_health(env, {1: 10.0})
    move, engage = env.team_actions(1, "scripted")
    np.testing.assert_allclose(move[0, 0], [1.0, -1.0], atol=1e-9)  # turns on the spot toward learner 1
    assert engage[0, 0] == 0  # learner 0 is in range and arc, but behind the wall


@pytest.mark.parametrize("team", [0, 1])
@pytest.mark.parametrize("enemy, wheels", [((-1.0, -2.8), [1.0, -1.0]), ((0.8, 0.0), [1.0, 1.0])])
def test_a_scripted_robot_that_knows_no_enemy_heads_for_where_the_other_team_started(team, enemy, wheels):
    """A hard scripted robot at the origin faces its side's forward direction, an ally ahead on its left; the only
    enemy stands out of its sight: behind it to the right (it turns right on the spot), or 0.8 m ahead behind a
    wall (it drives on)."""
    yaw = 0.0 if team == 0 else math.pi
    me, ally, other = _rotate(yaw, 0.0, 0.0), _rotate(yaw, 0.3, 1.0), _rotate(yaw, *enemy)
    wall = _rotate(yaw, 0.4, 0.0)
    mine, theirs = ("trooper", "trooper"), ("trooper",)
    learners, opponents, poses = (mine, theirs, [me, ally, other]) if team == 0 else (theirs, mine, [other, me, ally])
    env = _scene(learners, opponents, poses, opponent_difficulty="hard",
                 obstacles=({"kind": "box", "x": wall[0], "y": wall[1], "size": [0.05, 0.4]},))
    np.testing.assert_allclose(env.team_actions(team, "scripted")[0][0, 0], wheels, atol=1e-9)


def test_scripted_medic_heals_the_weakest_hurt_ally_and_never_shoots():
    """Hard scripted medic at (-1, 1) with a hurt enemy 0.9 m straight ahead and allies ahead-left (nearer) and
    ahead-right, all in reach; first only the enemy is hurt, then both allies are, the right one more."""
    env = _scene(("medic", "trooper", "trooper"), ("trooper",),
                 [(-1.0, 1.0, 0.0), (0.0, 1.3, 0.0), (0.1, 0.5, 0.0), (-0.1, 1.0, math.pi)], opponent_difficulty="hard")
    _set_health(env, {3: 50.0})
    move, engage = env.team_actions(0, "scripted")
    assert engage[0, 0] == 0 and move[0, 0, 0] < move[0, 0, 1]  # no patient: it follows the nearest ally, left
    _set_health(env, {1: 70.0, 2: 40.0})
    move, engage = env.team_actions(0, "scripted")
    assert engage[0, 0] == 2 and move[0, 0, 0] > move[0, 0, 1]  # heals and heads for the weakest, on the right


def test_easy_scripted_medic_heads_for_a_hurt_ally_over_a_nearer_healthy_one():
    """Easy (no focus, aim noise) medic at (-1, 1) in 64 arenas: a healthy ally 0.8 m to its left, a hurt one
    1.3 m to its right."""
    env = _scene(("medic", "trooper", "trooper"), ("trooper",),
                 [(-1.0, 1.0, 0.0), (-1.0, 1.8, 0.0), (-1.0, -0.3, 0.0), FAR], num_envs=64, opponent_difficulty="easy")
    _set_health(env, {2: 50.0})
    move = env.team_actions(0, "scripted")[0][:, 0]
    assert (move[:, 0] > move[:, 1]).mean() > 0.9  # turning right, whatever its aim error


def test_scripted_opponents_keep_their_wheel_commands_between_decisions():
    """Normal difficulty decides every 2 steps, with fresh aim noise each time: a scripted enemy driving at a
    learner 2.5 m away repeats its wheel commands on the steps in between."""
    env = _scene(("trooper",), ("trooper",), [(0.0, 0.0, 0.0), (2.5, 0.0, math.pi)], opponent="scripted")
    ctrl, wheels = env.world.batch.bind("ctrl"), env.world.arena.actuators[1]
    commands = []
    for _ in range(4):
        env.step(np.zeros((1, 1, 2)), np.zeros((1, 1), int))
        commands.append(ctrl[0, wheels].copy())
    assert np.abs(commands[0]).min() > 0.1
    np.testing.assert_array_equal(commands[1], commands[0])
    np.testing.assert_array_equal(commands[3], commands[2])
    assert not np.array_equal(commands[2], commands[0])


def test_the_learners_built_in_controller_decides_every_step():
    """Normal difficulty (a reaction delay for the opponents) in 64 arenas: one step in, a scripted learner
    facing an enemy in range still shoots at it in most arenas (fire probability 0.9)."""
    env = _scene(("trooper",), ("trooper",), [(0.0, 0.0, 0.0), (1.5, 0.0, math.pi)], num_envs=64)
    env.step(np.zeros((64, 1, 2)), np.zeros((64, 1), int))
    assert (env.team_actions(0, "scripted")[1][:, 0] == 1).mean() > 0.75


def test_built_in_controllers_reject_bad_requests():
    env = VecEnv(load_task("arena_3v3"), 1, 1)
    with pytest.raises(RuntimeError, match=r"^call reset\(\) before asking for built-in controller actions$"):
        env.team_actions(0)
    env.reset(0)
    for team, controller in ((2, "scripted"), (0, "genius")):
        with pytest.raises(ValueError, match=r"^team must be 0 or 1 and controller scripted\|random\|static, got"):
            env.team_actions(team, controller)


def test_scripted_opponents_shoot_only_on_decision_steps_with_a_reaction_delay():
    """Normal difficulty decides every 2 steps: a scripted enemy facing a learner in range for 3 s shoots, and
    only ever on even steps."""
    env = _scene(("trooper",), ("trooper",), [(0.0, 0.0, 0.0), (1.5, 0.3, math.pi)], opponent="scripted")
    assert env.task.opponent_difficulty == "normal"
    shots = []
    for t in range(60):
        *_, info = env.step(np.zeros((1, 1, 2)), np.zeros((1, 1), int))
        if info["engage_target"][0, 1] >= 0:
            shots.append(t)
    assert len(shots) >= 2 and all(t % 2 == 0 for t in shots)


@pytest.mark.parametrize("full_info, turn", [(True, "left"), (False, "right")])
def test_full_info_opponents_steer_for_a_learner_they_cannot_see(full_info, turn):
    """Opponent at (2, 0) facing +x; both learners are behind it, out of its FOV. With full information it turns
    left toward the nearer learner A (bearing +135°); without, it heads for its rally point, the learners' mean
    spawn, which lies behind it to the right (bearing -168°)."""
    env = _scene(("trooper", "trooper"), ("trooper",), [(0.5, 1.5, 0.0), (-2.5, -2.8, 0.0), (2.0, 0.0, 0.0)],
                 opponent_full_info=full_info, opponent_difficulty="hard")
    move, engage = env.team_actions(1, "scripted")
    np.testing.assert_allclose(move[0, 0], [-1.0, 1.0] if turn == "left" else [1.0, -1.0], atol=1e-9)
    assert engage[0, 0] == 0
