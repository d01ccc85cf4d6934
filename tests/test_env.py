"""Arena environment: API conformance, seeding, sensing, engagement, faults and bad input."""

from __future__ import annotations

import math

import numpy as np
import pytest
from pettingzoo.test import parallel_api_test

import hgap_mj
from nets_helpers import tree_equal
from hgap_mj.arrays import host, on_host
from hgap_mj.env import VecEnv, load_task
from hgap_mj.sim import get_unit

TASKS = hgap_mj.list_tasks()


@pytest.mark.parametrize("task", TASKS)
def test_parallel_api(task):
    parallel_api_test(hgap_mj.make_env(task), num_cycles=60)


@pytest.mark.parametrize("task", TASKS)
def test_every_task_resets_and_steps_finite(task):
    env = hgap_mj.make_vec_env(task, 2, seed=0)
    obs, _ = env.reset(0)
    names = env.feature_names()
    assert obs["own"].shape == (2, env.num_agents, len(names["own"]))
    assert obs["entities"].shape == (2, env.num_agents, env.num_entities, len(names["entities"]))
    for _ in range(20):
        move, engage = env.team_actions(0, "random")
        obs, reward, term, trunc, info = env.step(move, engage)
        assert all(np.isfinite(v).all() for v in obs.values() if v.dtype != bool)
        assert np.isfinite(reward).all()


def _rollout(task: str, seed: int, steps: int = 300, backend: dict | None = None):
    env = hgap_mj.make_vec_env(task, 2, seed=seed, sim=backend or {})
    obs, _ = env.reset(seed)
    trace = [on_host(obs)]
    for _ in range(steps):
        move, engage = env.team_actions(0, "random")
        obs, reward, term, trunc, info = env.step(move, engage)
        trace.append(on_host((obs, reward, term, trunc, {k: v for k, v in info.items() if not isinstance(v, dict)})))
    return trace


def test_same_seed_same_300_steps(backend):
    assert tree_equal(_rollout("arena_hetero_5v5", 7, backend=backend), _rollout("arena_hetero_5v5", 7, backend=backend))


@pytest.mark.parametrize("task", ["arena_5v5", "arena_hetero_5v5", "spread_6"])
def test_set_state_of_get_state_continues_bit_identically(task, backend):
    """get_state after 37 steps, then 200 more steps with episodes ending and resetting in between: a fresh env
    (stepped elsewhere first) given that state reproduces them bit for bit (scripted opponents hold decisions)."""
    def run(env, steps, seed):
        rng, out = np.random.default_rng(seed), []
        for _ in range(steps):
            move = rng.uniform(-1, 1, (env.num_envs, env.num_agents, 2))
            engage = rng.integers(0, env.num_entities + 1, (env.num_envs, env.num_agents))
            obs, reward, term, trunc, info = env.step(move, engage)
            out.append(on_host((obs, reward, term, trunc, {k: v for k, v in info.items() if not isinstance(v, dict)},
                                env.state()["entities"])))
        return out

    a = hgap_mj.make_vec_env(task, 4, seed=3, episode_limit=60, sim=backend)
    a.reset(seed=3)
    run(a, 37, 1)
    state = a.get_state()
    ref = run(a, 200, 2)
    assert sum(int(r[4]["episode_done"].sum()) for r in ref) >= 8, "episodes must end and reset in between"
    b = hgap_mj.make_vec_env(task, 4, seed=99, episode_limit=60, sim=backend)
    b.reset(seed=5)
    run(b, 11, 7)
    b.set_state(state)
    assert tree_equal(run(b, 200, 2), ref)
    with pytest.raises(ValueError, match="expected shape"):
        hgap_mj.make_vec_env(task, 3, seed=0, episode_limit=60, sim=backend).set_state(state)


