"""The spread scenario (cooperative navigation with claims) on hand-placed scenes: landmark sensing and layout,
each reward term alone, claims through the engage mask, episode ends, determinism, state and equivariance."""

from __future__ import annotations

import math

import numpy as np
import pytest

import hgap_mj
from nets_helpers import tree_equal
from hgap_mj.env import VecEnv, load_task
from hgap_mj.env.scenarios.spread import REWARD_TERMS
from hgap_mj.sim import get_unit

TASKS = ("spread_3", "spread_6", "spread_12", "spread_24")
NO_TERMS = {"distance_weight": 0.0, "collision_penalty": 0.0, "claim_bonus": 0.0, "conflict_penalty": 0.0,
            "progress_weight": 0.0}


def _scene(poses: list, landmarks: list, num_envs: int = 1, **overrides) -> VecEnv:
    """`num_envs` spread arenas (4 x 3 m, no obstacles unless given) with len(poses) troopers at `poses` (N, 3), at
    rest, and the N landmarks at `landmarks` (N, 2)."""
    n = len(poses)
    task = load_task("spread_3", learner_units=("trooper",) * n, **{"obstacles": (), **overrides})
    env = VecEnv(task, num_envs, 1)
    env.reset(0)
    env.reset_to(np.repeat(np.asarray(poses, float)[None], num_envs, axis=0))
    env.scenario.place_landmarks(np.repeat(np.asarray(landmarks, float)[None], num_envs, axis=0))
    return env


def _col(env: VecEnv, name: str) -> int:
    return env.feature_names()["entities"].index(name)


def _still(env: VecEnv) -> np.ndarray:
    return np.zeros((env.num_envs, env.num_agents, 2))


def _claim(env: VecEnv, landmark: int) -> int:
    """The engage value that claims landmark `landmark`: its entity row is N - 1 + landmark."""
    return env.num_agents - 1 + landmark + 1


# ------------------------------------------------------------------ presets
@pytest.mark.parametrize("task", TASKS)
def test_presets_have_n_learners_n_landmarks_and_no_opponents(task):
    env = hgap_mj.make_vec_env(task, 2, seed=0)
    obs, _ = env.reset(0)
    n = int(task.split("_")[1])
    assert (env.num_agents, env.num_opponents, env.num_landmarks, env.num_entities) == (n, 0, n, 2 * n - 1)
    assert env.task.obstacles, "a few obstacles"
    assert obs["entities"].shape == (2, n, 2 * n - 1, len(env.feature_names()["entities"]))
    assert obs["engage_mask"].shape == (2, n, 2 * n)
    assert task in hgap_mj.list_tasks()


def test_one_robot_spread_has_no_robot_pairs_and_still_scores():
    """A single learner (a sanity-check task): no robot rows, no pairs to collide, one landmark row to claim."""
    env = _scene([(-1.0, 0.0, 0.0)], [(-0.9, 0.0)], rules={**NO_TERMS, "claim_bonus": 1.0,
                                                            "collision_penalty": 1.0})
    obs = env.observe()
    assert obs["entities"].shape[1:3] == (1, 1) and obs["engage_mask"][0, 0].tolist() == [True, True]
    _, reward, *_, info = env.step(_still(env), np.array([[1]]))
    assert info["collisions"].tolist() == [0] and info["coverage"][0] == 1.0
    assert reward[0, 0] == pytest.approx(1.0) and info["claims"][0].tolist() == [0]


