"""The two physics backends side by side: MuJoCo Warp (float32; on the GPU if there is one, else on its CPU
device) against mujoco.batch (float64) on the same task, seed and commands. The env and world contract tests
run on both backends through the `backend` fixture (test_env.py, test_physics.py); this file compares them."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

import hgap_mj
from conftest import WARP_DEVICE, needs_warp
from hgap_mj.arrays import host, on_host
from hgap_mj.sim.backend import make_world

LIVING_XY_TOLERANCE = 1e-4
"""Metres. Measured: at most 2.4e-6 over this test's 100 steps."""


@needs_warp
def test_warp_and_batch_agree_over_100_steps_of_arena_5v5():
    """Learners drive at the (static) opponents with fixed wheel commands for 45 steps, stop in weapon range and
    fire at the first engageable row; episodes end at 100 steps. Poses agree within LIVING_XY_TOLERANCE, and the
    sensing masks, engagements, health and episode ends agree exactly, at every step.

    Scope: robots here never touch each other. A chassis-on-chassis contact is a side-on contact of two
    parallel cylinders, whose contact point is not unique; the two engines' convex collision picks different
    points, which gives about 1 mm and 1e-2 rad within three steps of a collision, and a pushing contest
    amplifies that (arena_5v5 with scripted opponents: first mask difference at step 46, seed 0)."""
    B, N, steps = 4, 5, 100
    envs = [hgap_mj.make_vec_env("arena_5v5", B, nthread=1, seed=0, opponent="static", episode_limit=steps,
                                 sim=sim) for sim in ({"backend": "batch"}, {"backend": "warp", "device": WARP_DEVICE})]
    obs = [env.reset(0)[0] for env in envs]
    ahead = 0.8 + np.random.default_rng(0).uniform(-0.03, 0.03, (B, N, 2))
    engagements = wreck_steps = ends = 0
    for t in range(steps):
        move = np.where((envs[0].steps < 45)[:, None, None], ahead, 0.0)
        mask = obs[0]["engage_mask"][..., 1:]
        engage = np.where(mask.any(-1), mask.argmax(-1) + 1, 0)
        out = [on_host(env.step(move, engage)) for env in envs]
        (o0, _, te0, tr0, i0), (o1, _, te1, tr1, i1) = out
        obs = [o0, o1]
        for key in ("entity_mask", "engage_mask"):
            assert np.array_equal(o0[key], o1[key]), (t, key)
        assert np.array_equal(i0["engaged"], i1["engaged"]), t
        assert np.array_equal(envs[0].health, host(envs[1].health)), t
        assert np.array_equal(te0, te1) and np.array_equal(tr0, tr1), t
        assert np.array_equal(i0["episode_done"], i1["episode_done"]), t
        alive = envs[0].alive
        gap = np.abs(envs[0].robot_poses()[..., :2] - host(envs[1].robot_poses())[..., :2]).max(-1)
        assert gap[alive].max() < LIVING_XY_TOLERANCE, (t, gap.max())
        engagements += int(i0["engaged"].sum())
        wreck_steps += int((~alive).any())
        ends += int(i0["episode_done"].sum())
    # the scenario exercises what it claims: shots, wrecks, and the episode ends with their resets
    assert engagements > 20 and wreck_steps > 10 and ends == B