def test_different_seed_different_spawns():
    a = hgap_mj.make_vec_env("arena_hetero_5v5", 2, seed=1)
    b = hgap_mj.make_vec_env("arena_hetero_5v5", 2, seed=2)
    a.reset(1)
    b.reset(2)
    assert not np.allclose(a.robot_poses(), b.robot_poses())
    assert not np.array_equal(a.units, b.units)  # unit mixes are redrawn from the seed too


# ---------------------------------------------------------------- sensing
def _scene(learners, opponents, poses, backend=None, **overrides) -> VecEnv:
    task = load_task("arena_5v5", learner_units=learners, opponent_units=opponents, opponent="static",
                     sim=backend or {}, **overrides)
    env = VecEnv(task, 1, 1)
    env.reset(0)
    env.reset_to(np.asarray(poses, float)[None])
    return env


def test_sight_radius_fov_and_occlusion(backend):
    # observer at the origin facing +x; A in front and in range, B behind (outside the 180° FOV),
    # C in range but behind the pillar, D in front but beyond the 3 m sight radius.
    poses = [(-2.0, 0.0, 0.0), (-1.0, 0.0, 0.0), (-3.5, 0.0, 0.0), (-2.0, 1.8, 0.0), (1.3, 0.0, 0.0)]
    env = _scene(("trooper", "trooper"), ("trooper", "trooper", "trooper"), poses, backend,
                 obstacles=({"kind": "cylinder", "x": -2.0, "y": 0.9, "size": [0.3]},))
    mask = host(env.observe()["entity_mask"])[0, 0]  # slots: ally A, enemies B, C, D
    assert mask.tolist() == [True, False, False, False]


def test_masked_rows_are_zero_and_sensed_rows_follow_body_frame(backend):
    env = _scene(("trooper",), ("trooper", "trooper"), [(0.0, 0.0, 0.0), (1.0, 0.5, 0.3), (-2.0, 0.0, 0.0)], backend)
    obs = on_host(env.observe())
    cols = env.feature_names()["entities"]
    assert obs["entity_mask"][0, 0].tolist() == [True, False]
    assert not obs["entities"][0, 0, 1].any()
    sight = get_unit("trooper").sight_radius
    row = obs["entities"][0, 0, 0]
    np.testing.assert_allclose(row[[cols.index("rel_x"), cols.index("rel_y")]], np.array([1.0, 0.5]) / sight, atol=2e-3)
    np.testing.assert_allclose(row[cols.index("rel_sin_heading")], math.sin(0.3), atol=2e-3)
    # rotate the observer by +90°: the target now lies to its right (negative body y) and ahead
    yaw = math.pi / 2
    env.reset_to(np.array([[(0.0, 0.0, yaw), (1.0, 0.5, 0.3), (-2.0, 0.0, 0.0)]]))
    row = host(env.observe()["entities"])[0, 0, 0]
    c, s = math.cos(yaw), math.sin(yaw)
    expected = np.array([c * 1.0 + s * 0.5, -s * 1.0 + c * 0.5]) / sight
    np.testing.assert_allclose(row[[cols.index("rel_x"), cols.index("rel_y")]], expected, atol=2e-3)
    np.testing.assert_allclose(row[cols.index("rel_sin_heading")], math.sin(0.3 - yaw), atol=2e-3)
    # move the observer 0.5 m forward along its heading: the target's body-frame x shrinks by 0.5
    env.reset_to(np.array([[(0.0, 0.5, yaw), (1.0, 0.5, 0.3), (-2.0, 0.0, 0.0)]]))
    row2 = host(env.observe()["entities"])[0, 0, 0]
    np.testing.assert_allclose(row2[cols.index("rel_x")] * sight, expected[0] * sight - 0.5, atol=2e-3)


def test_lidar_sees_walls(backend):
    env = _scene(("trooper",), ("trooper",), [(0.0, 0.0, 0.0), (-3.0, 2.0, 0.0)], backend, lidar_rays=4, lidar_range=5.0)
    lidar = host(env.observe()["own"])[0, 0, -4:]
    # rays ahead (+x), left (+y), behind, right: walls at 4, 3, 4, 3 m, minus the sensor's offset of 0
    np.testing.assert_allclose(lidar * 5.0, [4.0, 3.0, 4.0, 3.0], atol=0.02)