def test_landmarks_are_scattered_clear_of_walls_obstacles_and_each_other_and_redrawn_each_episode():
    env = hgap_mj.make_vec_env("spread_24", 3, seed=1, episode_limit=2)
    env.reset(1)
    first = env.scenario.landmarks.copy()
    task = env.task
    assert (np.abs(first[..., 0]) <= task.arena_width / 2 - 0.3).all()
    assert (np.abs(first[..., 1]) <= task.arena_height / 2 - 0.3).all()
    for o in task.obstacles:
        if o["kind"] == "cylinder":
            assert (np.linalg.norm(first - [o["x"], o["y"]], axis=-1) >= o["size"][0] + 0.3 - 1e-9).all()
    gaps = np.linalg.norm(first[:, :, None] - first[:, None], axis=-1) + np.eye(24) * 99
    assert gaps.min() >= 2 * task.rules.radius + 0.4 - 1e-9
    assert not np.allclose(first[0], first[1])  # each arena draws its own
    xy = env.robot_poses()[..., :2]  # robots are scattered too: apart, and clear of walls and obstacles
    assert (np.linalg.norm(xy[:, :, None] - xy[:, None], axis=-1) + np.eye(24) * 99).min() >= 0.45 - 2e-3
    assert (np.abs(xy) <= [task.arena_width / 2 - 0.3 + 2e-3, task.arena_height / 2 - 0.3 + 2e-3]).all()
    for _ in range(2):
        env.step(_still(env), np.zeros((3, 24), int))
    assert not np.allclose(env.scenario.landmarks, first)  # the auto-reset drew new ones


def test_spread_refuses_opponents():
    with pytest.raises(ValueError, match="'opponent_units' must be empty .* for scenario 'spread'"):
        load_task("spread_3", opponent_units=["trooper"])


def test_battle_arenas_have_no_contact_sensors():
    env = hgap_mj.make_vec_env("arena_3v3", 1, seed=0)
    assert env.world.arena.contact_sensors is None and env.num_landmarks == 0
    with pytest.raises(RuntimeError, match="robot_contacts=True"):
        env.world.robot_contacts()


# ------------------------------------------------------------------ sensing
def test_landmarks_are_sensed_by_sight_radius_fov_and_occlusion():
    """Observer at (-1.5, 0) facing +x (3 m sight, 180° FOV); landmark A 1 m ahead, B behind it, C behind a pillar.
    The other two robots sit far away in the corners."""
    poses = [(-1.5, 0.0, 0.0), (1.7, 1.2, math.pi), (1.7, -1.2, math.pi)]
    landmarks = [(-0.5, 0.0), (-1.9, 0.0), (0.3, 0.9)]
    env = _scene(poses, landmarks, obstacles=({"kind": "cylinder", "x": -0.6, "y": 0.45, "size": [0.15]},))
    obs = env.observe()
    assert obs["entity_mask"][0, 0, 2:].tolist() == [True, False, False]  # rows: 2 allies, then 3 landmarks
    env_open = _scene(poses, landmarks)
    assert env_open.observe()["entity_mask"][0, 0, 2:].tolist() == [True, False, True]  # no pillar: C is seen
    far = _scene(poses, [(-0.5, 0.0), (-1.9, 0.0), (1.6, 0.0)])  # 3.1 m ahead: beyond the sight radius
    assert far.observe()["entity_mask"][0, 0, 4] == (3.1 <= get_unit("trooper").sight_radius)


def test_landmark_sensing_casts_rays_only_within_sight_yet_equals_casting_them_all():
    """The occlusion query skips pairs beyond sight or FOV; the result is the brute-force one (spread_24, driven)."""
    from hgap_mj.env.sensing import point_visibility
    from hgap_mj.sim import SIGHT_HEIGHT

    env = hgap_mj.make_vec_env("spread_24", 3, seed=6)
    env.reset(6)
    for _ in range(15):
        env.step(*env.team_actions(0, "random"))
    B, N, L = 3, env.num_agents, env.num_landmarks
    points = np.concatenate([env.scenario.landmarks, np.full((B, L, 1), SIGHT_HEIGHT)], axis=-1)
    clear = env.world.line_of_sight_to_points(np.repeat(np.arange(N), L), np.tile(points, (1, N, 1)))
    poses = env.robot_poses()
    brute = point_visibility(poses, env.alive, env.stats.sight, env.stats.fov, env.scenario.landmarks,
                             clear.reshape(B, N, L))
    np.testing.assert_array_equal(env.observe()["entity_mask"][:, :, N - 1:], brute)
    assert brute.any() and (~clear).any()  # some landmarks are seen, and some hidden by obstacles


