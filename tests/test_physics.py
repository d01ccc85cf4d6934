"""Physics of the wheeled robot and the batched world (issue: foundation)."""

from __future__ import annotations

import dataclasses
import math
import re

import mujoco
import numpy as np
import pytest

from hgap_mj.arrays import host
from hgap_mj.sim import ArenaSpec, BatchedWorld, Obstacle, RobotSpec, SimConfig, World, build_arena, get_unit, make_world
from hgap_mj.sim.units import WHEEL_RADIUS

SIM = SimConfig()


def world(robots, num_envs=1, obstacles=(), size=(12.0, 12.0), nthread=1, backend=None) -> World:
    spec = ArenaSpec(size[0], size[1], tuple(robots), tuple(obstacles))
    return make_world(build_arena(spec, SIM), num_envs, SIM, nthread, **(backend or {}))


def drive(w: World, command, seconds: float) -> list[np.ndarray]:
    cmd = np.broadcast_to(np.asarray(command, float), (w.num_envs, w.num_robots, 2))
    poses = []
    for _ in range(round(seconds / SIM.control_dt)):
        w.step(cmd)
        poses.append(host(w.robot_poses()).copy())
    return poses


def test_drives_straight_at_wheel_speed(backend):
    w = world([RobotSpec(0, "trooper", -5.0, 0.0, 0.0)], backend=backend)
    poses = np.array(drive(w, [1, 1], 8.0))[:, 0, 0]
    spin_up = round(1.0 / SIM.control_dt)
    dist = poses[-1, 0] - poses[spin_up, 0]
    speed = dist / ((len(poses) - 1 - spin_up) * SIM.control_dt)
    expected = WHEEL_RADIUS * get_unit("trooper").top_wheel_speed
    assert abs(speed - expected) / expected < 0.05, (speed, expected)
    assert abs(poses[-1, 1] - poses[0, 1]) < 0.02 * (poses[-1, 0] - poses[0, 0])
    assert np.all(host(w.robot_up()) > 0.99)


def test_turns_in_place(backend):
    w = world([RobotSpec(0, "trooper", 0.0, 0.0, 0.0)], backend=backend)
    poses = np.array(drive(w, [-1, 1], 4.0))[:, 0, 0]
    spin_up = round(1.0 / SIM.control_dt)
    yaw = np.unwrap(poses[:, 2])
    rate = (yaw[-1] - yaw[spin_up]) / ((len(poses) - 1 - spin_up) * SIM.control_dt)
    unit = get_unit("trooper")
    track = 2 * w.arena.model.body("r0/wheel_left").pos[1]
    expected = 2 * WHEEL_RADIUS * unit.top_wheel_speed / track
    assert abs(rate - expected) / expected < 0.10, (rate, expected)
    assert np.hypot(*poses[-1, :2]) < 0.05


@pytest.mark.parametrize("unit", ["trooper", "scout", "tank"])
def test_top_speed_and_hard_braking_stay_stable(unit, backend):
    w = world([RobotSpec(0, unit, -5.0, 0.0, 0.0)], backend=backend)
    drive(w, [1, 1], 3.0)
    heights = []
    for cmd in ([-1, -1], [0, 0], [1, 1], [0, 0]):  # reverse hard, brake, sprint, brake
        for _ in range(round(1.0 / SIM.control_dt)):
            w.step(np.broadcast_to(np.asarray(cmd, float), (1, 1, 2)))
            heights.append(host(w.robot_heights())[0, 0])
            assert host(w.robot_up())[0, 0] > 0.98  # no tipping
    assert np.ptp(heights) < 0.002  # no bounce or jitter beyond 2 mm


def test_wall_stops_robot_upright(backend):
    w = world([RobotSpec(0, "scout", 0.0, 0.0, 0.0)], size=(4.0, 4.0), backend=backend)
    radius = get_unit("scout").chassis_radius
    for _ in range(round(8.0 / SIM.control_dt)):
        w.step(np.ones((1, 1, 2)))
        assert host(w.robot_poses())[0, 0, 0] + radius < 2.0 + 0.01  # never through the east wall
    assert host(w.robot_poses())[0, 0, 0] + radius > 2.0 - 0.02  # it reached the wall
    assert host(w.robot_up())[0, 0] > 0.98


def test_head_on_collision_does_not_interpenetrate(backend):
    w = world([RobotSpec(0, "trooper", -1.0, 0.0, 0.0), RobotSpec(1, "trooper", 1.0, 0.0, math.pi)], backend=backend)
    radius = get_unit("trooper").chassis_radius
    gaps = []
    for _ in range(round(6.0 / SIM.control_dt)):
        w.step(np.ones((1, 2, 2)))
        p = host(w.robot_poses())[0]
        gaps.append(np.hypot(*(p[0, :2] - p[1, :2])) - 2 * radius)
    assert min(gaps) > -0.01, min(gaps)
    assert gaps[-1] < 0.02  # they met and are pushing
    assert np.all(host(w.robot_up()) > 0.98)