# ------------------------------------------------------------- engagement
def _engage_scene(shooter=(0.0, 0.0, 0.0), target=(1.5, 0.0, 0.0), shooter_unit="trooper", target_team=1, **kw):
    """Shooter is learner 0; the target is an enemy (team 1) or an ally (team 0); a far enemy pads the teams."""
    far = (-3.5, -2.5, 0.0)
    if target_team == 1:
        env = _scene((shooter_unit,), ("trooper", "trooper"), [shooter, target, far], **kw)
    else:
        env = _scene((shooter_unit, "trooper"), ("trooper",), [shooter, target, far], **kw)
    return env


def test_engageable_in_the_open(backend):
    env = _engage_scene(backend=backend)
    assert env.observe()["engage_mask"][0, 0].tolist() == [True, True, False]


@pytest.mark.parametrize(
    "change",
    ["dead", "unsensed", "range", "arc", "cooldown", "blocked"],
)
def test_each_condition_alone_blocks(change, backend):
    kw = {}
    target = (1.5, 0.0, 0.0)
    if change == "range":
        target = (2.3, 0.0, 0.0)  # sensed (3 m sight) but beyond the 2 m weapon range
    if change == "arc":
        target = (1.0, 0.9, 0.0)  # 42° off the heading: inside the FOV, outside the ±30° arc
    if change == "unsensed":
        kw["fov_deg"] = 10.0
        target = (1.0, 0.3, 0.0)  # in range and inside the 60° arc but outside a 10° FOV
    if change == "blocked":
        kw["obstacles"] = ({"kind": "box", "x": 0.75, "y": 0.0, "size": [0.05, 0.3]},)
    env = _engage_scene(backend=backend, target=target, **kw)
    if change == "dead":
        env.health[0, 1] = 0.0
        env.world.disable(np.array([[False, True, False]]))
    if change == "cooldown":
        env.scenario.cooldown_left[0, 0] = 0.3
    assert not env.observe()["engage_mask"][0, 0, 1]
    if change in ("dead", "cooldown"):  # the same scene without the change is engageable
        return
    assert env.observe()["entity_mask"][0, 0, 0] == (change in ("range", "arc"))


def test_damage_cooldown_and_kill_make_a_wreck(backend):
    env = _engage_scene(backend=backend)
    unit = get_unit("trooper")
    move = np.zeros((1, 1, 2))
    _, reward, *_ , info = env.step(move, np.array([[1]]))
    assert env.health[0, 1] == unit.health - unit.damage
    assert info["engaged"][0, 0] and reward[0, 0] > 0
    _, _, _, _, info = env.step(move, np.array([[1]]))  # cooldown not ready: ignored and counted
    assert env.health[0, 1] == unit.health - unit.damage
    assert info["invalid_engagements"][0, 0] == 1
    for _ in range(200):  # keep firing whenever the mask allows, until the target dies
        obs = env.observe()
        env.step(move, np.array([[1]]) if obs["engage_mask"][0, 0, 1] else np.array([[0]]))
        if not env.alive[0, 1]:
            break
    assert env.health[0, 1] == 0 and env.world.disabled[0, 1]
    assert env.observe()["entities"][0, 0, 0, env.feature_names()["entities"].index("alive")] == 0


def test_medic_heals_damaged_ally_only():
    env = _engage_scene(shooter_unit="medic", target_team=0)
    assert not env.observe()["engage_mask"][0, 0, 1]  # full-health ally: nothing to heal
    env.health[0, 1] = 50.0
    assert env.observe()["engage_mask"][0, 0, 1]
    env.step(np.zeros((1, 2, 2)), np.array([[1, 0]]))
    assert env.health[0, 1] == 50.0 + get_unit("medic").damage


