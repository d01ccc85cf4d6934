"""The training loop's throughput against its env, Ray rollouts against one process, and memory soaks."""

from __future__ import annotations

import os
import time
from pathlib import Path

import numpy as np

from hgap_mj.bench.stepping import rate


def algorithm_class(name: str):
    """The trainer class of ``--algo``."""
    from hgap_mj.algos import MADDPG, MAPPO

    return {"mappo": MAPPO, "maddpg": MADDPG}[name]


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
    algorithm = algorithm_class(algo)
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
            env_rates.append(rate(random_step, seconds) * cfg.num_envs * env.num_agents)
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
    from hgap_mj.algos.distributed import RayRollouts, ensure_ray
    from hgap_mj.algos.mappo import MAPPOConfig, RolloutCollection, build_nets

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
    pools = {k: RayRollouts(RolloutCollection, c, env.num_envs) for k, c in cfg.items()}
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
                      "progress": False, "eval": {"every": 5 * per_iter, "episodes": 20, "num_envs": 20, "stop_at": None},
                      "torch_threads": threads, "env_threads": threads},
              callback=lambda _i, _m: rss.append(rss_mib()))
    half = len(rss) // 2
    return {"task": task, "iterations": len(rss), "rss_first_iteration_mib": rss[0], "rss_mid_mib": rss[half],
            "rss_end_mib": rss[-1], "rss_growth_first_half_mib": rss[half] - rss[0],
            "rss_growth_second_half_mib": rss[-1] - rss[half], "rss_per_iteration_mib": [round(r, 1) for r in rss]}
