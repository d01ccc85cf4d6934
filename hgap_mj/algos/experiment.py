"""The run machinery every training algorithm shares, written once: ``train(MAPPO, config)``.

An algorithm file (``mappo.py``) holds its config, its update and the hooks of the ``Algorithm`` protocol;
this module runs it (BenchMARL's Algorithm / Experiment split):

    config → validate → seed → env → Algorithm(cfg, env) → resume | init_from → run dir
    for each iteration: algorithm.iteration() → divergence check → log → evaluate (best.pt) → last.pt

The protocol, in full (``Algorithm`` documents each member):

    name, config_cls, metrics, state_keys        "mappo", MAPPOConfig, its metrics.csv columns, checkpoint keys
    Algorithm(cfg, env)                          builds nets, optimisers, normalisers, rollout state (seeded)
    actor, critic, steps_per_iteration           the policy, the critic, env steps per iteration
    iteration(i, n, on_env_steps) -> metrics     collect and update once
    state_dict() / load_state_dict(state, path)  everything beyond the actor, for exact resume
    transfer(ckpt, path) -> str                  init_from its own kind of checkpoint: what besides the actor fits
    value_critic() -> (V or None, normaliser)    for recordings' value plots

This module owns the loop: the evaluation schedule and ``best.pt``, Ctrl-C / SIGTERM, divergence, and logging
(metrics.csv, TensorBoard, curves.png, tqdm). The shared configs (``ExperimentConfig``) and the protocol
(``Algorithm``) sit below it and below both algorithms in ``config.py``; run directories, resume, transfer and
checkpoint assembly in ``runs.py``; collection in ``collector.py``.
"""

from __future__ import annotations

import contextlib
import math
import os
import signal
import threading
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import torch
from tqdm.auto import tqdm

from hgap_mj.algos.checkpoint import (
    CheckpointError,
    save_checkpoint,
)
from hgap_mj.algos.config import Algorithm
from hgap_mj.algos.evaluation import EvalObserver, EvalResult, evaluate_policy
from hgap_mj.algos.runlog import RunLogger
from hgap_mj.algos.runs import (
    default_run_dir,
    find_run_to_resume,
    make_checkpoint,
    resolved_config,
    resume_run,
    transfer_weights,
)
from hgap_mj.atomic import atomic_write_text, remove_stale
from hgap_mj.env import TaskSpec, VecEnv
from hgap_mj.kernels import kernel_settings


EVAL_METRICS = ("eval/win_rate", "eval/win_ci_low", "eval/win_ci_high", "eval/return", "eval/return_ci_low",
                "eval/return_ci_high", "eval/episode_length", "perf/eval_s")
"""Columns of metrics.csv after the algorithm's: the evaluation's, on the iterations that evaluate."""
TIMING_COLUMNS = ("wall_time", "perf/sps", "perf/agent_sps", "perf/env_s", "perf/inference_s", "perf/learn_s", "perf/eval_s")
"""Columns that depend on the machine's speed, not on the run's numbers."""
DIVERGED_ITERATIONS = 3
"""A run stops once this many consecutive iterations had only non-finite updates."""


# ============================================================================ the training loop
class DivergedError(RuntimeError):
    """Training diverged: losses or gradients stayed non-finite; the last good checkpoint is kept."""


def _interrupt(signum: int, frame: Any) -> None:
    raise KeyboardInterrupt(f"signal {signum}")