# ---------------------------------------------------------------- faults
def test_blow_up_resets_only_that_arena(backend):
    env = hgap_mj.make_vec_env("arena_5v5", 3, seed=0, opponent="static", sim=backend)
    ref = hgap_mj.make_vec_env("arena_5v5", 3, seed=0, opponent="static", sim=backend)
    env.reset(0)
    ref.reset(0)
    move = np.full((3, 5, 2), 0.5)
    engage = np.zeros((3, 5), dtype=np.int64)
    for _ in range(5):
        env.step(move, engage)
        ref.step(move, engage)
    if backend["backend"] == "batch":  # inject a blow-up in arena 1
        env.world.batch.bind("qvel")[1, 0] = np.nan
    else:
        qvel = env.world.data.qvel.numpy()
        qvel[1, 0] = np.nan
        env.world.data.qvel.assign(qvel)
    _, _, term, trunc, info = env.step(move, engage)
    _, _, _, _, _ = ref.step(move, engage)
    assert info["physics_faults"].tolist() == [False, True, False]
    assert trunc[1].all() and not term[1].any() and not trunc[[0, 2]].any()
    assert env.steps[1] == 0  # reset
    np.testing.assert_array_equal(host(env.robot_poses())[[0, 2]], host(ref.robot_poses())[[0, 2]])


# ------------------------------------------------------------- bad input
@pytest.mark.parametrize(
    "move, engage, match",
    [
        (np.full((2, 5, 2), np.nan), np.zeros((2, 5), int), "NaN or inf"),
        (np.full((2, 5, 2), np.inf), np.zeros((2, 5), int), "NaN or inf"),
        (np.zeros((2, 4, 2)), np.zeros((2, 5), int), r"move: expected shape \(2, 5, 2\) \(arenas, agents, wheels\)"),
        (np.zeros((2, 5, 2)), np.zeros((2, 4), int), r"engage: expected shape \(2, 5\) \(arenas, agents\)"),
        (np.full((2, 5, 2), 2.0), np.zeros((2, 5), int), r"\[-1, 1\]"),
        (np.zeros((2, 5, 2)), np.full((2, 5), 10), r"\[0, 9\]"),
        (np.zeros((2, 5, 2)), np.full((2, 5), -1), r"\[0, 9\]"),
    ],
)
def test_bad_actions_raise_and_keep_state(move, engage, match):
    env = hgap_mj.make_vec_env("arena_5v5", 2, seed=0)
    env.reset(0)
    before = env.world.batch.state.copy(), env.health.copy(), env.steps.copy()
    with pytest.raises(ValueError, match=match):
        env.step(move, engage)
    assert np.array_equal(before[0], env.world.batch.state)
    assert np.array_equal(before[1], env.health) and np.array_equal(before[2], env.steps)


def test_parallel_env_rejects_missing_agents():
    env = hgap_mj.make_env("arena_3v3")
    env.reset(seed=0)
    actions = {a: {"move": np.zeros(2), "engage": 0} for a in env.agents[:-1]}
    with pytest.raises(ValueError, match="missing"):
        env.step(actions)


def test_masked_engage_is_ignored_and_counted():
    env = hgap_mj.make_vec_env("arena_5v5", 1, seed=0)
    obs, _ = env.reset(0)
    assert not obs["engage_mask"][0, 0, 9]  # enemies start out of range
    _, _, _, _, info = env.step(np.zeros((1, 5, 2)), np.array([[9, 0, 0, 0, 0]]))
    assert info["invalid_engagements"][0].tolist() == [1, 0, 0, 0, 0]
    assert (env.health == env.stats.max_health).all()