@needs_warp
def test_warp_world_rays_match_the_batch_world_ones():
    """Lidar-like rays from robots' sensors, in all arenas and in a subset, with wrecks (opaque) and a living
    robot in the way (transparent); a wreck's own rays start inside its chassis and ignore it."""
    task = hgap_mj.load_task("arena_5v5_obstacles")
    arena = task.build_arena()
    worlds = [make_world(arena, 3, task.physics, 1), make_world(arena, 3, task.physics, 1, "warp", WARP_DEVICE)]
    wrecks = np.zeros((3, 10), dtype=bool)
    wrecks[0, [1, 6]] = wrecks[2, 3] = True
    angles = np.random.default_rng(1).uniform(-np.pi, np.pi, (3, 40))
    vectors = np.stack([np.cos(angles), np.sin(angles), np.zeros_like(angles)], -1) * 6.0
    robots = np.broadcast_to(np.arange(40) % 10, (3, 40))
    for w in worlds:
        w.disable(wrecks)
    every = [host(w.ray_from_robots(robots, vectors)) for w in worlds]
    some = [host(w.ray_from_robots(robots[:2], vectors[:2], np.array([0, 2]))) for w in worlds]
    for a, b in (every, some):
        np.testing.assert_array_equal(a < 0, b < 0)
        np.testing.assert_allclose(a, b, atol=1e-5)
    i, j = np.triu_indices(10, 1)
    np.testing.assert_array_equal(*(host(w.line_of_sight(i, j)) for w in worlds))


def test_an_unknown_backend_or_a_device_it_cannot_use_is_named():
    task = hgap_mj.load_task("arena_3v3")
    arena = task.build_arena()
    with pytest.raises(ValueError, match="unknown physics backend 'jax'; choose one of: batch, warp"):
        make_world(arena, 1, task.physics, backend="jax")
    with pytest.raises(ValueError, match="the batch backend steps on CPU threads; got device 'cuda'"):
        make_world(arena, 1, task.physics, device="cuda")


@needs_warp
def test_a_warp_device_that_is_not_there_is_named():
    import warp as wp

    if wp.is_cuda_available():
        pytest.skip("this machine has a CUDA device")
    task = hgap_mj.load_task("arena_3v3")
    with pytest.raises(ValueError, match="warp device 'cuda:0' is not available"):
        make_world(task.build_arena(), 1, task.physics, backend="warp", device="cuda:0")


@needs_warp
def test_a_warp_wreck_drags_with_half_the_weight_of_its_own_unit():
    """A wreck's dry friction follows its unit type after a redraw (the masses that set_const recomputes)."""
    from hgap_mj.sim import UNIT_NAMES
    from hgap_mj.sim.warp_world import WRECK_FRICTION

    task = hgap_mj.load_task("arena_3v3")
    arena = task.build_arena()
    world = make_world(arena, 2, task.physics, backend="warp", device=WARP_DEVICE)
    units = world.units.copy()
    units[1, 0] = UNIT_NAMES.index("tank")
    world.set_units(np.array([1]), units[1:])
    world.reset()
    wrecks = np.zeros((2, world.num_robots), dtype=bool)
    wrecks[:, 0] = True
    world.disable(wrecks)
    friction = world.model.dof_frictionloss.numpy()[:, arena.qvel_adr[0]]  # robot 0's x translation
    tank = hgap_mj.load_task("arena_3v3", learner_units=("tank", "trooper", "trooper")).build_arena()
    mass = [arena.model.body_subtreemass[arena.chassis_body[0]], tank.model.body_subtreemass[tank.chassis_body[0]]]
    assert mass[1] > 1.5 * mass[0]
    np.testing.assert_allclose(friction, WRECK_FRICTION * np.array(mass) * -arena.model.opt.gravity[2], rtol=1e-5)


@needs_warp
def test_the_warp_env_computes_on_the_device_and_reads_no_state_to_the_host(monkeypatch):
    """Between resets, a step of an env on the warp backend reads no Warp array back to the host: the world's
    readouts, rays and fault flags are torch views of its device arrays, and every array the env returns is a
    tensor on that device. (Resets write from the host, so the episodes here are longer than the steps.)"""
    import torch
    import warp as wp

    env = hgap_mj.make_vec_env("arena_5v5_obstacles", 3, nthread=1, seed=0, episode_limit=50,
                               sim={"backend": "warp", "device": WARP_DEVICE})
    env.reset(0)
    dev = torch.device(wp.device_to_torch(WARP_DEVICE))
    monkeypatch.setattr(wp.array, "numpy", lambda self: pytest.fail("a step read a Warp array to the host"))
    seen = 0
    for _ in range(25):
        obs, reward, term, trunc, info = env.step(*env.team_actions(0, "scripted"))
        arrays = [*obs.values(), reward, term, trunc, *(v for v in info.values() if not isinstance(v, dict))]
        assert all(isinstance(a, torch.Tensor) and a.device == dev for a in arrays)
        seen += int(obs["entity_mask"].sum())
    assert not bool(info["episode_done"].any())
    assert seen > 0  # robots sensed each other through rays cast on the device (the arena has obstacles)


