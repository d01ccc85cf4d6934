"""World and env stepping against raw MuJoCo on the same compiled model; where an env step's time goes; a peer.

Every rate is timed in interleaved windows where two are compared, so that a load change on the machine hits both
alike. See ``python -m hgap_mj.bench --help`` for what each figure means.
"""

from __future__ import annotations

import contextlib
import os
import time
from typing import Callable

import mujoco
import numpy as np

from hgap_mj.sim import BatchedWorld


def rate(fn: Callable[[int], None], seconds: float, warmup: int = 5) -> float:
    """Calls per second of fn(i), timed for about `seconds` after a warm-up."""
    for i in range(warmup):
        fn(i)
    n, start = 0, time.perf_counter()
    while time.perf_counter() - start < seconds:
        fn(n)
        n += 1
    return n / (time.perf_counter() - start)


def best_rates(fns: dict[str, Callable[[int], None]], seconds: float, rounds: int = 3) -> dict[str, float]:
    """Best calls/s of each fn over interleaved rounds, so that a load change on the machine hits all alike."""
    best = dict.fromkeys(fns, 0.0)
    for _ in range(rounds):
        for name, fn in fns.items():
            best[name] = max(best[name], rate(fn, seconds / rounds))
    return best


def bench_world(task: str, num_envs: int, seconds: float, nthread: int,
                overrides: dict | None = None) -> dict[str, float]:
    """Raw Batch.step against BatchedWorld.step on the task's compiled arena (``overrides``: TaskSpec keys)."""
    from hgap_mj.env.task import load_task

    spec = load_task(task, **(overrides or {}))
    arena, sim = spec.build_arena(), spec.physics
    rng = np.random.default_rng(0)
    commands = rng.uniform(-1, 1, (64, num_envs, arena.num_robots, 2))

    world = BatchedWorld(arena, num_envs, sim, nthread)

    raw = mujoco.batch.Batch(arena.model, num_envs, nthread)
    ctrl = raw.bind("ctrl")
    scale = np.array([u.top_wheel_speed for u in arena.units])[None, :, None]
    targets = commands * scale
    act = arena.actuators

    def raw_step(i: int) -> None:
        ctrl[:, act] = targets[i % 64]
        raw.step(nstep=sim.substeps)

    rates = best_rates({"world": lambda i: world.step(commands[i % 64]), "raw": raw_step}, seconds)
    world_rate, raw_rate = rates["world"], rates["raw"]
    phys = sim.substeps * num_envs
    return {
        "raw_physics_steps_per_s": raw_rate * phys,
        "world_physics_steps_per_s": world_rate * phys,
        "world_over_raw": world_rate / raw_rate,
        "sim_seconds_per_wall_second": world_rate * num_envs * sim.control_dt,
        "raw_env_steps_per_s": raw_rate * num_envs,
    }


def bench_warp_world(task: str, num_envs: int, seconds: float, device: str,
                     overrides: dict | None = None) -> dict[str, float]:
    """Raw `mujoco_warp.step` against `WarpWorld.step` on the task's compiled arena, on a Warp device."""
    import mujoco_warp as mjw
    import warp as wp

    from hgap_mj.env.task import load_task
    from hgap_mj.sim.warp_world import WarpWorld

    spec = load_task(task, **(overrides or {}))
    world = WarpWorld(spec.build_arena(), num_envs, spec.physics, device)
    commands = np.random.default_rng(0).uniform(-1, 1, (num_envs, world.num_robots, 2))
    world.step(commands)  # compiles (or loads) the kernels and sets the commands

    def raw(_i: int) -> None:
        with wp.ScopedDevice(world.device):
            for _ in range(spec.substeps):
                mjw.step(world.model, world.data)
            wp.synchronize_device(world.device)

    def stepped(_i: int) -> None:
        world.step(commands)
        world.synchronize()

    rates = best_rates({"raw": raw, "stepped": stepped}, 2 * seconds)
    physics = spec.substeps * num_envs
    return {"raw_physics_steps_per_s": rates["raw"] * physics, "world_physics_steps_per_s": rates["stepped"] * physics,
            "world_over_raw": rates["stepped"] / rates["raw"],
            "sim_seconds_per_wall_second": rates["stepped"] * physics * spec.timestep}


def bench_model(task: str, overrides: dict | None = None) -> dict[str, float]:
    """Contacts per resting robot and the cost of one physics step, one arena on one thread."""
    from hgap_mj.env.task import load_task

    spec = load_task(task, **(overrides or {}))
    arena = spec.build_arena()
    model, data = arena.model, mujoco.MjData(arena.model)
    world = BatchedWorld(arena, 1, spec.physics, 1)
    world.step(np.zeros((1, arena.num_robots, 2)))
    data = world.batch.get_data(0, data)
    mujoco.mj_forward(model, data)
    contacts = data.ncon / arena.num_robots
    rng = np.random.default_rng(0)
    n = 2000
    start = time.perf_counter()
    for i in range(n):
        if i % spec.physics.substeps == 0:
            data.ctrl[:] = rng.uniform(-1, 1, model.nu) * model.actuator_ctrlrange[:, 1]
        mujoco.mj_step(model, data)
    return {
        "contacts_per_resting_robot": contacts,
        "us_per_physics_step": (time.perf_counter() - start) / n * 1e6,
        "timestep_s": spec.physics.timestep,
        "substeps": spec.physics.substeps,
        "control_hz": 1.0 / spec.physics.control_dt,
    }


