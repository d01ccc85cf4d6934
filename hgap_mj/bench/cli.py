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
import json
import os

import mujoco

from hgap_mj.atomic import atomic_write_text
from hgap_mj.bench.stepping import bench_env, bench_model, bench_peer, bench_profile, bench_warp_world, bench_world
from hgap_mj.bench.training import algorithm_class, bench_ray, bench_soak, bench_soak_train, bench_train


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
        algorithm_class(algo).config_cls.from_any(config)
    except ValueError as e:
        parser.error(f"--train-config: {e}")
    return config


def _report(flat: dict, path: str | None, results: dict | None = None) -> dict:
    """Prints the flat figures and writes the results (default: the flat figures) as JSON, atomically."""
    for k, v in flat.items():
        print(f"  {k:32s} {v:12.3f}" if isinstance(v, float) else f"  {k:32s} {v}")
    results = flat if results is None else results
    if path:
        atomic_write_text(path, json.dumps(results, indent=2))
        print(f"wrote {path}")
    return results


def _extend(results: dict, args: argparse.Namespace, nthread: int, overrides: dict) -> None:
    """Env-level figures per B and the peer comparison at the largest B."""
    for b in args.envs:
        results[f"B={b}"].update(bench_env(args.task, b, args.seconds, nthread, overrides))
    if args.peer == "vmas":
        results["peer"] = bench_peer(args.task, max(args.envs), args.seconds, nthread, overrides)