def test_wreck_resists_gentle_push_and_blocks_rays(backend):
    w = world([
        RobotSpec(0, "trooper", -1.0, 0.0, 0.0),  # pusher
        RobotSpec(1, "trooper", 0.0, 0.0, 0.0),  # wreck
        RobotSpec(0, "trooper", 1.5, 0.0, math.pi),  # observer beyond the wreck
    ], backend=backend)
    assert w.line_of_sight(np.array([2]), np.array([0]))[0, 0]  # living robots do not block sight
    w.disable(np.array([[False, True, False]]))
    assert not w.line_of_sight(np.array([2]), np.array([0]))[0, 0]
    assert w.line_of_sight(np.array([2]), np.array([1]))[0, 0]  # the wreck itself is seen
    start = host(w.robot_poses())[0, 1].copy()
    cmd = np.zeros((1, 3, 2))
    cmd[0, 0] = 0.3
    for _ in range(round(6.0 / SIM.control_dt)):
        w.step(cmd)
    p = host(w.robot_poses())[0]
    assert p[0, 0] > -0.5  # the pusher reached the wreck
    assert np.hypot(*(p[1, :2] - start[:2])) < 0.02
    assert abs(p[1, 2] - start[2]) < 0.05


def _random_commands(seed: int, steps: int, shape) -> np.ndarray:
    return np.random.default_rng(seed).uniform(-1, 1, (steps, *shape))


def _5v5(num_envs: int, nthread: int, backend: dict | None = None) -> World:
    robots = [RobotSpec(t, "trooper", -2.0 if t == 0 else 2.0, -2.0 + i, 0.0 if t == 0 else math.pi)
              for t in (0, 1) for i in range(5)]
    return make_world(build_arena(ArenaSpec(8.0, 6.0, tuple(robots)), SIM), num_envs, SIM, nthread, **(backend or {}))


def test_determinism_across_runs_and_threads():
    cmds = _random_commands(0, 500, (4, 10, 2))
    finals = []
    for nthread in (1, 2, 2):
        w = _5v5(4, nthread)
        for c in cmds:
            w.step(c)
        finals.append(host(w.robot_poses()).copy())
    assert np.array_equal(finals[0], finals[1]) and np.array_equal(finals[1], finals[2])


def test_reset_mid_batch_leaves_other_arenas_unchanged(backend):
    cmds = _random_commands(1, 200, (3, 10, 2))
    ref, w = _5v5(3, 2, backend), _5v5(3, 2, backend)
    for t, c in enumerate(cmds):
        ref.step(c)
        w.step(c)
        if t == 100:
            w.reset(np.array([1]))
    assert np.array_equal(host(ref.robot_poses())[[0, 2]], host(w.robot_poses())[[0, 2]])
    assert not np.array_equal(host(ref.robot_poses())[1], host(w.robot_poses())[1])
    # a reset arena replays bit-exactly from spawn
    fresh = _5v5(3, 2, backend)
    for c in cmds[101:]:
        fresh.step(c)
    assert np.array_equal(host(fresh.robot_poses())[1], host(w.robot_poses())[1])


def test_batch_ray_agrees_with_mj_ray():
    rng = np.random.default_rng(3)
    obstacles = [Obstacle("cylinder", 0.0, 0.0, (0.5,)), Obstacle("box", 2.0, 1.5, (0.6, 0.3), yaw=0.4),
                 Obstacle("box", -2.0, -1.5, (0.3, 0.8))]
    spots = []
    while len(spots) < 8:
        p = rng.uniform(-4.5, 4.5, 2)
        if all(o.clearance(*p) > 0.25 for o in obstacles) and all(np.hypot(*(p - q)) > 0.35 for q in spots):
            spots.append(p)
    w = world([RobotSpec(0, "trooper", *p) for p in spots], obstacles=obstacles, size=(10.0, 10.0))
    w.disable(np.array([[False] * 6 + [True, True]]))  # wrecks block too
    pairs = np.array([(i, j) for i in range(8) for j in range(8) if i != j])
    fast = w.line_of_sight(pairs[:, 0], pairs[:, 1])[0]
    model = w.arena.model
    for g in w.arena.chassis_geom[6:]:
        model.geom_group[g] = 0  # the same wrecks, in a plain MjModel
    data = w.batch.get_data(0)
    mujoco.mj_forward(model, data)
    sensors = w.sensor_positions()[0]
    groups = np.zeros(6, np.uint8)
    groups[0] = 1
    geomid = np.zeros(1, np.int32)
    for k, (i, j) in enumerate(pairs):
        vec = sensors[j] - sensors[i]
        d = mujoco.mj_ray(model, data, sensors[i], vec, groups, 1, int(w.arena.chassis_body[i]), geomid)
        slow = not (0 <= d < 1 and model.geom_bodyid[geomid[0]] != w.arena.chassis_body[j])
        assert slow == fast[k], (i, j)
    assert 0 < fast.sum() < len(pairs)  # the scene has both clear and blocked lines