def train(algorithm: type[Algorithm], config: Any, callback: Callable[[int, dict[str, Any]], None] | None = None,
          eval_observer: Callable[..., contextlib.AbstractContextManager[EvalObserver | None]] | None = None
          ) -> dict[str, Any]:
    """Trains ``algorithm``; returns the run directory, the last evaluation and the last iteration's metrics.

    Args:
        algorithm: The algorithm class (``MAPPO``).
        config: Its config (``algorithm.config_cls``), or a dict / OmegaConf config of its fields.
        callback: Called as ``callback(iteration, metrics)`` after every iteration's checkpoint
            snapshot (tests use it to interrupt a run; ``viz`` can stream the metrics from it).
        eval_observer: Called around every evaluation as ``with eval_observer(actor, eval_env, env_steps,
            critic=critic, value_norm=value_norm, run_dir=run_dir) as observer: evaluate_policy(...,
            observer=observer)``, e.g. ``viz.hooks.EvalRecorder(every=k).evaluation`` to record evaluation
            episodes; it yields an ``EvalObserver`` or None.

    Raises:
        ValueError: Bad config or task overrides (before any work starts).
        CheckpointError: Unusable ``init_from`` / resume checkpoint.
        DivergedError: After saving the last good state to checkpoints/last.pt.
        KeyboardInterrupt: After saving checkpoints/last.pt and closing the progress bar.
    """
    # ---- config, task and seeding: everything that can be wrong fails here, before any work
    cfg = algorithm.config_cls.from_any(config)
    task = TaskSpec.from_config(cfg.task)
    torch.set_num_threads(cfg.torch_threads or os.cpu_count() or 1)  # the env is idle while torch runs
    torch.manual_seed(cfg.seed)
    np.random.seed(cfg.seed % 2**32)

    # ---- env and the algorithm (nets, optimisers, normalisers, rollout state)
    env = VecEnv(task, cfg.num_envs, cfg.env_threads, seed=cfg.seed)
    algo = algorithm(cfg, env)
    actor = algo.actor
    resolved = resolved_config(cfg, task, actor, algo.critic)
    steps_per_iter = algo.steps_per_iteration
    num_iterations = math.ceil(cfg.total_steps / steps_per_iter)
    progress: dict[str, Any] = {"iteration": 0, "env_steps": 0, "best_win_rate": -1.0, "best_return": -math.inf,
                                "last_eval_env_steps": -1, "wall_time": 0.0}

    # ---- resume (same run) or init_from (transfer); both fully checked before the run dir is touched
    if cfg.run_dir and Path(cfg.run_dir).exists() and not Path(cfg.run_dir).is_dir():
        raise CheckpointError(f"run_dir {cfg.run_dir!r} is a file; pass a directory (new, or the run to resume)")
    if cfg.resume:
        run_dir = Path(cfg.run_dir) if cfg.run_dir else find_run_to_resume(task.name, algo.name, actor.name, cfg.seed)
        progress.update(resume_run(run_dir, algo, resolved))
        if progress["iteration"] >= num_iterations:  # nothing to train: say so, and leave every file as it is
            print(f"resume=true: {run_dir} has already trained {progress['env_steps']:,} env steps "
                  f"({progress['iteration']} iterations), at least total_steps={cfg.total_steps:,}; nothing to do. "
                  "Pass a larger total_steps to train further")
            return {"run_dir": str(run_dir), "eval": None, "metrics": {}, "iterations": progress["iteration"]}
        print(f"resuming {run_dir} at iteration {progress['iteration']} ({progress['env_steps']:,} env steps)")
    else:
        if cfg.init_from:
            print(transfer_weights(Path(cfg.init_from), env, algo))
        run_dir = Path(cfg.run_dir) if cfg.run_dir else default_run_dir(task.name, algo.name, actor.name, cfg.seed)
        if run_dir.is_dir() and any(run_dir.iterdir()):
            held = sorted(p.name for p in run_dir.iterdir())
            raise CheckpointError(
                f"run_dir {str(run_dir)!r} is not empty ({', '.join(held[:5])}{', ...' if len(held) > 5 else ''}); a new "
                "run would overwrite its files. Pass resume=true to continue the run in it, or choose another run_dir"
            )
    resolved["run_dir"] = str(run_dir)
    resolved["resume"] = cfg.resume

    # ---- run directory: the full resolved config is printed and saved first
    from omegaconf import OmegaConf

    ckpt_dir = run_dir / "checkpoints"
    ckpt_dir.mkdir(parents=True, exist_ok=True)
    for final in (ckpt_dir / "last.pt", ckpt_dir / "best.pt", run_dir / "config.yaml", run_dir / "metrics.csv",
                  run_dir / "curves.png"):
        remove_stale(final)  # temporary files a crashed write left behind
    yaml_text = OmegaConf.to_yaml(OmegaConf.create(resolved))
    print(f"run directory: {run_dir}\n--- config ---\n{yaml_text}--------------")
    print("cpu kernels:", " ".join(f"{k}={v}" for k, v in kernel_settings().items()), "(hgap_mj.kernels)")
    atomic_write_text(run_dir / "config.yaml", yaml_text)  # on resume: the same config, with resume=true and the new budget
    stop_at = cfg.eval.stop_at if env.scenario.has_wins and cfg.eval.every > 0 else None
    if cfg.eval.stop_at is not None:
        why = f"task {task.name!r} has no wins" if not env.scenario.has_wins else "eval.every=0 evaluates only at the end"
        print(f"eval.stop_at={stop_at}: the run ends at the first evaluation (every {cfg.eval.every:,} env steps) that "
              "wins that share of its episodes, or at total_steps" if stop_at is not None else
              f"eval.stop_at={cfg.eval.stop_at} does not apply ({why}): the run trains to total_steps")
    scenario_keys = env.scenario.episode_info  # spread: train/coverage and eval/coverage
    logger = RunLogger(run_dir, (*algo.metrics, *(f"train/{k}" for k in scenario_keys), *EVAL_METRICS,
                                 *(f"eval/{k}" for k in scenario_keys)),
                       resume_iteration=progress["iteration"] if cfg.resume else None, tensorboard=cfg.tensorboard)
    eval_env = VecEnv(task, min(cfg.eval.num_envs, cfg.eval.episodes), cfg.env_threads)
    eval_seed = cfg.eval.seed if cfg.eval.seed is not None else cfg.seed + 1_000_000
    last_eval: EvalResult | None = None
    metrics: dict[str, Any] = {}
    start_wall = time.time() - progress["wall_time"]  # wall time accumulates across resumes

    def snapshot() -> dict[str, Any]:
        bad = [name for net in (actor, algo.critic) for name, p in net.state_dict().items()
               if p.is_floating_point() and not torch.isfinite(p).all()]
        if bad:  # never checkpoint non-finite weights: the previous snapshot stays the one to save
            raise DivergedError(f"non-finite weights ({', '.join(bad[:4])}{', ...' if len(bad) > 4 else ''}) after "
                                f"iteration {progress['iteration']}; checkpoints/last.pt keeps the last good state")
        return make_checkpoint(resolved, env, algo, progress)

    def evaluate_now(row: dict[str, Any]) -> None:
        nonlocal last_eval
        t0 = time.perf_counter()
        critic, value_norm = algo.value_critic()
        watching = (eval_observer(actor, eval_env, progress["env_steps"], critic=critic, value_norm=value_norm,
                                  run_dir=run_dir) if eval_observer is not None else contextlib.nullcontext())
        with watching as observer:
            res = evaluate_policy(actor, eval_env, cfg.eval.episodes, eval_seed, cfg.eval.deterministic, observer)
        row.update({"eval/win_rate": res.win_rate, "eval/win_ci_low": res.win_ci_low, "eval/win_ci_high": res.win_ci_high,
                    "eval/return": res.mean_return, "eval/return_ci_low": res.return_ci_low,
                    "eval/return_ci_high": res.return_ci_high, "eval/episode_length": res.mean_length,
                    "perf/eval_s": time.perf_counter() - t0, **{f"eval/{k}": v for k, v in res.scenario_info.items()}})
        last_eval = res
        progress["last_eval_env_steps"] = progress["env_steps"]
        if (res.win_rate, res.mean_return) > (progress["best_win_rate"], progress["best_return"]):
            progress["best_win_rate"], progress["best_return"] = res.win_rate, res.mean_return
            save_checkpoint(ckpt_dir / "best.pt", snapshot())
        tqdm.write(f"[eval @ {progress['env_steps']:,} env steps] {res.summary(eval_env.scenario.has_wins)}")

    bar = tqdm(total=num_iterations * steps_per_iter, initial=progress["env_steps"], unit="step", unit_scale=True,
               dynamic_ncols=True, disable=not cfg.progress, desc=f"{algo.name} {task.name} {actor.name}",
               smoothing=0.0, mininterval=1.0)  # rate = run average (rollouts are fast, updates are not): honest ETA
    boundary = snapshot()
    diverged = 0  # consecutive iterations whose updates were all skipped
    previous_sigterm = None
    if threading.current_thread() is threading.main_thread():  # schedulers stop jobs with SIGTERM: save like Ctrl-C
        previous_sigterm = signal.signal(signal.SIGTERM, _interrupt)
    try:
        if progress["iteration"] == 0:
            if cfg.eval.at_start and progress["last_eval_env_steps"] < 0:
                row = {"iteration": 0, "env_steps": 0, "agent_steps": 0, "wall_time": 0.0}
                evaluate_now(row)
                logger.log(row)
                boundary = snapshot()
            save_checkpoint(ckpt_dir / "last.pt", boundary)  # a run killed early can still be resumed
        for iteration in range(progress["iteration"] + 1, num_iterations + 1):
            stats = algo.iteration(iteration, num_iterations, bar.update)
            skipped_all = stats["stats/updates"] == 0 and stats["stats/skipped_updates"] > 0
            diverged = diverged + 1 if skipped_all else 0
            if diverged >= DIVERGED_ITERATIONS:
                raise DivergedError(
                    f"every update of the last {diverged} iterations had a non-finite loss or gradient (skipped): the run "
                    f"has diverged. checkpoints/last.pt keeps iteration {boundary['progress']['iteration']}, the last "
                    "good state; start again with smaller lr_actor / lr_critic or max_grad_norm")
            progress["iteration"] = iteration
            progress["env_steps"] = iteration * steps_per_iter
            progress["wall_time"] = time.time() - start_wall

            # ---- log, evaluate, checkpoint
            metrics = {"iteration": iteration, "env_steps": progress["env_steps"],
                       "agent_steps": progress["env_steps"] * env.num_agents, "wall_time": progress["wall_time"], **stats}
            every = cfg.eval.every
            evaluated = iteration == num_iterations or (
                every and progress["env_steps"] // every > max(progress["last_eval_env_steps"], 0) // every)
            if evaluated:
                evaluate_now(metrics)
            stop = bool(evaluated and iteration < num_iterations and stop_at is not None and last_eval is not None
                        and last_eval.win_rate >= stop_at)
            logger.log(metrics)
            win = metrics.get("train/win_rate", math.nan)
            bar.set_postfix(sps=f"{metrics.get('perf/sps', math.nan):.0f}", win="-" if math.isnan(win) else f"{win:.2f}",
                            eval=f"{last_eval.win_rate:.2f}" if last_eval else "-", refresh=False)
            boundary = snapshot()
            if iteration % cfg.checkpoint_every == 0 or iteration == num_iterations or stop:
                save_checkpoint(ckpt_dir / "last.pt", boundary)
                logger.plot()
            if callback is not None:
                callback(iteration, metrics)
            if stop:
                tqdm.write(f"eval.stop_at={stop_at}: the win rate reached {last_eval.win_rate:.2f} at "
                           f"{progress['env_steps']:,} env steps, so the run ends here (of total_steps={cfg.total_steps:,}); "
                           f"to train on: python -m train.{algo.name} resume=true run_dir={run_dir} eval.stop_at=null")
                break
    except DivergedError:
        save_checkpoint(ckpt_dir / "last.pt", boundary)
        raise
    except KeyboardInterrupt:
        save_checkpoint(ckpt_dir / "last.pt", boundary)
        bar.close()
        print(f"\ninterrupted: saved {ckpt_dir / 'last.pt'} at iteration {boundary['progress']['iteration']}; "
              f"continue with: python -m train.{algo.name} resume=true run_dir={run_dir}")
        raise
    finally:
        algo.close()
        if previous_sigterm is not None:
            signal.signal(signal.SIGTERM, previous_sigterm)
        bar.close()
        if logger.rows:
            logger.plot()
        logger.close()
    return {"run_dir": str(run_dir), "eval": last_eval.as_dict() if last_eval else None, "metrics": metrics,
            "iterations": progress["iteration"]}