def _env_stepper(task: str, num_envs: int, nthread: int, overrides: dict | None = None):
    """(step(i), env): VecEnv.step with random wheel commands and no engagements (``overrides``: TaskSpec keys)."""
    import hgap_mj

    env = hgap_mj.make_vec_env(task, num_envs, nthread=nthread, seed=0, **(overrides or {}))
    env.reset(0)
    moves = np.random.default_rng(0).uniform(-1, 1, (64, num_envs, env.num_agents, 2))
    engage = np.zeros((num_envs, env.num_agents), dtype=np.int64)
    return (lambda i: env.step(moves[i % 64], engage)), env


def bench_env(task: str, num_envs: int, seconds: float, nthread: int,
              overrides: dict | None = None) -> dict[str, float]:
    """VecEnv.step (sensing, engagement, opponents, rewards) against the physics it contains."""
    step_env, env = _env_stepper(task, num_envs, nthread, overrides)
    physics = 0.0
    step = env.world.step

    def timed_step(*a, **k):  # time the physics inside the env step, side by side in one run
        nonlocal physics
        t = time.perf_counter()
        out = step(*a, **k)
        env.world.synchronize()
        physics += time.perf_counter() - t
        return out

    env.world.step = timed_step
    for i in range(5):  # warm-up
        step_env(i)
    physics, n, start = 0.0, 0, time.perf_counter()
    while time.perf_counter() - start < seconds:
        step_env(n)
        n += 1
    total = time.perf_counter() - start
    env.world.step = step
    return {
        "env_steps_per_s": n * num_envs / total,
        "agent_steps_per_s": n * num_envs * env.num_agents / total,
        "env_over_physics": total / physics,
    }


def bench_profile(task: str, num_envs: int, steps: int, nthread: int,
                  overrides: dict | None = None) -> dict[str, float]:
    """Where VecEnv.step's time goes, in ms per env step (of all B arenas): each section is timed by a wrapper
    around it (random learner moves, the task's opponents), over `steps` steps after a warm-up. Nested sections
    (`observe/...`) are part of `observe`; `other` is the step's time outside every top-level section."""
    import hgap_mj.env.vec_env as vec_env_module

    step_env, env = _env_stepper(task, num_envs, nthread, overrides)
    spent: dict[str, float] = {}

    def timed(name: str, fn: Callable) -> Callable:
        def wrapper(*a, **k):
            t = time.perf_counter()
            out = fn(*a, **k)
            spent[name] = spent.get(name, 0.0) + time.perf_counter() - t
            return out
        return wrapper

    top = {"physics": (env.world, "step"), "observe": (env, "_observe"), "opponents": (env, "opponent_actions"),
           "scenario_act": (env.scenario, "act"), "scenario_outcome": (env.scenario, "outcome"),
           "reset_arenas": (env, "_reset_arenas"), "action_checks": (env, "_check_actions")}
    nested = {"observe/line_of_sight": (env, "_line_of_sight"),
              **{f"observe/{f}": (vec_env_module, f) for f in ("entity_rows", "pair_geometry", "visibility")}}
    with contextlib.ExitStack() as stack:
        for name, (obj, attr) in {**top, **nested}.items():  # each wrapped for the measurement, then put back
            stack.callback(setattr, obj, attr, getattr(obj, attr))
            setattr(obj, attr, timed(name, getattr(obj, attr)))
        for i in range(20):
            step_env(i)
        spent.clear()
        start = time.perf_counter()
        for i in range(steps):
            step_env(i)
        total = time.perf_counter() - start
    ms = {f"profile_ms/{k}": v / steps * 1e3 for k, v in sorted(spent.items(), key=lambda kv: -kv[1])}
    ms["profile_ms/other"] = (total - sum(spent[k] for k in top if k in spent)) / steps * 1e3
    return {"profile_num_envs": num_envs, "profile_steps": steps, "profile_ms/env_step": total / steps * 1e3,
            **ms, "profile_env_over_physics": total / spent["physics"]}


def _vmas_stepper(num_envs: int):
    """(step(i), seconds of simulated time per step): VMAS navigation, 10 agents (collisions and lidar on, as by
    default), CPU, random actions."""
    import torch
    import vmas

    torch.set_num_threads(os.cpu_count() or 1)
    env = vmas.make_env("navigation", num_envs=num_envs, device="cpu", continuous_actions=True, n_agents=10, seed=0)
    env.reset()
    return (lambda i: env.step([env.get_random_action(a) for a in env.agents])), float(env.world.dt)


def bench_peer(task: str, num_envs: int, seconds: float, nthread: int,
               overrides: dict | None = None) -> dict[str, float]:
    """Our env and VMAS at the same B, in interleaved timing windows (best of 3 each), so that a load change on
    the machine hits both alike. Rates in env-steps/s, and simulated seconds per wall second (summed over arenas)."""
    ours, env = _env_stepper(task, num_envs, nthread, overrides)
    vmas_step, vmas_dt = _vmas_stepper(num_envs)
    rates = best_rates({"ours": ours, "vmas": vmas_step}, 2 * seconds)
    ours_rate, vmas_rate = rates["ours"] * num_envs, rates["vmas"] * num_envs
    ours_sim, vmas_sim = ours_rate * env.task.physics.control_dt, vmas_rate * vmas_dt
    return {
        "peer_num_envs": num_envs,
        "ours_env_steps_per_s": ours_rate, "vmas_env_steps_per_s": vmas_rate, "ours_over_vmas": ours_rate / vmas_rate,
        "ours_sim_seconds_per_wall_second": ours_sim, "vmas_sim_seconds_per_wall_second": vmas_sim,
        "ours_over_vmas_sim_time": ours_sim / vmas_sim,
        "ours_control_dt_s": env.task.physics.control_dt, "vmas_dt_s": vmas_dt,
    }