def test_a_landmark_row_is_body_frame_position_and_relative_velocity_with_the_landmark_flag():
    yaw = math.pi / 2
    env = _scene([(0.0, 0.0, yaw), (1.7, 1.2, 0.0), (-1.7, -1.2, 0.0)], [(0.5, 1.0), (1.5, -1.0), (-1.5, 1.0)])
    row = dict(zip(env.feature_names()["entities"], env.observe()["entities"][0, 0, 2].tolist()))
    sight = get_unit("trooper").sight_radius
    # facing +y: a landmark at world (+0.5, +1) lies 1 m ahead and 0.5 m to the right (negative body y)
    np.testing.assert_allclose([row["rel_x"], row["rel_y"], row["dist"]],
                               np.array([1.0, -0.5, math.hypot(1.0, 0.5)]) / sight, atol=1e-3)
    assert abs(row["rel_vx"]) < 1e-3 and abs(row["rel_vy"]) < 1e-3  # everything at rest
    assert [row[k] for k in ("team_ally", "team_enemy", "team_landmark", "alive", "health", "cooldown")] == \
        [0, 0, 1, 1, 0, 0]
    assert not any(v for k, v in row.items() if k.startswith("unit_") or "heading" in k)
    # a robot driving forward sees the landmark come at it: relative vx < 0 in its frame
    for _ in range(10):
        env.step(np.ones((1, 3, 2)), np.zeros((1, 3), int))
    assert env.observe()["entities"][0, 0, 2, _col(env, "rel_vx")] < -0.3


def test_the_state_holds_true_landmark_rows_and_the_observation_zeroes_unsensed_ones():
    env = _scene([(-1.5, 0.0, 0.0), (1.7, 1.2, math.pi), (1.7, -1.2, math.pi)], [(-0.5, 0.0), (-1.9, 0.0), (0.3, 0.9)])
    obs = env.observe()
    assert not obs["entity_mask"][0, 0, 3] and not obs["entities"][0, 0, 3].any()
    state = env.state()["entities"][0, 0, 3]
    assert state[_col(env, "team_landmark")] == 1 and state[_col(env, "rel_x")] < 0


# ------------------------------------------------------------------ reward terms
def test_distance_term_is_minus_the_sum_of_each_landmarks_distance_to_its_nearest_robot():
    """Landmarks 0.3 m and 0.5 m from robot 0 (the nearest for both), and one under robot 1: -(0.3 + 0.5 + 0)."""
    poses = [(-1.0, 0.0, 0.0), (1.0, 1.0, 0.0), (1.0, -1.0, 0.0)]
    env = _scene(poses, [(-1.0, 0.3), (-1.5, 0.0), (1.0, 1.0)], rules={**NO_TERMS, "distance_weight": 2.0})
    _, reward, term, trunc, info = env.step(_still(env), np.zeros((1, 3), int))
    np.testing.assert_allclose(info["reward/distance"], [-2.0 * 0.8], atol=2e-3)
    np.testing.assert_allclose(reward[0], np.full(3, -1.6), atol=2e-3)  # the team reward, shared
    assert info["coverage"][0] == pytest.approx(1 / 3)  # only the landmark under robot 1 is within 0.25 m
    assert not term.any() and not trunc.any() and not info["battle_won"].any()