def test_unknown_task_and_key_list_valid_choices():
    with pytest.raises(ValueError, match="available tasks: arena_3v3"):
        hgap_mj.make_env("arena_99v99")
    with pytest.raises(ValueError, match="valid keys: .*sight_radius"):
        hgap_mj.make_env("arena_5v5", sight_radus=3.0)
    with pytest.raises(ValueError, match="opponent"):
        hgap_mj.make_env("arena_5v5", opponent="genius")
    env = hgap_mj.make_env("arena_5v5", sight_radius=1.0)
    assert env.vec.stats.sight.max() == 1.0


# ------------------------------------------------------- opponent strength
def _play(controller: str, episodes: int, **overrides) -> tuple[float, float]:
    env = hgap_mj.make_vec_env("arena_5v5", episodes, seed=1, **overrides)
    env.reset(1)
    done = np.zeros(episodes, bool)
    won = np.zeros(episodes, bool)
    while not done.all():
        move, engage = env.team_actions(0, controller)
        *_, info = env.step(move, engage)
        new = info["episode_done"] & ~done
        won |= new & info["battle_won"]
        done |= new
    return won.mean(), 1.0 - won.mean()


@pytest.mark.slow
def test_scripted_beats_random():
    learner_wins, _ = _play("random", 50)
    assert learner_wins <= 0.10  # the scripted opponent wins >= 90%


@pytest.mark.slow
def test_scripted_mirror_is_even():
    wins, _ = _play("scripted", 100, opponent_difficulty="hard")  # hard: no reaction delay, as the learner side
    assert 0.40 <= wins <= 0.60, wins


def test_a_perfect_episode_never_exceeds_the_reward_scale():
    """Scripted learners against a static hetero team with medics: returns stay within reward_scale."""
    env = hgap_mj.make_vec_env("arena_hetero_5v5", 16, seed=3, opponent="random")
    env.reset(3)
    returns = []
    for _ in range(400):
        move, engage = env.team_actions(0, "scripted")
        *_, info = env.step(move, engage)
        returns += info["episode_return"][info["episode_done"]].tolist()
    assert returns and max(returns) <= env.task.rules.reward_scale + 1e-6


def test_final_state_matches_final_obs(backend):
    env = hgap_mj.make_vec_env("arena_3v3", 2, seed=0, episode_limit=3, sim=backend)
    env.reset(0)
    for _ in range(3):
        *_, info = env.step(np.full((2, 3, 2), 0.5), np.zeros((2, 3), dtype=np.int64))
    info = on_host(info)
    assert info["episode_done"].all()
    np.testing.assert_array_equal(info["final_state"]["own"], info["final_obs"]["own"])
    assert not np.array_equal(info["final_obs"]["own"], host(env.observe()["own"]))  # the arenas were reset


def test_auto_reset_observes_only_the_reset_arenas_and_equals_observing_all():
    """On a step where arenas end, only those are observed again after their reset: the returned observation,
    the state and the controllers' inputs equal a full observation of every arena. Episodes that reach the limit
    end mid-fight, so the final and the fresh engage masks differ."""
    env = hgap_mj.make_vec_env("arena_3v3", 6, seed=1, episode_limit=150)
    env.reset(1)
    partial = stale_mask = 0
    for _ in range(300):
        obs, *_, info = env.step(*env.team_actions(0, "scripted"))
        done = info["episode_done"]
        if not done.any():
            continue
        partial += not done.all()
        kept = {"obs": obs, "state": env.state(), "seen": env._seen.copy(), "mask": env._mask.copy(),
                "health": env._health_frac.copy()}
        full = env.observe()
        assert tree_equal(kept, {"obs": full, "state": env.state(), "seen": env._seen, "mask": env._mask,
                                 "health": env._health_frac})
        np.testing.assert_array_equal(info["final_obs"]["own"][~done], obs["own"][~done])
        assert not np.array_equal(info["final_obs"]["own"][done], obs["own"][done])
        stale_mask += (info["final_obs"]["engage_mask"][done] != obs["engage_mask"][done]).any()
    assert partial >= 2 and stale_mask