@needs_warp
def test_a_warp_step_puts_no_wreck_flags_or_robot_indices_on_the_device(monkeypatch):
    """The wreck flags, top wheel speeds and chassis bodies are kept on the world's device, refreshed when wrecks
    or units change: a step's wheel commands, a line-of-sight query and lidar rays with device indices put no host
    array there (on a GPU each such copy makes the host wait for the device). A new wreck reaches the device's
    flags."""
    import torch
    import warp as wp

    env = hgap_mj.make_vec_env("arena_5v5_obstacles", 3, nthread=1, seed=0,
                               sim={"backend": "warp", "device": WARP_DEVICE})
    env.reset(0)
    world, dev = env.world, torch.device(wp.device_to_torch(WARP_DEVICE))
    put, from_host = world._put, []

    def recording_put(x):
        if isinstance(x, np.ndarray):
            from_host.append(x.shape)
        return put(x)

    monkeypatch.setattr(world, "_put", recording_put)
    commands = torch.full((3, world.num_robots, 2), 0.5, dtype=torch.float64, device=dev)
    observers, targets = (torch.as_tensor(a, device=dev) for a in ([0, 1, 2], [5, 6, 7]))
    robots = torch.arange(4, device=dev).expand(3, 4)  # lidar: one ray from each of robots 0-3
    rays = torch.tensor([2.0, 0.0, 0.0], dtype=torch.float64, device=dev).expand(3, 4, 3)
    for _ in range(5):
        world.step(commands)
        clear = world.line_of_sight(observers, targets)
        dist = world.ray_from_robots(robots, rays)
    assert from_host == []
    assert clear.shape == (3, 3) and clear.device == dev and dist.shape == (3, 4) and dist.device == dev
    wreck = np.zeros((3, world.num_robots), dtype=bool)
    wreck[1, 2] = True
    world.disable(wreck)
    assert torch.equal(world.disabled_xp.cpu(), torch.as_tensor(wreck))
    targets = host(world._wheel_targets(commands))
    assert (targets[1, 2] == 0).all() and (targets[0] > 0).all()


@needs_warp
@pytest.mark.parametrize("algo", ["mappo", "maddpg"])
def test_mappo_and_maddpg_train_on_the_warp_backend(tmp_path, algo):
    """Tiny runs, with evaluations and a recording, on the warp backend's tensor env: the learner updates, its
    losses are finite, and the recording is written."""
    import csv
    import math

    from test_maddpg import tiny_config as maddpg_config
    from test_mappo import tiny_config as mappo_config

    from hgap_mj.algos import MADDPG, MAPPO
    from hgap_mj.algos.experiment import train
    from viz.hooks import EvalRecorder

    algorithm, config = {"mappo": (MAPPO, mappo_config), "maddpg": (MADDPG, maddpg_config)}[algo]
    cfg = config(tmp_path / algo)
    cfg["task"]["sim"] = {"backend": "warp", "device": WARP_DEVICE}
    out = train(algorithm, cfg, eval_observer=EvalRecorder(every=1).evaluation)
    run = Path(out["run_dir"])
    assert list(run.glob("recordings/*.rrd"))
    with (run / "metrics.csv").open() as f:
        rows = list(csv.DictReader(f))
    losses = [float(v) for r in rows for k, v in r.items() if k.startswith("loss/") and v]
    assert float(rows[-1]["stats/updates"]) > 0 and losses and all(math.isfinite(v) for v in losses)