def test_progress_term_pays_the_decrease_of_the_distance_sum_and_telescopes():
    """Robot 0 drives at landmark 0 (1.5 m ahead, the only landmark it is nearest to) for 20 steps, then backs off."""
    poses = [(-1.5, -1.0, 0.0), (1.0, 1.0, 0.0), (1.5, 0.0, 0.0)]
    env = _scene(poses, [(0.0, -1.0), (1.0, 1.0), (1.5, 0.0)], rules={**NO_TERMS, "progress_weight": 4.0})
    start = env.scenario.distances()[0].min(axis=0).sum()
    forward = np.zeros((1, 3, 2))
    forward[0, 0] = 1.0
    paid = []
    for _ in range(20):
        _, reward, *_, info = env.step(forward, np.zeros((1, 3), int))
        paid.append(info["reward/progress"][0])
        assert reward[0, 0] == pytest.approx(paid[-1])
    now = env.scenario.distances()[0].min(axis=0).sum()
    assert sum(paid) == pytest.approx(4.0 * (start - now), rel=1e-9)  # a potential difference: it telescopes
    assert start - now > 0.3 and all(p > 0 for p in paid[3:])  # it did drive closer, and every step paid
    for _ in range(8):  # brake, then reverse
        *_, info = env.step(-forward, np.zeros((1, 3), int))
    assert info["reward/progress"][0] < 0  # moving away costs


def test_progress_starts_from_the_new_episode_after_an_auto_reset():
    """No jump between one episode's last distance sum and the next one's first: every step's progress is at most
    what the robots can drive in one step."""
    env = hgap_mj.make_vec_env("spread_3", 4, seed=3, episode_limit=5, rules={**NO_TERMS, "progress_weight": 1.0})
    env.reset(3)
    bound = env.num_agents * get_unit("trooper").top_speed * env.task.timestep * env.task.substeps * 1.2
    resets = 0
    for _ in range(23):
        *_, trunc, info = env.step(*env.team_actions(0, "random"))
        resets += int(trunc[:, 0].sum())
        assert (np.abs(info["reward/progress"]) <= bound).all()
    assert resets == 16  # episodes ended at steps 5, 10, 15 and 20 in every arena


def test_coverage_is_the_fraction_of_landmarks_with_a_robot_within_the_radius():
    env = _scene([(-1.0, 0.0, 0.0), (0.0, 0.0, 0.0), (1.0, 0.0, 0.0)], [(-1.0, 0.2), (0.0, -0.2), (1.0, 0.3)])
    *_, info = env.step(_still(env), np.zeros((1, 3), int))
    assert info["coverage"][0] == pytest.approx(2 / 3)  # 0.2, 0.2 and 0.3 m from the radius of 0.25 m


def test_collision_term_counts_robot_pairs_in_contact_not_walls():
    """Robots 0 and 1 drive into each other; robot 2 drives into the east wall."""
    poses = [(-0.5, -0.8, 0.0), (0.0, -0.8, math.pi), (1.6, 0.8, 0.0)]
    env = _scene(poses, [(-1.5, 1.0), (-1.0, 1.0), (-0.5, 1.0)], rules={**NO_TERMS, "collision_penalty": 3.0})
    *_, info = env.step(_still(env), np.zeros((1, 3), int))
    assert info["collisions"][0] == 0 and info["reward/collision"][0] == 0.0
    seen = []
    for _ in range(20):
        _, reward, *_, info = env.step(np.full((1, 3, 2), 0.6), np.zeros((1, 3), int))
        seen.append(int(info["collisions"][0]))
    assert seen[-1] == 1 and max(seen) == 1  # one pair, however many contact points
    assert reward[0, 0] == info["reward/collision"][0] == -3.0
    assert env.world.robot_contacts()[0].tolist()[2] == 0  # the wall contact is not a robot contact
    assert env.robot_poses()[0, 2, 0] > 1.8  # robot 2 did reach the wall