def test_auto_reset_gives_the_opponents_the_new_episodes_engage_masks(backend):
    """Face to face at 1 m, the (static) opponent may shoot; the episode truncates after one step and the arena
    restarts with the teams apart: the opponent's engage mask is the new episode's, not the last one's."""
    env = _scene(("trooper",), ("trooper",), [(0.0, 0.0, 0.0), (1.0, 0.0, math.pi)], backend, episode_limit=1)
    assert env._mask[0, 1, 1]  # the opponent could shoot the learner
    *_, info = env.step(np.zeros((1, 1, 2)), np.zeros((1, 1), dtype=np.int64))
    assert info["episode_done"][0] and info["final_obs"]["engage_mask"][0, 0, 1]
    fresh = host(env._mask).copy()
    env.observe()
    np.testing.assert_array_equal(fresh, host(env._mask))
    assert not fresh[0, 1, 1]  # the new layout puts the teams out of each other's reach


@pytest.mark.parametrize("task, overrides", [
    ("arena_hetero_5v5", {}), ("arena_5v5_fullinfo", {}), ("arena_3v3", {"lidar_rays": 8}), ("spread_6", {}),
])
def test_observing_some_arenas_writes_what_observing_all_gives(task, overrides):
    """observe(arenas) (the path after an auto-reset) recomputes those arenas alone, rays and landmarks included,
    and writes into the last observation exactly what a full observe() gives; the other arenas are untouched."""
    env = hgap_mj.make_vec_env(task, 4, seed=2, **overrides)
    env.reset(2)
    for _ in range(30):
        env.step(*env.team_actions(0, "random"))
    full = {k: v.copy() for k, v in env.observe().items()}
    inner = {"seen": env._seen.copy(), "mask": env._mask.copy(), "rows": env._state_rows.copy()}
    some = np.array([1, 3])
    for v in (*env._obs.values(), env._seen, env._mask, env._state_rows):
        v[some] = 0 if v.dtype == bool else -7.0  # what a stale observation would leave
    obs = env.observe(some)
    assert tree_equal(obs, full)
    assert tree_equal({"seen": env._seen, "mask": env._mask, "rows": env._state_rows}, inner)


@pytest.mark.parametrize("task", ["arena_5v5", "arena_hetero_5v5", "arena_5v5_obstacles"])
def test_sight_rays_skipped_only_where_nothing_can_block(task):
    """Without obstacles only wrecks can block a line of sight (the wall planes enclose every sensor), so arenas
    without a wreck cast no sight rays, and the rays cast skip the walls. Along scripted fights that make wrecks,
    every observation, sensing matrix and engage mask equals that of a twin env that casts every ray in every
    arena against every sight-blocking geom."""
    envs = [hgap_mj.make_vec_env(task, 6, seed=3, episode_limit=120) for _ in range(2)]
    envs[1].world._fixed_occluders = True  # the twin casts everywhere
    assert envs[0].world._fixed_occluders == bool(load_task(task).obstacles)
    for env in envs:
        env.reset(3)
    some_wrecked = some_clear = 0
    for _ in range(240):
        for env in envs:  # each env draws its own controllers' noise
            env.step(*env.team_actions(0, "scripted"))
        wrecked = envs[0].world.disabled.any(axis=1)
        some_wrecked += wrecked.any()
        some_clear += (~wrecked).any()
        assert tree_equal({"obs": envs[0]._obs, "seen": envs[0]._seen, "mask": envs[0]._mask},
                          {"obs": envs[1]._obs, "seen": envs[1]._seen, "mask": envs[1]._mask})
    assert some_clear and some_wrecked


