"""Benchmark: raw MuJoCo batch stepping vs the project's world and env on the same model.

    python -m hgap_mj.bench [--envs 1 16 64] [--seconds 3] [--json bench.json] [--peer vmas]
    python -m hgap_mj.bench --train [--algo mappo|maddpg] [--train-iterations 6] [--learner-device cuda] [--json bench.json]
    python -m hgap_mj.bench --train --train-config epochs=4 model.hyper_rank=32
    python -m hgap_mj.bench --soak [--soak-episodes 10000] | --soak-train 40
    python -m hgap_mj.bench --profile [--envs 64] [--profile-steps 1000]
    python -m hgap_mj.bench --task-override timestep=0.016666666666666666 substeps=3 [any of the above but --ray, --soak]
    python -m hgap_mj.bench --backend warp [--device cuda] [--envs 1024 4096 16384] [--train]
    python -m hgap_mj.bench --ray [--ray-workers 1 2] [--ray-rounds 3] [--json bench.json]

All figures of one run come from the same process, model and thread count, so their ratios are
meaningful; absolute rates depend on the machine. Per arena count B it reports:

- raw_physics_steps_per_s: `mujoco.batch.Batch.step` alone, summed over arenas, with the same
  wheel commands written straight into `ctrl`;
- world_physics_steps_per_s: `BatchedWorld.step` (command checks, wreck braking, fault detection);
- world_over_raw: their ratio (target >= 0.9 at B = 64);
- sim_seconds_per_wall_second: simulated time advanced per second, summed over arenas;
- contacts_per_robot and us_per_physics_step (single arena, single thread);
- env_steps_per_s, env_over_physics (env step time / physics time, target <= 1.10 at B = 64) once the env exists;
- with --peer vmas, at the largest B: VMAS navigation (10 agents, CPU, random actions) timed in windows
  interleaved with our env's, ours_over_vmas (env-steps/s) and ours_over_vmas_sim_time (simulated seconds per
  wall second: a VMAS step is 0.1 s, ours `control_dt`).

It prints the core count and the load average first: figures taken beside other jobs are not measurements.
``--task-override KEY=VALUE ...`` measures a variant of the task (TaskSpec keys, as the trainers' ``task.KEY=VALUE``):
the world, env, peer, profile and --train figures all run on it, and the JSON records it as ``task_overrides``.

With --train it instead runs the default config of ``--algo`` (MAPPO unless told; ``python -m train.<algo>`` with
no overrides but the budget) for a fixed number of iterations and reports, the first iteration left out as
warm-up (for MADDPG all of them up to its first updates): train_agent_steps_per_s (end to end), train_env_s /
train_inference_s / train_learn_s (per iteration), env_random_agent_steps_per_s (the same env, the learners acting
with the random controller: the median of ``--seconds`` windows before and after each timed iteration, so that load
changes hit both figures alike) and train_over_env, their ratio; train_iteration_s_each and
env_random_agent_steps_per_s_windows give the spread. ``--learner-device cuda`` puts the learner on a GPU (the
trainers' ``device=cuda``); ``--train-config KEY=VALUE ...`` changes trainer keys (the trainers' overrides, dotted for
nested ones), recorded in the JSON as ``train_config``.

--backend warp measures MuJoCo Warp on --device (``cpu``, or ``cuda`` on a GPU machine) instead, per B: raw
``mujoco_warp.step`` (raw_physics_steps_per_s), ``WarpWorld.step`` with its torch readouts of the state and
fault flags on the device (world_physics_steps_per_s), and env_steps_per_s / env_over_physics of the env on
it, each timed to the device's completion (``World.synchronize``); with --train, the training loop with
``task.sim.backend=warp``.

--ray times MAPPO's rollouts (the default config's 64 arenas, 100 steps each, a fresh policy) on 1 and on 2 Ray
workers (``distributed=ray``), in interleaved rounds: ray_rollout_agent_steps_per_s per worker count (the best
round, and every round's), and ray_speedup_<K>_over_1. Each worker takes one CPU, so K workers can only beat one
where the machine has K free cores: processes_speedup_<K>_over_1 is what the machine gives K independent
single-threaded env processes over one, the ceiling of the Ray figure.

--profile times the sections of VecEnv.step at the largest B (physics, observe and within it the line of sight,
entity rows, pair geometry and visibility; opponents; the scenario's act and outcome; resets; action checks) by
wrapping each, and reports ms per env step of each and the rest (``other``).

--soak runs at least ``--soak-episodes`` episodes of the task at B = 64, half with random and half with
scripted learners, and reports the resident memory (RSS) after warm-up and at the end: growth must stay
under 50 MB. --soak-train N runs N iterations of the default training config with an evaluation every 5
iterations and reports RSS after each, so a leak shows as growth that does not plateau.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import time
from pathlib import Path
from typing import Callable
from unittest import mock

import mujoco
import numpy as np

from hgap_mj.atomic import atomic_write_text
from hgap_mj.sim import BatchedWorld


def _rate(fn: Callable[[int], None], seconds: float, warmup: int = 5) -> float:
    """Calls per second of fn(i), timed for about `seconds` after a warm-up."""
    for i in range(warmup):
        fn(i)
    n, start = 0, time.perf_counter()
    while time.perf_counter() - start < seconds:
        fn(n)
        n += 1
    return n / (time.perf_counter() - start)


def _best_rates(fns: dict[str, Callable[[int], None]], seconds: float, rounds: int = 3) -> dict[str, float]:
    """Best calls/s of each fn over interleaved rounds, so that a load change on the machine hits all alike."""
    best = dict.fromkeys(fns, 0.0)
    for _ in range(rounds):
        for name, fn in fns.items():
            best[name] = max(best[name], _rate(fn, seconds / rounds))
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

    rates = _best_rates({"world": lambda i: world.step(commands[i % 64]), "raw": raw_step}, seconds)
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

    rates = _best_rates({"raw": raw, "stepped": stepped}, 2 * seconds)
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


def main(argv: list[str] | None = None) -> dict:
    parser = argparse.ArgumentParser(prog="python -m hgap_mj.bench", description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--task", default="arena_5v5", help="task preset to measure (default arena_5v5)")
    parser.add_argument("--task-override", nargs="+", default=[], metavar="KEY=VALUE",
                        help="TaskSpec keys to change, as the trainers' task.KEY=VALUE (values parse as YAML), e.g. "
                             "timestep=0.016666666666666666 substeps=3")
    parser.add_argument("--envs", type=int, nargs="+", default=[1, 16, 64], help="arena counts B")
    parser.add_argument("--seconds", type=float, default=3.0, help="timing window per figure")
    parser.add_argument("--threads", type=int, default=0, help="mujoco.batch threads, and torch threads with --soak-train (0: all cores)")
    parser.add_argument("--json", metavar="PATH", help="also write the figures as JSON")
    parser.add_argument("--peer", choices=["vmas"], help="also run a peer simulator side by side")
    parser.add_argument("--train", action="store_true", help="measure the default training loop of --algo instead")
    parser.add_argument("--algo", choices=["mappo", "maddpg"], default="mappo", help="algorithm with --train")
    parser.add_argument("--train-iterations", type=int, default=6, help="timed training iterations with --train (after the warm-up)")
    parser.add_argument("--train-config", nargs="+", default=[], metavar="KEY=VALUE",
                        help="trainer keys to change with --train, as the trainers' overrides (values parse as YAML), "
                             "e.g. epochs=4 model.hyper_rank=32")
    parser.add_argument("--profile", action="store_true",
                        help="where an env step's time goes (ms per step by section) at the largest --envs")
    parser.add_argument("--profile-steps", type=int, default=1000, help="timed env steps with --profile")
    parser.add_argument("--soak", action="store_true", help="memory soak: many episodes, RSS growth")
    parser.add_argument("--soak-episodes", type=int, default=10_000, help="episodes with --soak")
    parser.add_argument("--soak-train", type=int, metavar="N", help="memory soak of N training iterations")
    parser.add_argument("--ray", action="store_true", help="time MAPPO's rollouts on Ray workers instead")
    parser.add_argument("--ray-workers", type=int, nargs="+", default=[1, 2], help="worker counts with --ray")
    parser.add_argument("--ray-rounds", type=int, default=3, help="interleaved timing rounds with --ray")
    parser.add_argument("--backend", choices=["batch", "warp"], default="batch",
                        help="physics backend to measure (task.sim.backend); warp needs the warp extra")
    parser.add_argument("--device", default="cpu", help="Warp device with --backend warp: cpu, cuda or cuda:<index>")
    parser.add_argument("--learner-device", default="cpu",
                        help="torch device of the learner with --train (the trainers' device=): cpu, cuda or cuda:<index>")
    args = parser.parse_args(argv)
    sim = {"backend": args.backend, "device": args.device}
    task_overrides = parse_overrides(parser, args.task, args.task_override)
    overrides = {**task_overrides, "sim": sim}
    if args.train:
        config = parse_train_config(parser, args.algo, args.train_config)
        return _report(bench_train(args.task, args.train_iterations, args.seconds, args.algo, sim,
                                   args.learner_device, task_overrides, config), args.json)
    if args.train_config:
        parser.error("--train-config applies to --train only")
    if task_overrides and (args.ray or args.soak or args.soak_train):
        parser.error("--task-override applies to the env, world, profile and --train figures, not --ray or the soaks")
    if args.ray:
        return _report(bench_ray(args.task, args.ray_workers, args.ray_rounds), args.json)
    if args.soak:
        return _report(bench_soak(args.task, args.soak_episodes), args.json)
    if args.soak_train:
        return _report(bench_soak_train(args.task, args.soak_train, args.threads), args.json)

    nthread = args.threads or os.cpu_count() or 1
    load = os.getloadavg()
    print(f"{os.cpu_count()} cores, load average {load[0]:.2f} {load[1]:.2f} {load[2]:.2f} (1, 5, 15 min): "
          "figures taken beside other jobs are not measurements")
    if args.profile:
        return _report(bench_profile(args.task, max(args.envs), args.profile_steps, nthread, overrides), args.json)
    results: dict = {"task": args.task, "task_overrides": task_overrides, "cores": os.cpu_count(), "threads": nthread,
                     "load_average": list(load), "mujoco": mujoco.__version__, "backend": args.backend,
                     "device": args.device, "model": bench_model(args.task, task_overrides)}
    for b in args.envs:
        results[f"B={b}"] = (bench_world(args.task, b, args.seconds, nthread, task_overrides) if args.backend == "batch"
                             else bench_warp_world(args.task, b, args.seconds, args.device, task_overrides))
    _extend(results, args, nthread, overrides)

    print(f"task {args.task}, {results['cores']} cores, {nthread} threads, mujoco {mujoco.__version__}")
    for k, v in results["model"].items():
        print(f"  {k:32s} {v:12.3f}")
    keys = sorted({k for b in args.envs for k in results[f"B={b}"]})
    print(f"{'':34s}" + "".join(f"{'B=' + str(b):>14s}" for b in args.envs))
    for k in keys:
        print(f"  {k:32s}" + "".join(f"{results[f'B={b}'].get(k, float('nan')):14.3f}" for b in args.envs))
    for k, v in results.get("peer", {}).items():
        print(f"  {k:32s} {v:12.3f}")
    return _report({}, args.json, results)


def parse_overrides(parser: argparse.ArgumentParser, task: str, items: list[str]) -> dict:
    """``KEY=VALUE`` strings as a dict of TaskSpec overrides (values parsed as YAML), checked by loading ``task``
    with them: a malformed item, ``sim`` (``--backend``/``--device`` set it), or a key or value the task refuses
    stops with a message naming it."""
    import yaml

    from hgap_mj.env.task import load_task

    # the bench sets sim from its own flags, which would silently win
    pairs = _key_value_items(parser, "--task-override", items,
                             {"sim": "choose the physics backend with --backend and --device"})
    overrides = {key: yaml.safe_load(value) for key, value in pairs}
    try:
        load_task(task, **overrides)
    except ValueError as e:
        parser.error(f"--task-override: {e}")
    return overrides


def _key_value_items(parser: argparse.ArgumentParser, flag: str, items: list[str],
                     bench_sets: dict[str, str]) -> list[tuple[str, str]]:
    """``flag``'s ``KEY=VALUE`` items as (key, value) pairs; a malformed item, or a key whose first part the bench
    sets itself (``bench_sets``: key -> what to do instead), stops with a message naming it."""
    pairs = []
    for item in items:
        key, eq, value = item.partition("=")
        if not eq or not key:
            parser.error(f"{flag} takes KEY=VALUE items, got {item!r}")
        top = key.split(".")[0]
        if top in bench_sets:
            parser.error(f"{flag} {key}=...: {bench_sets[top]}")
        pairs.append((key, value))
    return pairs


_FIXED = "the bench fixes it for the measurement"
_TRAIN_KEYS_THE_BENCH_SETS = {
    "task": "set it with --task and --task-override", "device": "set it with --learner-device",
    "total_steps": "set it with --train-iterations", "run_dir": _FIXED, "progress": _FIXED, "tensorboard": _FIXED,
    "eval": _FIXED}


def parse_train_config(parser: argparse.ArgumentParser, algo: str, items: list[str]) -> dict:
    """``KEY=VALUE`` strings (dotted keys for nested ones, values parsed as YAML) as a nested dict of trainer keys,
    checked against ``algo``'s config: a malformed item, a key the bench sets itself, or a key or value the config
    refuses stops with a message naming it."""
    from omegaconf import OmegaConf
    from omegaconf.errors import OmegaConfBaseException

    _key_value_items(parser, "--train-config", items, _TRAIN_KEYS_THE_BENCH_SETS)
    try:
        config = OmegaConf.to_container(OmegaConf.from_dotlist(items))
    except OmegaConfBaseException as e:
        parser.error(f"--train-config: {e}")
    try:
        _algorithm(algo).config_cls.from_any(config)
    except ValueError as e:
        parser.error(f"--train-config: {e}")
    return config


def _algorithm(name: str):
    """The trainer class of ``--algo``."""
    from hgap_mj.algos import MADDPG, MAPPO

    return {"mappo": MAPPO, "maddpg": MADDPG}[name]


def _report(flat: dict, path: str | None, results: dict | None = None) -> dict:
    """Prints the flat figures and writes the results (default: the flat figures) as JSON, atomically."""
    for k, v in flat.items():
        print(f"  {k:32s} {v:12.3f}" if isinstance(v, float) else f"  {k:32s} {v}")
    results = flat if results is None else results
    if path:
        atomic_write_text(path, json.dumps(results, indent=2))
        print(f"wrote {path}")
    return results


def bench_train(task: str, iterations: int, seconds: float, algo: str = "mappo", sim: dict | None = None,
                learner_device: str = "cpu", overrides: dict | None = None, config: dict | None = None) -> dict:
    """The default config of ``algo`` for ``iterations`` timed iterations, and the same env under random actions
    timed for ``seconds`` before and after each of them (``sim``: the task's physics backend and device, default
    the batch backend; ``learner_device``: the trainer's ``device``; ``overrides``: other TaskSpec keys, the
    trainers' ``task.KEY=VALUE``; ``config``: trainer keys to change, as ``--train-config`` parses them).

    The random-action windows alternate with the training iterations, so that a load change on the machine hits
    both alike; ``env_random_agent_steps_per_s`` is their median and each iteration's time leaves its windows out.
    """
    import math
    import tempfile

    import hgap_mj
    from hgap_mj.algos import MAPPO
    from hgap_mj.algos.experiment import train

    load_at_start = os.getloadavg()[0]
    sim = sim or {"backend": "batch", "device": "cpu"}
    overrides = overrides or {}
    config = config or {}
    algorithm = _algorithm(algo)
    cfg = algorithm.config_cls.from_any(config)
    env_steps = (cfg.rollout_length if algorithm is MAPPO else cfg.sequence_length) * cfg.num_envs
    # untimed: the first iteration (allocators, thread pools), for MADDPG all up to its first updates
    warmup = 1 if algorithm is MAPPO else max(1, math.ceil(cfg.learning_starts / cfg.num_envs))
    env = hgap_mj.make_vec_env(task, cfg.num_envs, seed=0, sim=sim, **overrides)
    env.reset(0)
    per_iter_agent_steps = env_steps * env.num_agents

    def random_step(_i: int) -> None:
        env.step(*env.team_actions(0, "random"))

    ends: list[float] = []  # when each iteration ended (its metrics and checkpoint included)
    resumes: list[float] = []  # when training went on after each random-action window
    rows: list[dict] = []
    env_rates: list[float] = []

    def after_iteration(_i: int, metrics: dict) -> None:
        ends.append(time.perf_counter())
        rows.append(metrics)
        if len(rows) >= warmup:  # a window before every timed iteration and one after the last
            env_rates.append(_rate(random_step, seconds) * cfg.num_envs * env.num_agents)
        resumes.append(time.perf_counter())

    with tempfile.TemporaryDirectory() as tmp:
        train(algorithm, {**config, "task": {"name": task, "sim": sim, **overrides}, "device": learner_device,
                          "total_steps": (warmup + iterations) * env_steps,
                          "run_dir": f"{tmp}/run", "progress": False, "tensorboard": False,
                          "eval": {"at_start": False, "every": 0, "episodes": 1, "num_envs": 1}},
              callback=after_iteration)
    timed = rows[warmup:]
    # wall time from the end of the window before an iteration to the iteration's end: everything included
    # (logging, checkpoint snapshots and writes) but the random-action windows
    walls = [end - resume for end, resume in zip(ends[warmup:], resumes[warmup - 1:])]
    wall = float(np.mean(walls))
    env_rate = float(np.median(env_rates))
    train_rate = per_iter_agent_steps / wall
    return {
        "task": task, "task_overrides": overrides, "algo": algo, **sim, "learner_device": learner_device,
        "train_config": config, "cores": os.cpu_count(),
        "load_average_at_start": load_at_start,
        "iterations_timed": len(timed), "agent_steps_per_iteration": per_iter_agent_steps,
        "train_agent_steps_per_s": train_rate,
        "train_env_s": float(np.mean([r["perf/env_s"] for r in timed])),
        "train_inference_s": float(np.mean([r["perf/inference_s"] for r in timed])),
        "train_learn_s": float(np.mean([r["perf/learn_s"] for r in timed])),
        "train_iteration_s": wall,
        "train_iteration_s_each": walls,
        "env_random_agent_steps_per_s": env_rate,
        "env_random_agent_steps_per_s_windows": env_rates,
        "train_over_env": train_rate / env_rate,
    }


def bench_ray(task: str, workers: list[int], rounds: int, rollout_length: int = 100, num_envs: int = 64,
              process_steps: int = 300) -> dict:
    """MAPPO's rollouts (default config, ``num_envs`` arenas, ``rollout_length`` steps) on Ray workers, per worker
    count, interleaved; and the machine's ceiling (``processes_speedup``, ``process_steps`` env steps each)."""
    import hgap_mj
    from hgap_mj.algos.buffers import Rollout
    from hgap_mj.algos.distributed import ensure_ray
    from hgap_mj.algos.mappo import MAPPOConfig, RayRollouts, build_nets

    load_at_start = os.getloadavg()
    print(f"{os.cpu_count()} cores, load average {load_at_start[0]:.2f} (1 min): figures taken beside other jobs "
          "are not measurements")
    base = {"task": {"name": task}, "rollout_length": rollout_length, "num_envs": num_envs, "distributed": "ray"}
    cfg = {k: MAPPOConfig.from_any({**base, "num_workers": k}) for k in workers}
    env = hgap_mj.make_vec_env(task, cfg[workers[0]].num_envs, seed=0)
    actor = build_nets(cfg[workers[0]], env)[0]
    buf = Rollout.allocate(rollout_length, env.num_envs, env.num_agents, env.num_entities, env.own_dim,
                           env.entity_dim, actor.hidden_dim)
    ensure_ray(None, sum(workers))  # every pool stays up, so that the rounds interleave
    pools = {k: RayRollouts(c, env.num_envs) for k, c in cfg.items()}
    agent_steps = rollout_length * env.num_envs * env.num_agents
    times: dict[int, list[float]] = {k: [] for k in workers}
    for k in workers:  # warm-up: first resets, allocator pools
        pools[k].collect(actor, buf)
    for _ in range(rounds):
        for k in workers:
            t0 = time.perf_counter()
            pools[k].collect(actor, buf)
            times[k].append(time.perf_counter() - t0)
    rates = {k: [agent_steps / t for t in ts] for k, ts in times.items()}
    out: dict = {"task": task, "cores": os.cpu_count(), "load_average_at_start": list(load_at_start),
                 "num_envs": env.num_envs, "rollout_length": rollout_length}
    for k in workers:
        out[f"ray_rollout_agent_steps_per_s_{k}_workers"] = max(rates[k])
        out[f"ray_rollout_agent_steps_per_s_{k}_workers_rounds"] = rates[k]
    for k in workers:
        if k != 1 and 1 in rates:
            out[f"ray_speedup_{k}_over_1"] = max(rates[k]) / max(rates[1])
            out[f"processes_speedup_{k}_over_1"] = processes_speedup(task, k, env.num_envs // k, process_steps)
    return out


def processes_speedup(task: str, k: int, num_envs: int, steps: int = 300) -> float:
    """What the machine gives ``k`` parallel workers: ``k`` independent single-threaded processes, each stepping
    ``num_envs`` arenas of ``task`` with random actions, against one alone (the best of two tries each)."""
    import subprocess
    import sys

    code = (f"import time, hgap_mj; env = hgap_mj.make_vec_env({task!r}, {num_envs}, nthread=1, seed=0); "
            "env.reset(0); [env.step(*env.team_actions(0, 'random')) for _ in range(20)]; t = time.perf_counter(); "
            f"[env.step(*env.team_actions(0, 'random')) for _ in range({steps})]; print(time.perf_counter() - t)")
    best: dict[int, float] = {}
    for n in (1, k, 1, k):
        procs = [subprocess.Popen([sys.executable, "-c", code], stdout=subprocess.PIPE, text=True) for _ in range(n)]
        rate = sum(steps / float(p.communicate()[0]) for p in procs)
        best[n] = max(best.get(n, 0.0), rate)
    return best[k] / best[1]


def rss_mib() -> float:
    """This process's resident memory now (Linux ``/proc``; elsewhere the peak, ``ru_maxrss``)."""
    try:
        pages = int(Path("/proc/self/statm").read_text().split()[1])
        return pages * os.sysconf("SC_PAGE_SIZE") / 2**20
    except OSError:
        import resource

        return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 2**10


SOAK_LIMIT_MIB = 50 / 1.048576
"""The soak's bound: 50 MB of RSS growth."""


def bench_soak(task: str, episodes: int, num_envs: int = 64) -> dict:
    """At least ``episodes`` episodes at B = ``num_envs``, random then scripted learners; RSS growth."""
    from tqdm.auto import tqdm

    import hgap_mj

    env = hgap_mj.make_vec_env(task, num_envs, seed=0)
    env.reset(0)
    for _ in range(200):  # warm-up: allocator pools, thread pools, first resets
        env.step(*env.team_actions(0, "random"))
    start, t0 = rss_mib(), time.perf_counter()
    done = steps = 0
    trace = [start]
    with tqdm(total=episodes, unit="episode", desc=f"soak {task} B={num_envs}") as bar:
        while done < episodes:
            controller = "random" if done < episodes // 2 else "scripted"
            _, _, _, _, info = env.step(*env.team_actions(0, controller))
            ended = int(info["episode_done"].sum())
            done, steps = done + ended, steps + 1
            bar.update(ended)
            if steps % 2000 == 0:
                trace.append(rss_mib())
    end = rss_mib()
    return {"task": task, "num_envs": num_envs, "episodes": done, "env_steps": steps * num_envs,
            "seconds": time.perf_counter() - t0, "rss_start_mib": start, "rss_end_mib": end,
            "rss_growth_mib": end - start, "rss_max_mib": max(trace + [end]),
            "rss_growth_under_50mb": end - start < SOAK_LIMIT_MIB}


def bench_soak_train(task: str, iterations: int, threads: int = 0) -> dict:
    """``iterations`` iterations of the default MAPPO config, evaluating every 5; RSS after each iteration.

    ``threads`` sets torch's and mujoco's thread counts (0: all cores; 1 on a machine shared with other jobs)."""
    import tempfile

    from hgap_mj.algos.experiment import train
    from hgap_mj.algos.mappo import MAPPO, MAPPOConfig

    cfg = MAPPOConfig()
    per_iter = cfg.rollout_length * cfg.num_envs
    rss: list[float] = []
    with tempfile.TemporaryDirectory() as tmp:
        train(MAPPO, {"task": {"name": task}, "total_steps": iterations * per_iter, "run_dir": f"{tmp}/run",
                      "progress": False, "eval": {"every": 5 * per_iter, "episodes": 20, "num_envs": 20},
                      "torch_threads": threads, "env_threads": threads},
              callback=lambda _i, _m: rss.append(rss_mib()))
    half = len(rss) // 2
    return {"task": task, "iterations": len(rss), "rss_first_iteration_mib": rss[0], "rss_mid_mib": rss[half],
            "rss_end_mib": rss[-1], "rss_growth_first_half_mib": rss[half] - rss[0],
            "rss_growth_second_half_mib": rss[-1] - rss[half], "rss_per_iteration_mib": [round(r, 1) for r in rss]}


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
        for name, (obj, attr) in {**top, **nested}.items():
            stack.enter_context(mock.patch.object(obj, attr, timed(name, getattr(obj, attr))))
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
    rates = _best_rates({"ours": ours, "vmas": vmas_step}, 2 * seconds)
    ours_rate, vmas_rate = rates["ours"] * num_envs, rates["vmas"] * num_envs
    ours_sim, vmas_sim = ours_rate * env.task.physics.control_dt, vmas_rate * vmas_dt
    return {
        "peer_num_envs": num_envs,
        "ours_env_steps_per_s": ours_rate, "vmas_env_steps_per_s": vmas_rate, "ours_over_vmas": ours_rate / vmas_rate,
        "ours_sim_seconds_per_wall_second": ours_sim, "vmas_sim_seconds_per_wall_second": vmas_sim,
        "ours_over_vmas_sim_time": ours_sim / vmas_sim,
        "ours_control_dt_s": env.task.physics.control_dt, "vmas_dt_s": vmas_dt,
    }


def _extend(results: dict, args: argparse.Namespace, nthread: int, overrides: dict) -> None:
    """Env-level figures per B and the peer comparison at the largest B."""
    for b in args.envs:
        results[f"B={b}"].update(bench_env(args.task, b, args.seconds, nthread, overrides))
    if args.peer == "vmas":
        results["peer"] = bench_peer(args.task, max(args.envs), args.seconds, nthread, overrides)


if __name__ == "__main__":
    main()