def test_claim_bonus_pays_a_claimer_on_its_landmark_only():
    """Robot 0 sits 0.1 m behind landmark 0 facing it; robot 1 sees landmark 1 2 m ahead; both claim."""
    poses = [(-1.0, -1.0, 0.0), (-1.5, 0.8, 0.0), (1.7, -1.2, math.pi)]
    env = _scene(poses, [(-0.9, -1.0), (0.5, 0.8), (1.0, 1.0)], rules={**NO_TERMS, "claim_bonus": 0.7})
    mask = env.observe()["engage_mask"][0]
    assert mask[0, _claim(env, 0)] and mask[1, _claim(env, 1)]
    _, reward, *_, info = env.step(_still(env), np.array([[_claim(env, 0), _claim(env, 1), 0]]))
    assert info["claims"][0].tolist() == [0, 1, -1] and info["engaged"][0].tolist() == [True, True, False]
    assert info["reward/claim"][0] == pytest.approx(0.7) and reward[0, 0] == pytest.approx(0.7)
    assert (info["engage_target"] == -1).all()  # no robot is engaged
    _, reward, *_, info = env.step(_still(env), np.zeros((1, 3), int))  # claims last one step
    assert info["reward/claim"][0] == 0.0 and (info["claims"] == -1).all()


def test_only_sensed_landmark_rows_can_be_claimed():
    """Robot 0 faces away from landmark 1 and cannot claim it, nor any robot row: ignored and counted."""
    poses = [(-1.0, -1.0, 0.0), (-0.5, -1.0, 0.0), (1.7, 1.2, math.pi)]
    env = _scene(poses, [(0.0, -1.0), (-1.8, -1.0), (1.0, 1.0)], rules={**NO_TERMS, "claim_bonus": 1.0})
    mask = env.observe()["engage_mask"][0, 0]
    assert mask[0] and not mask[1:3].any()  # "none" always, robot rows never
    assert mask[_claim(env, 0)] and not mask[_claim(env, 1)]
    for bad in (1, _claim(env, 1)):
        _, reward, *_, info = env.step(_still(env), np.array([[bad, 0, 0]]))
        assert info["invalid_engagements"][0].tolist() == [1, 0, 0] and not info["engaged"].any()
        assert info["claims"][0, 0] == -1 and info["reward/claim"][0] == 0.0


def test_conflict_penalty_is_charged_per_claim_beyond_the_first():
    """Four robots in a row facing +x all see landmark 0 ahead of them; two, then three, claim it."""
    poses = [(-1.5, -1.0, 0.0), (-1.5, -0.4, 0.0), (-1.5, 0.2, 0.0), (-1.5, 0.8, 0.0)]
    landmarks = [(0.0, 0.0), (1.5, 1.2), (1.5, -1.2), (-0.5, 1.3)]
    env = _scene(poses, landmarks, rules={**NO_TERMS, "conflict_penalty": 0.4})
    c = _claim(env, 0)
    assert env.observe()["engage_mask"][0, :, c].all()
    *_, info = env.step(_still(env), np.array([[c, c, 0, 0]]))
    assert info["reward/conflict"][0] == pytest.approx(-0.4)
    *_, info = env.step(_still(env), np.array([[c, c, c, 0]]))
    assert info["reward/conflict"][0] == pytest.approx(-0.8)
    *_, info = env.step(_still(env), np.array([[c, _claim(env, 3), 0, 0]]))  # different landmarks: no conflict
    assert info["reward/conflict"][0] == 0.0


def test_the_reward_is_the_sum_of_its_named_terms():
    env = hgap_mj.make_vec_env("spread_6", 4, seed=2)
    env.reset(2)
    for _ in range(40):
        _, reward, *_, info = env.step(*env.team_actions(0, "random"))
        total = sum(info[f"reward/{k}"] for k in REWARD_TERMS)
        np.testing.assert_allclose(reward[:, 0], total, rtol=1e-6)
        assert (reward == reward[:, :1]).all()


# ------------------------------------------------------------------ episodes, determinism, state
def test_episodes_are_truncated_at_the_limit_and_never_won():
    env = hgap_mj.make_vec_env("spread_3", 2, seed=0, episode_limit=5)
    env.reset(0)
    for t in range(5):
        _, _, term, trunc, info = env.step(*env.team_actions(0, "random"))
        assert not term.any() and trunc.all() == (t == 4)
    assert info["episode_done"].all() and not info["battle_won"].any()
    assert info["episode_length"].tolist() == [5, 5] and info["coverage"].dtype.kind == "f"