def test_set_state_into_a_fresh_env_restores_the_unit_mix():
    """A fresh env (never reset: its world has the preset's units) given another env's state continues that env's
    episode, with that state's unit types (masses, speeds), bit for bit."""
    a = hgap_mj.make_vec_env("arena_hetero_5v5", 2, seed=4)
    a.reset(4)
    for _ in range(20):
        a.step(*a.team_actions(0, "random"))
    b = hgap_mj.make_vec_env("arena_hetero_5v5", 2, seed=99)
    assert not np.array_equal(a.world.units, b.world.units)
    b.set_state(a.get_state())
    rng = np.random.default_rng(0)
    for _ in range(40):
        move = rng.uniform(-1, 1, (2, a.num_agents, 2))
        engage = np.zeros((2, a.num_agents), dtype=np.int64)
        assert tree_equal(a.step(move, engage)[:4], b.step(move, engage)[:4])


def test_parallel_env_reset_infos_are_a_fresh_episodes_figures_with_the_keys_of_step_infos():
    """Before any step the episode has no result, no deaths, no return and no length; the keys and types are those
    every step returns (TorchRL builds its info spec from the reset's infos)."""
    env = hgap_mj.make_env("arena_3v3")
    _, infos = env.reset(seed=0)
    fresh = {"invalid_engagements": 0, "battle_won": False, "dead_allies": 0, "dead_enemies": 0,
             "episode_return": 0.0, "episode_length": 0}
    assert all(infos[a] == fresh for a in env.agents)
    _, _, _, _, step_infos = env.step({a: {"move": np.zeros(2), "engage": 0} for a in env.agents})
    for a in env.agents:
        assert {k: type(v) for k, v in step_infos[a].items()} == {k: type(v) for k, v in infos[a].items()}


def test_team_actions_default_to_the_scripted_controller_and_state_masks_are_boolean():
    env = hgap_mj.make_vec_env("arena_3v3", 2, seed=0, opponent_difficulty="hard")  # hard: no aim noise
    env.reset(0)
    for a, b in zip(env.team_actions(1), env.team_actions(1, "scripted")):
        np.testing.assert_array_equal(a, b)
    assert env.state()["entity_mask"].dtype == bool and env.state()["entity_mask"].all()


def _world_members() -> set[str]:
    from hgap_mj.sim.interface import World

    return {n for n in dir(World) if not n.startswith("_")} | set(World.__annotations__)


class _InterfaceOnly:
    """A world that answers only the members of the World protocol, to show what VecEnv relies on."""

    def __init__(self, world):
        self._world = world

    def __getattr__(self, name):
        if name not in _world_members():
            raise AttributeError(f"VecEnv used world.{name}, which is not part of hgap_mj.sim.interface.World")
        return getattr(self._world, name)


@pytest.mark.parametrize("task, overrides", [("arena_hetero_5v5", {}), ("arena_5v5_obstacles", {"lidar_rays": 4}),
                                             ("spread_3", {"lidar_rays": 4})])
def test_vec_env_uses_only_the_world_interface(task, overrides, backend, monkeypatch):
    """Any backend that implements World runs the env: battles, unit mixes, lidar, landmarks, resets, state."""
    import hgap_mj.env.vec_env as vec_env

    make = vec_env.make_world
    monkeypatch.setattr(vec_env, "make_world", lambda *a, **k: _InterfaceOnly(make(*a, **k)))
    env = hgap_mj.make_vec_env(task, 4, seed=0, episode_limit=15, sim=backend, **overrides)
    assert isinstance(env.world, _InterfaceOnly)
    env.reset(0)
    for _ in range(40):  # two auto-resets of every arena
        env.step(*env.team_actions(0, "scripted"))
    env.set_state(env.get_state())


def test_each_backend_implements_the_world_interface(backend):
    import inspect

    from hgap_mj.sim.interface import World

    world = hgap_mj.make_vec_env("arena_3v3", 2, seed=0, sim=backend).world
    for name in _world_members() - set(World.__annotations__):
        want, have = getattr(World, name), getattr(type(world), name)
        if callable(want):
            assert list(inspect.signature(have).parameters) == list(inspect.signature(want).parameters), name
    assert all(hasattr(world, n) for n in World.__annotations__)