@pytest.mark.parametrize(
    "commands, match",
    [(np.full((1, 1, 2), np.nan), "finite"), (np.full((1, 1, 2), np.inf), "finite"),
     (np.array([[[0.5, np.nan]]]), r"must be finite; got nan at index \(0, 0, 1\)"),
     (np.ones((1, 2, 2)), "expected shape"), (np.full((1, 1, 2), 1.5), r"\[-1, 1\]")],
)
def test_bad_commands_raise_and_leave_state(commands, match):
    w = world([RobotSpec(0, "trooper", 0.0, 0.0)])
    before = w.batch.state.copy()
    with pytest.raises(ValueError, match=match):
        w.step(commands)
    assert np.array_equal(before, w.batch.state)


@pytest.mark.parametrize(
    "robots, obstacles, match",
    [([RobotSpec(0, "wizard", 0.0, 0.0)], (), "unknown unit type 'wizard'; valid unit types: trooper"),
     ([RobotSpec(0, "trooper", 0.0, 0.0), RobotSpec(1, "trooper", 0.1, 0.0)], (), "spawn inside each other"),
     ([RobotSpec(0, "trooper", 5.95, 0.0)], (), "outside the"),
     ([RobotSpec(0, "trooper", 0.0, 0.0)], (Obstacle("cylinder", 0.2, 0.0, (0.3,)),), "inside obstacle")],
)
def test_bad_specs_raise(robots, obstacles, match):
    with pytest.raises(ValueError, match=match):
        build_arena(ArenaSpec(12.0, 12.0, tuple(robots), tuple(obstacles)))


def test_resting_contacts_per_robot():
    w = _5v5(2, 1)
    w.step(np.zeros((2, 10, 2)))
    ncon = w.batch.get_data(0).ncon
    assert ncon / 10 <= 6, ncon


def test_set_units_matches_a_model_built_with_those_units(backend):
    """A unit mix applied per arena drives exactly like an arena compiled with that mix."""
    from hgap_mj.sim import UNIT_NAMES

    mix = ["scout", "tank", "medic", "sniper"]
    robots = [RobotSpec(0, "trooper", -2.0 + 1.2 * i, 0.0, 0.3 * i) for i in range(4)]
    swapped = world(robots, num_envs=2, backend=backend)
    swapped.set_units(np.array([1]), np.array([[UNIT_NAMES.index(u) for u in mix]]))
    swapped.reset(np.array([1]))
    built = world([dataclasses.replace(r, unit=u) for r, u in zip(robots, mix)], backend=backend)
    # Warp recomputes the derived constants in float32, last bits off the compiler's float64 ones, and random
    # driving amplifies that (2e-6 rad at 16 steps, 1e-4 at 32, 0.1 at 150): it is held to 1e-4 over 20 steps.
    steps, atol = (150, 1e-6) if backend["backend"] == "batch" else (20, 1e-4)
    cmds = _random_commands(4, steps, (2, 4, 2))
    for c in cmds:
        swapped.step(c)
        built.step(c[1:])
    np.testing.assert_allclose(host(swapped.robot_poses())[1], host(built.robot_poses())[0], atol=atol)
    assert not np.allclose(host(swapped.robot_poses())[0], host(built.robot_poses())[0], atol=1e-3)



@pytest.mark.parametrize("units", [[[0, 1, 2]], [[0, 1, 2, 5]], [[0, -1, 2, 3]], [[0, 1], [2, 3]]])
def test_set_units_refuses_unknown_unit_types_and_wrong_shapes(units):
    """Four robots in one arena: a row of 3, unit index 5 (there are 5 types), -1, or two rows for one arena."""
    from hgap_mj.sim import UNIT_NAMES

    w = world([RobotSpec(0, "trooper", -2.0 + 1.2 * i, 0.0, 0.0) for i in range(4)])
    assert len(UNIT_NAMES) == 5
    with pytest.raises(ValueError, match=r"units must be indices into \('trooper'.*with shape \(1, 4\)"):
        w.set_units(np.array([0]), np.array(units))
    w.set_units(np.array([0]), np.array([[0, 1, 2, 4]]))  # the edges are fine