def test_parallel_env_reports_coverage_as_a_number():
    env = hgap_mj.make_env("spread_6", episode_limit=3)
    _, infos = env.reset(seed=0)
    assert infos["agent_0"]["coverage"] == 0.0
    for _ in range(3):
        _, _, _, trunc, infos = env.step({a: env.action_space(a).sample() for a in env.agents})
    assert all(trunc.values()) and env.agents == []
    assert all(isinstance(v, (int, float, bool)) for v in infos["agent_0"].values())
    assert 0.0 <= infos["agent_0"]["coverage"] <= 1.0


def _rollout(env: VecEnv, steps: int, seed: int) -> list:
    rng, out = np.random.default_rng(seed), []
    for _ in range(steps):
        move = rng.uniform(-1, 1, (env.num_envs, env.num_agents, 2))
        engage = rng.integers(0, env.num_entities + 1, (env.num_envs, env.num_agents))
        obs, reward, term, trunc, info = env.step(move, engage)
        out.append((obs, reward, {k: v for k, v in info.items() if not isinstance(v, dict)},
                    env.scenario.landmarks.copy()))
    return out


def test_same_seed_same_steps_landmarks_included():
    runs = []
    for _ in range(2):
        env = hgap_mj.make_vec_env("spread_6", 2, seed=4, episode_limit=30)
        env.reset(4)
        runs.append(_rollout(env, 70, 1))
    assert tree_equal(*runs)
    a, b = hgap_mj.make_vec_env("spread_6", 2, seed=4), hgap_mj.make_vec_env("spread_6", 2, seed=5)
    a.reset(4)
    b.reset(5)
    assert not np.allclose(a.scenario.landmarks, b.scenario.landmarks)


def test_get_state_carries_the_landmarks():
    env = hgap_mj.make_vec_env("spread_3", 2, seed=0)
    env.reset(0)
    state = env.get_state()
    np.testing.assert_array_equal(state["scenario/landmarks"], env.scenario.landmarks)
    with pytest.raises(ValueError, match="scenario/landmarks"):
        env.set_state({k: v for k, v in state.items() if k != "scenario/landmarks"})


# ------------------------------------------------------------------ permutation equivariance
def test_permuting_landmarks_permutes_their_rows_and_claim_columns_and_keeps_the_reward():
    poses = [(-1.0, -0.9, 0.0), (-1.0, 0.0, 0.0), (-1.0, 0.9, 0.0)]
    landmarks = np.array([(-0.85, -0.9), (0.5, 0.2), (0.8, 1.0)])
    perm = np.array([2, 0, 1])
    a, b = _scene(poses, landmarks), _scene(poses, landmarks[perm])
    oa, ob = a.observe(), b.observe()
    for key in ("entities", "entity_mask"):
        np.testing.assert_array_equal(oa[key][0][:, 2:][:, perm], ob[key][0][:, 2:])
    np.testing.assert_array_equal(oa["engage_mask"][0][:, 3:][:, perm], ob["engage_mask"][0][:, 3:])
    inverse = np.argsort(perm)  # landmark l of `a` is landmark inverse[l] of `b`
    claims = np.array([0, 1, 1])  # robot 0 claims the landmark it sits on; robots 1 and 2 conflict
    move = np.full((1, 3, 2), 0.3)
    _, ra, *_, ia = a.step(move, (claims + 3)[None])
    _, rb, *_, ib = b.step(move, (inverse[claims] + 3)[None])
    np.testing.assert_allclose(ra, rb, rtol=1e-12)  # the same sum over landmarks, in another order
    assert ia["reward/claim"][0] > 0 and ia["reward/conflict"][0] < 0
    assert ia["claims"][0].tolist() == claims.tolist() and ib["claims"][0].tolist() == inverse[claims].tolist()


def test_the_built_in_greedy_controller_drives_onto_a_seen_landmark_and_claims_it():
    """Robot 0 sees landmark 0 1.2 m ahead and to its left; robots 1 and 2 see nothing and turn on the spot."""
    poses = [(-1.5, -1.0, 0.0), (1.7, 1.2, 0.0), (1.7, -1.2, 0.0)]
    env = _scene(poses, [(-0.3, -0.6), (-1.8, 1.2), (-1.8, -1.2)], rules={**NO_TERMS, "claim_bonus": 1.0})
    assert not env.observe()["entity_mask"][0, 1:, 2:].any()
    move, engage = env.team_actions(0, "scripted")
    np.testing.assert_array_equal(move[0, 1:], [[-0.5, 0.5]] * 2)
    assert engage[0].tolist() == [0, 0, 0]  # not on the landmark yet
    claimed = []
    for _ in range(80):
        move, engage = env.team_actions(0, "scripted")
        *_, info = env.step(move, engage)
        claimed.append(info["reward/claim"][0])
    assert np.linalg.norm(env.robot_poses()[0, 0, :2] - [-0.3, -0.6]) <= env.task.rules.radius
    assert claimed[-1] == 1.0 and info["claims"][0, 0] == 0


# ------------------------------------------------------------------ coverage in training and evaluation
def test_evaluation_reports_the_mean_coverage_at_the_counted_episodes_last_steps():
    """3 arenas × 2 episodes of 6 steps: the result's coverage is the mean over exactly those 6 last steps."""
    from hgap_mj.algos.evaluation import evaluate_policy
    from viz.policies import untrained

    env = hgap_mj.make_vec_env("spread_3", 3, nthread=1, episode_limit=6)
    actor = untrained("hgap", env, seed=0).actor
    ends: list[float] = []

    class Observer:
        def on_reset(self, obs, seed=None):
            pass

        def on_step(self, obs, reward, info, actor_out=None):
            ends.extend(info["coverage"][info["episode_done"]].tolist())

    result = evaluate_policy(actor, env, episodes=6, seed=3, observer=Observer())
    assert len(ends) == 6 and set(result.scenario_info) == {"coverage"}
    assert result.scenario_info["coverage"] == pytest.approx(np.mean(ends))
    assert "coverage" in result.summary(env.scenario.has_wins) and "win rate" not in result.summary(False)
    assert not env.scenario.has_wins
    arena = hgap_mj.make_vec_env("arena_3v3", 1, nthread=1, episode_limit=3)
    battle = evaluate_policy(untrained("hgap", arena, seed=0).actor, arena, episodes=1, seed=0)
    assert battle.scenario_info == {} and "win rate" in battle.summary(arena.scenario.has_wins)


@pytest.mark.parametrize("algo", ["mappo", "maddpg"])
def test_training_logs_train_and_eval_coverage_columns(tmp_path, algo):
    import csv

    from hgap_mj.algos.experiment import train
    from hgap_mj.algos.maddpg import MADDPG
    from test_maddpg import tiny_config as maddpg_config
    from test_mappo import tiny_config as mappo_config
    from hgap_mj.algos.mappo import MAPPO

    algorithm, config = (MAPPO, mappo_config) if algo == "mappo" else (MADDPG, maddpg_config)
    out = train(algorithm, config(tmp_path / algo, task={"name": "spread_3", "episode_limit": 10}))
    with open(tmp_path / algo / "metrics.csv") as f:
        rows = list(csv.DictReader(f))
    train_cov = [float(r["train/coverage"]) for r in rows if r["train/coverage"]]
    eval_cov = [float(r["eval/coverage"]) for r in rows if r["eval/coverage"]]
    assert train_cov and eval_cov and all(0.0 <= c <= 1.0 for c in train_cov + eval_cov)
    assert out["eval"]["scenario_info"]["coverage"] == eval_cov[-1]
    assert (tmp_path / algo / "curves.png").stat().st_size > 0