def test_a_mujoco_error_in_one_arena_flags_that_arena_alone(monkeypatch):
    """mujoco.batch reports the arenas whose step raised; step() returns them as faulted, and only them."""
    import mujoco.batch

    w = _5v5(3, 1)

    def fail_in_arena_1(nstep):
        raise mujoco.batch.SimulationError(np.array([1]), "simulated mju_error")

    monkeypatch.setattr(w.batch, "step", fail_in_arena_1)
    assert w.step(np.zeros((3, 10, 2))).tolist() == [False, True, False]


@pytest.mark.parametrize("field", ["qpos", "qvel"])
def test_a_non_finite_state_flags_that_arena_alone_without_a_mujoco_warning(monkeypatch, field):
    """The last line of defence: physics skipped (so MuJoCo warns of nothing), a NaN in arena 2's qpos or qvel alone
    marks arena 2 as faulted."""
    w = _5v5(3, 1)
    monkeypatch.setattr(w.batch, "step", lambda nstep: None)
    getattr(w.batch, "bind")(field)[2, 0] = np.nan
    assert w.step(np.zeros((3, 10, 2))).tolist() == [False, False, True]


def test_disable_refuses_a_mask_of_the_wrong_shape():
    w = _5v5(2, 1)
    with pytest.raises(ValueError, match=r"mask shape: expected \(2, 10\), got \(2, 9\)"):
        w.disable(np.zeros((2, 9), dtype=bool))


def test_set_state_names_the_key_and_both_shapes_of_a_world_state_that_does_not_fit():
    state = _5v5(3, 1).get_state()
    with pytest.raises(ValueError, match=r"world state 'physics/time': expected shape \(2,\), got \(3,\)"):
        _5v5(2, 1).set_state(state)


@pytest.mark.parametrize("drop", ["disabled", "physics/qpos"])
def test_set_state_refuses_a_state_missing_a_key_and_keeps_its_own(drop):
    w = _5v5(2, 1)
    w.step(_random_commands(1, 1, (2, 10, 2))[0])
    before = w.get_state()
    state = {k: v for k, v in before.items() if k != drop}
    with pytest.raises(ValueError, match=rf"world state '{drop}': expected shape .*, got nothing"):
        w.set_state(state)
    for key, value in w.get_state().items():
        np.testing.assert_array_equal(value, before[key])


def test_yaw_of_a_tilted_body_is_the_heading_of_its_x_axis():
    """Random unit quaternions: the yaw is the angle of the body x axis projected on the floor (MuJoCo's matrix)."""
    from hgap_mj.sim.interface import yaw_from_quat

    quats = np.random.default_rng(0).normal(size=(50, 4))
    quats /= np.linalg.norm(quats, axis=1, keepdims=True)
    mats = np.empty(9)
    expected = []
    for q in quats:
        mujoco.mju_quat2Mat(mats, q)
        expected.append(math.atan2(mats[3], mats[0]))
    np.testing.assert_allclose(yaw_from_quat(quats), expected, atol=1e-12)


def test_world_refuses_no_arenas_and_a_model_of_another_timestep():
    arena = build_arena(ArenaSpec(8.0, 6.0, (RobotSpec(0, "trooper", 0.0, 0.0),)), SIM)
    with pytest.raises(ValueError, match="num_envs must be >= 1, got 0"):
        BatchedWorld(arena, 0, SIM)
    with pytest.raises(ValueError, match=re.escape(f"model timestep {SIM.timestep} differs from SimConfig.timestep 0.005; "
                                                   "build the arena with the same SimConfig") + "$"):
        BatchedWorld(arena, 1, dataclasses.replace(SIM, timestep=0.005))


@pytest.mark.parametrize("shape, nan", [((1, 10, 3), True), ((1, 9, 3), False)])
def test_reset_refuses_poses_not_finite_or_of_the_wrong_shape_and_changes_nothing(shape, nan):
    w = _5v5(2, 1)
    w.step(_random_commands(2, 1, (2, 10, 2))[0])
    before = w.get_state()
    poses = np.zeros(shape)
    if nan:
        poses[0, 3, 1] = np.nan
    with pytest.raises(ValueError, match=rf"poses must be finite with shape \(1, 10, 3\), got \({shape[0]}, {shape[1]}, 3\)"):
        w.reset(np.array([0]), poses)
    for key, value in w.get_state().items():
        np.testing.assert_array_equal(value, before[key])