def test_landmark_sensing_includes_exactly_the_sight_radius_and_the_fov_edge():
    """Observer at (-1.5, 0) facing +x (3 m sight, 180° FOV): A exactly 3 m ahead, B exactly abeam on its left,
    C 1 mm behind abeam on its right. The other robots face the wall near the corners."""
    poses = [(-1.5, 0.0, 0.0), (1.7, 1.2, 0.0), (1.7, -1.2, 0.0)]
    env = _scene(poses, [(1.5, 0.0), (-1.5, 1.0), (-1.501, -1.0)])
    assert get_unit("trooper").sight_radius == 3.0
    assert env.observe()["entity_mask"][0, 0, 2:].tolist() == [True, True, False]


@pytest.mark.parametrize("pillar, expected", [(True, [False, False, False]), (False, [True, False, False])])
def test_the_only_landmark_within_sight_is_still_checked_for_occlusion(pillar, expected):
    """Of all robot-landmark pairs only observer 0 -> A (2 m ahead) is within sight and FOV; a pillar between them
    hides A. B and C lie behind observer 0, and the other robots face the wall near the corners."""
    poses = [(-1.5, 0.0, 0.0), (1.7, 1.2, 0.0), (1.7, -1.2, 0.0)]
    obstacles = ({"kind": "cylinder", "x": -0.5, "y": 0.0, "size": [0.15]},) if pillar else ()
    env = _scene(poses, [(0.5, 0.0), (-1.9, 0.8), (-1.9, -0.8)], obstacles=obstacles)
    mask = env.observe()["entity_mask"]
    assert mask[0, 0, 2:].tolist() == expected
    assert not mask[0, 1:, 2:].any()


def test_no_landmark_within_anyones_sight_leaves_every_landmark_row_unsensed():
    poses = [(-1.5, 0.0, 0.0), (1.7, 1.2, 0.0), (1.7, -1.2, 0.0)]
    env = _scene(poses, [(-1.9, 0.0), (-1.9, 0.8), (-1.9, -0.8)])
    obs = env.observe()
    assert not obs["entity_mask"][..., 2:].any() and not obs["entities"][:, :, 2:].any()


def test_a_landmarks_row_holds_its_body_frame_offset_distance_and_closing_velocity():
    """Observer at (-1, -1) heading +y, landmark A 1.2 m ahead and 0.6 m to its left: rows are in the observer's
    frame, scaled by its 3 m sight. Driving straight ahead, A closes at the observer's speed."""
    poses = [(-1.0, -1.0, math.pi / 2), (1.7, 1.2, 0.0), (1.7, -1.2, 0.0)]
    env = _scene(poses, [(-1.6, 0.2), (1.9, 0.0), (1.9, -0.5)])
    row = env.observe()["entities"][0, 0, 2]
    cols = [_col(env, c) for c in ("rel_x", "rel_y", "dist", "rel_vx", "rel_vy", "team_landmark", "alive")]
    np.testing.assert_allclose(row[cols], [0.4, 0.2, math.hypot(0.4, 0.2), 0.0, 0.0, 1.0, 1.0], atol=1e-6)
    for _ in range(6):
        env.step(np.array([[[1.0, 1.0], [0.0, 0.0], [0.0, 0.0]]]), np.zeros((1, 3), dtype=np.int64))
    x, y, yaw = env.robot_poses()[0, 0]
    vx, vy = env.world.robot_velocities()[0, 0, :2]
    forward, left = math.cos(yaw) * vx + math.sin(yaw) * vy, -math.sin(yaw) * vx + math.cos(yaw) * vy
    assert forward > 0.3  # it is moving
    row = env.observe()["entities"][0, 0, 2]
    np.testing.assert_allclose(row[[_col(env, "rel_vx"), _col(env, "rel_vy")]], [-forward, -left], atol=1e-5)
    dx, dy = -1.6 - x, 0.2 - y
    np.testing.assert_allclose(row[[_col(env, "rel_x"), _col(env, "rel_y")]],
                               [(math.cos(yaw) * dx + math.sin(yaw) * dy) / 3.0,
                                (-math.sin(yaw) * dx + math.cos(yaw) * dy) / 3.0], atol=1e-5)
