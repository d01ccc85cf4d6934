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

This module owns run directories (``runs/<task>/<algo>/<model>/<seed>-<time>``, never a non-empty one
for a new run), resume (same algorithm, same config up to ``RESUME_MAY_CHANGE``; bit-exact at the same
thread counts) and transfer (any algorithm's actor), the evaluation schedule and ``best.pt``, checkpoint
assembly (actor + ``state_dict()`` + torch's RNG), Ctrl-C / SIGTERM, divergence, logging (metrics.csv,
TensorBoard, curves.png, tqdm) and the config fields every trainer shares (``ExperimentConfig``).
"""

from __future__ import annotations

import contextlib
import copy
import dataclasses
import datetime as _dt
import importlib.util
import math
import os
import signal
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, ClassVar, Protocol, Self

import numpy as np
import torch
from tqdm.auto import tqdm

from hgap_mj.algos.checkpoint import (
    FORMAT,
    VERSION,
    CheckpointError,
    check_compatible,
    check_layout,
    check_model_config,
    load_checkpoint,
    load_weights,
    save_checkpoint,
)
from hgap_mj.algos.evaluation import EvalObserver, EvalResult, evaluate_policy
from hgap_mj.algos.normalizers import ValueNorm
from hgap_mj.algos.runlog import RunLogger
from hgap_mj.atomic import atomic_write_text, remove_stale
from hgap_mj.env import TaskSpec, VecEnv
from hgap_mj.kernels import kernel_settings
from hgap_mj.nets import AgentNet, ValueCritic
from hgap_mj.nets.critics import Critic


# ============================================================================ configuration
@dataclass
class EvalConfig:
    """Periodic deterministic evaluation."""

    every: int = 250_000
    """Evaluate every this many env steps (0: only at the end of the run)."""
    episodes: int = 100
    """Episodes per evaluation."""
    num_envs: int = 50
    """Arenas of the evaluation env (at most ``episodes`` are used)."""
    deterministic: bool = True
    """Act with the policy's mode (``HybridActionDist.mode``); false samples."""
    at_start: bool = True
    """Also evaluate the initial policy (env step 0) for the start of the curve."""
    seed: int | None = None
    """Seed of the evaluation episodes (the same episodes every time); None: ``seed + 1_000_000``."""


@dataclass
class RecordConfig:
    """Recording of evaluation episodes (rerun .rrd files under ``<run_dir>/recordings``; the entry point wires it)."""

    every: int = 0
    """Record an episode of every K-th evaluation (0: never; recording is then not installed at all)."""
    episodes: int = 1
    """Episodes per recording."""


@dataclass
class RayConfig:
    """Where ``distributed=ray`` runs its rollout workers."""

    address: str | None = None
    """Ray cluster to join (``ray.init(address=...)``, e.g. ``auto`` or ``ray://<head>:10001``); None starts a local
    Ray instance on this machine."""


@dataclass
class ExperimentConfig:
    """The fields every trainer shares; an algorithm's config extends it with its hyperparameters.

    The Hydra CLI sets the same names (``python -m train.mappo seed=3 eval.episodes=50``).
    """

    task: Any = field(default_factory=lambda: {"name": "arena_5v5"})
    """Task preset and overrides: ``{"name": <tasks/*.yaml>, <TaskSpec key>: value, ...}``."""
    model: Any = field(default_factory=lambda: {"name": "hgap"})
    """Agent network and its config: ``{"name": hgap|gru|hpn|updet|deepset, <net config key>: value}``."""
    critic: Any = field(default_factory=lambda: {"name": "mlp"})
    """Centralised critic and its config: ``{"name": mlp|hgap, ...}``. ``mlp`` (on the flat agent-specific
    state) by default: about 10× cheaper than ``hgap`` per sample, and it learned at least as fast (docs/training_defaults.md)."""

    seed: int = 0
    """Seeds everything: nets' initialisation, env, sampling, shuffling, evaluation."""
    total_steps: int = 10_000_000
    """Training budget in env steps (one per arena per control step; agent steps are N times more)."""
    num_envs: int = 64
    """B, arenas stepped together."""
    distributed: str = "none"
    """``none``: the learner's process steps the arenas; ``ray``: ``num_workers`` Ray actors step a shard of the
    ``num_envs`` arenas each and return their rollouts, while the learner updates and sends them its weights
    (MAPPO)."""
    num_workers: int = 1
    """Rollout workers with ``distributed=ray`` (one CPU each). Worker 0's arenas and sampling are seeded as the
    plain run's, so one worker reproduces the plain run exactly; each further worker draws from its own stream."""
    ray: RayConfig = field(default_factory=RayConfig)
    """Ray settings of ``distributed=ray``."""
    device: str = "cpu"
    """torch device of the learner (``cpu``, ``cuda``, ``cuda:<i>``): the nets, the optimisers' state, the
    rollout and replay buffers and the action-sampling generator live there; the env stays with its physics backend
    (``task.sim``) and its arrays cross once per step. Results depend on it (other kernels, another generator's
    stream), so a resume must keep it; checkpoints are written on the CPU and load on any device."""

    eval: EvalConfig = field(default_factory=EvalConfig)
    """Evaluation settings."""
    record: RecordConfig = field(default_factory=RecordConfig)
    """Recording of evaluation episodes."""
    run_dir: str | None = None
    """Run directory; None: ``runs/<task>/<algo>/<model>/<seed>-<time>``."""
    init_from: str | None = None
    """Checkpoint whose actor (and critic, when compatible) initialises this run: transfer across tasks."""
    resume: bool = False
    """Continue the run in ``run_dir`` (default: the latest of this algorithm for this task, model and seed)
    from last.pt."""
    checkpoint_every: int = 10
    """Write checkpoints/last.pt every this many iterations (also at the end and on Ctrl-C)."""
    torch_threads: int = 0
    """torch intra-op threads (0: all cores). torch and mujoco's threads take turns (the env is idle while the
    nets run), so both use every core; on a machine shared with other jobs, 1 avoids OpenMP stalls. Results
    depend on it, so a resume must keep it."""
    env_threads: int = 0
    """mujoco.batch threads (0: all cores)."""
    progress: bool = True
    """Show the tqdm progress bar."""
    tensorboard: bool = True
    """Write TensorBoard event files to the run directory."""

    @classmethod
    def from_any(cls, config: Any) -> Self:
        """A validated config of this class from an instance, a dict or an OmegaConf config.

        Unknown keys and wrongly typed values are rejected by OmegaConf against this dataclass.

        Raises:
            ValueError: On an unknown key, a wrong type or an invalid value, naming it.
        """
        from omegaconf import OmegaConf
        from omegaconf.errors import OmegaConfBaseException

        if isinstance(config, cls):
            config = dataclasses.asdict(config)
        try:
            merged = OmegaConf.merge(OmegaConf.structured(cls), config)
        except OmegaConfBaseException as err:
            raise ValueError(f"bad {cls.algorithm_label()} config: {err}") from None
        plain = OmegaConf.to_container(merged, resolve=True)
        plain["eval"] = EvalConfig(**plain["eval"])
        plain["record"] = RecordConfig(**plain["record"])
        plain["ray"] = RayConfig(**plain["ray"])
        for key in ("task", "model", "critic"):
            if not isinstance(plain[key], dict) or "name" not in plain[key]:
                raise ValueError(f"config {key!r} must be a mapping with a 'name' key, got {plain[key]!r}")
        cfg = cls(**plain)
        cfg.validate()
        return cfg

    @classmethod
    def algorithm_label(cls) -> str:
        """``MAPPO`` for ``MAPPOConfig``: how error messages name the config."""
        return cls.__name__.removesuffix("Config")

    def require(self, ok: bool, msg: str) -> None:
        """Raises ``ValueError("bad <algorithm> config: <msg>")`` unless ``ok``."""
        if not ok:
            raise ValueError(f"bad {self.algorithm_label()} config: {msg}")

    def validate(self) -> None:
        """Checks the value ranges of the shared fields (types are checked by OmegaConf); subclasses extend it.

        Raises:
            ValueError: Naming the field, its value and what is allowed.
        """
        need = self.require
        for name in ("total_steps", "num_envs", "checkpoint_every"):
            need(getattr(self, name) >= 1, f"{name} must be >= 1, got {getattr(self, name)}")
        for f in dataclasses.fields(self):
            value = getattr(self, f.name)
            need(not (isinstance(value, float) and not math.isfinite(value)),
                 f"{f.name} must be a finite number, got {value}")
        need(self.eval.every >= 0, f"eval.every must be >= 0, got {self.eval.every}")
        need(self.eval.episodes >= 1 and self.eval.num_envs >= 1, "eval.episodes and eval.num_envs must be >= 1")
        need(self.record.every >= 0 and self.record.episodes >= 1, "record.every must be >= 0 and record.episodes >= 1")
        need(self.torch_threads >= 0 and self.env_threads >= 0, "torch_threads and env_threads must be >= 0")
        need(self.distributed in ("none", "ray"), f"distributed must be none or ray, got {self.distributed!r}")
        need(self.num_workers >= 1, f"num_workers must be >= 1, got {self.num_workers}")
        need(self.distributed == "ray" or self.num_workers == 1,
             f"num_workers={self.num_workers} needs distributed=ray (rollout workers are Ray actors)")
        need(self.distributed != "ray" or importlib.util.find_spec("ray") is not None,
             'distributed=ray needs Ray: pip install -e ".[ray]" (or pip install ray==2.61.0)')
        need(self.num_workers <= self.num_envs,
             f"num_workers ({self.num_workers}) must be at most num_envs ({self.num_envs}): each worker steps a shard")
        problem = device_problem(self.device)
        need(problem is None, problem or "")
        need(not (self.resume and self.init_from), "resume=true continues a run from its own last.pt; drop init_from")


def device_problem(name: str) -> str | None:
    """Why ``name`` is not a torch device this machine can train on (None: it is one)."""
    try:
        dev = torch.device(name)
    except (RuntimeError, TypeError):
        return f"device must be a torch device (cpu, cuda, cuda:<i>), got {name!r}"
    if dev.type == "cuda":
        count = torch.cuda.device_count()
        if count == 0:
            return (f"device={name}, but torch sees no CUDA GPU (torch {torch.__version__}: torch.cuda.is_available() "
                    "is False). Install a CUDA build of torch on a GPU machine, or use device=cpu")
        if dev.index is not None and dev.index >= count:
            return f"device={name}, but torch sees {count} CUDA GPU(s): use cuda:0 .. cuda:{count - 1}"
    elif dev.type != "cpu":  # mps has no float64, which the value normaliser keeps its moments in
        return f"device={name!r}: the learner runs on cpu or cuda[:<i>]"
    return None


RESUME_MAY_CHANGE = ("resume", "run_dir", "init_from", "total_steps", "eval", "record", "checkpoint_every",
                     "env_threads", "progress", "tensorboard", "ray")
"""Config keys a resumed run may change; any other difference is an error (it would not be the same run).
``total_steps`` may grow to extend a run (an LR schedule then differs from the original one). The physics
does not depend on ``env_threads``; torch's reductions do depend on ``torch_threads`` and ``device``, which must
stay. ``ray`` says where the workers run (a run may move to another cluster); ``num_workers`` must stay."""

EVAL_METRICS = ("eval/win_rate", "eval/win_ci_low", "eval/win_ci_high", "eval/return", "eval/return_ci_low",
                "eval/return_ci_high", "eval/episode_length", "perf/eval_s")
"""Columns of metrics.csv after the algorithm's: the evaluation's, on the iterations that evaluate."""
TIMING_COLUMNS = ("wall_time", "perf/sps", "perf/agent_sps", "perf/env_s", "perf/inference_s", "perf/learn_s", "perf/eval_s")
"""Columns that depend on the machine's speed, not on the run's numbers."""
DIVERGED_ITERATIONS = 3
"""A run stops once this many consecutive iterations had only non-finite updates."""


# ============================================================================ the algorithm protocol
class Algorithm(Protocol):
    """What ``train`` needs from an algorithm (``hgap_mj.algos.mappo.MAPPO`` is one).

    ``Algorithm(cfg, env)`` builds everything from the seeded torch RNG (nets, optimisers, normalisers, the
    state its rollouts carry); ``train`` then loads a resumed run's state or an ``init_from``'s weights
    into it, and calls ``iteration`` until the budget is spent.
    """

    name: ClassVar[str]
    """The ``<algo>`` of run paths and the checkpoint's ``algo``; its trainer is ``python -m train.<name>``."""
    config_cls: ClassVar[type[ExperimentConfig]]
    """Its config dataclass."""
    metrics: ClassVar[tuple[str, ...]]
    """The metrics ``iteration`` returns, in metrics.csv order. They include ``stats/updates`` and
    ``stats/skipped_updates`` (updates applied, and skipped as non-finite): ``DIVERGED_ITERATIONS``
    iterations in a row that skipped updates and applied none stop the run."""
    state_keys: ClassVar[tuple[str, ...]]
    """The checkpoint keys ``state_dict`` returns (their types are checked before a resume loads them)."""
    steps_per_iteration: int
    """Env steps (one per arena per control step) an ``iteration`` takes."""
    actor: AgentNet
    """The policy: evaluated, saved as the checkpoint's ``actor`` (all that ``train.evaluate`` and
    ``viz.record`` need), transferred by ``init_from``."""
    critic: Critic
    """Its centralised critic, built from ``cfg.critic``; its name and config go into the checkpoint."""

    def __init__(self, cfg: Any, env: VecEnv) -> None: ...

    def iteration(self, iteration: int, num_iterations: int, on_env_steps: Callable[[int], None]) -> dict[str, float]:
        """Collects experience and updates (iteration 1..num_iterations); returns ``metrics``' values.

        ``on_env_steps(n)`` reports progress as it goes (the bar).
        """

    def state_dict(self) -> dict[str, Any]:
        """Everything beyond the actor that continues the run exactly (tensors and plain data, ``state_keys``)."""

    def load_state_dict(self, state: dict[str, Any], path: Path) -> None:
        """Restores ``state_dict()`` from the checkpoint ``state`` read from ``path``.

        Raises:
            CheckpointError: If it does not fit this run.
        """

    def transfer(self, ckpt: dict[str, Any], path: Path) -> str:
        """``init_from`` a checkpoint of this algorithm whose actor is loaded: takes what else fits (critic,
        normalisers); returns what it took, for the log line."""

    def value_critic(self) -> tuple[ValueCritic | None, ValueNorm | None]:
        """A state-value critic and its normaliser, for recordings' value plots; ``(None, None)`` if it has none."""

    def close(self) -> None:
        """Releases what the algorithm started beside this process (MAPPO's data-parallel helpers); idempotent."""


# ============================================================================ runs and checkpoints
def to_plain(x: Any) -> Any:
    """Tuples to lists, recursively (plain YAML / weights_only-safe metadata)."""
    if isinstance(x, dict):
        return {k: to_plain(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [to_plain(v) for v in x]
    return x


def resolved_config(cfg: ExperimentConfig, task: TaskSpec, actor: AgentNet, critic: Critic) -> dict[str, Any]:
    """The full config as plain data: every task, model and critic key spelled out."""
    d = to_plain(dataclasses.asdict(cfg))
    d["task"] = to_plain(dataclasses.asdict(task))
    d["model"] = {"name": actor.name, **{k: v for k, v in actor.config.items() if k != "feature_names"}}
    d["critic"] = {"name": critic.name, **{k: v for k, v in critic.config.items() if k != "feature_names"}}
    return d


def host_copy(x: Any) -> Any:
    """A deep copy with every tensor on the CPU: checkpoints hold no device memory and load on any device."""
    if isinstance(x, dict):
        return {k: host_copy(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return type(x)(host_copy(v) for v in x)
    if isinstance(x, torch.Tensor):
        return x.detach().to("cpu", copy=True)
    return copy.deepcopy(x)


def make_checkpoint(resolved: dict[str, Any], env: VecEnv, algo: Algorithm, progress: dict[str, Any]) -> dict[str, Any]:
    """A self-contained checkpoint dict (tensors, all on the CPU, and plain metadata only)."""
    return host_copy({
        "format": FORMAT, "version": VERSION, "algo": algo.name,
        "model": {"name": resolved["model"]["name"], "config": {k: v for k, v in resolved["model"].items() if k != "name"}},
        "critic": {"name": resolved["critic"]["name"], "config": {k: v for k, v in resolved["critic"].items() if k != "name"}},
        "feature_names": env.feature_names(),
        "obs_dims": {"own_dim": env.own_dim, "entity_dim": env.entity_dim, "num_entities": env.num_entities,
                     "num_agents": env.num_agents},
        "task": resolved["task"], "config": resolved, "progress": dict(progress),
        "actor": algo.actor.state_dict(), **algo.state_dict(),
        "rng": {"torch": torch.get_rng_state()},
    })


def default_run_dir(task: str, algo: str, model: str, seed: int) -> Path:
    """``runs/<task>/<algo>/<model>/<seed>-<YYYYmmdd-HHMMSS>``, with a ``-k`` suffix if that exists already."""
    base = Path("runs") / task / algo / model / f"{seed}-{_dt.datetime.now():%Y%m%d-%H%M%S}"
    path, k = base, 1
    while path.exists():
        path, k = base.with_name(f"{base.name}-{k}"), k + 1
    return path


def find_run_to_resume(task: str, algo: str, model: str, seed: int) -> Path:
    """The latest ``runs/<task>/<algo>/<model>/<seed>-*`` with a checkpoints/last.pt: never another algorithm's.

    Raises:
        CheckpointError: If there is none.
    """
    parent = Path("runs") / task / algo / model
    runs = sorted((p for p in parent.glob(f"{seed}-*") if (p / "checkpoints" / "last.pt").is_file()),
                  key=lambda p: (p / "checkpoints" / "last.pt").stat().st_mtime)
    if not runs:
        raise CheckpointError(f"resume=true found no run with checkpoints/last.pt under {parent}/{seed}-*; "
                              "pass run_dir=<the run's directory>")
    return runs[-1]


TASK_DEFAULTS = to_plain(dataclasses.asdict(TaskSpec()))
"""Every task key's default: a key that TaskSpec gained after a run started (``task.sim``) is absent from the run's
config, and resuming it at its default continues the same run."""
NEWER_DEFAULTS = {"device": "cpu", "distributed": "none", "num_workers": 1, "learn_processes": 1}
"""Config keys added after runs were started, with the value those runs had: such a run resumes at that value."""


def check_resume(saved: dict[str, Any], now: dict[str, Any], path: Path) -> None:
    """Raises unless ``now`` equals the checkpoint's config up to ``RESUME_MAY_CHANGE`` keys, and keys newer than the
    run at their defaults (``TASK_DEFAULTS``, ``NEWER_DEFAULTS``).

    Differences inside a group (``task``, ``model``, ``critic``) are named key by key (``task.sight_radius``).
    """
    diff = []
    for k in sorted(set(saved) | set(now)):
        a, b = saved.get(k), now.get(k)
        if k in RESUME_MAY_CHANGE or a == b or (k not in saved and k in NEWER_DEFAULTS and b == NEWER_DEFAULTS[k]):
            continue
        if isinstance(a, dict) and isinstance(b, dict):
            diff += [f"{k}.{sub}: {a.get(sub)!r} (run) vs {b.get(sub)!r} (now)"
                     for sub in sorted(set(a) | set(b)) if a.get(sub) != b.get(sub)
                     and not (k == "task" and sub not in a and b.get(sub) == TASK_DEFAULTS.get(sub))]
        elif k not in saved and k in NEWER_DEFAULTS:
            diff.append(f"{k}: not in the run's config (it predates the key; the run had {NEWER_DEFAULTS[k]!r}) vs "
                        f"{b!r} (now): pass {k}={NEWER_DEFAULTS[k]}")
        else:
            diff.append(f"{k}: {a!r} (run) vs {b!r} (now)")
    if diff:
        raise CheckpointError(
            f"resume=true continues {str(path)!r} with the config it was started with, but these differ:\n  "
            + "\n  ".join(diff)
            + "\nDrop those overrides to resume, or start a new run (init_from=<checkpoint> starts from its weights)"
        )


def resume_run(run_dir: Path, algo: Algorithm, resolved: dict[str, Any]) -> dict[str, Any]:
    """Loads ``run_dir``'s last.pt into ``algo`` and torch's RNG, sets ``resolved``'s init_from to the run's own;
    returns the checkpoint's progress.

    Raises:
        CheckpointError: No last.pt, another algorithm's run, another config, or a state that does not fit.
    """
    last = run_dir / "checkpoints" / "last.pt"
    if not last.is_file():
        raise CheckpointError(f"resume=true: {str(run_dir)!r} holds no checkpoints/last.pt, so there is no run to "
                              "continue there; pass run_dir=<a run directory with checkpoints/last.pt>, or drop "
                              "resume=true to start a new run")
    ckpt = load_checkpoint(last)
    if ckpt["algo"] != algo.name:
        raise CheckpointError(
            f"resume=true: {str(last)!r} is a {ckpt['algo']} run, not {algo.name}; continue it with "
            f"python -m train.{ckpt['algo']} resume=true run_dir={run_dir}, or start a new {algo.name} run "
            "(init_from=<checkpoint> starts from its actor)")
    check_layout(ckpt, last, (*algo.state_keys, "rng"))
    check_resume(ckpt["config"], resolved, last)
    resolved["init_from"] = ckpt["config"].get("init_from")  # the weights the run began from, kept across resumes
    load_weights(algo.actor, ckpt["actor"], last, "actor")
    algo.load_state_dict(ckpt, last)
    torch.set_rng_state(ckpt["rng"]["torch"])
    return ckpt["progress"]


def transfer_weights(src: Path, env: VecEnv, algo: Algorithm) -> str:
    """``init_from``: loads a checkpoint's actor for ``env``, and what else the algorithm takes from its own.

    Entity-set nets (hgap, hpn, updet, deepset) load on any team size; gru only on the same M. Another
    algorithm's actor is loaded too (same policy interface), but nothing else of its. Optimiser state
    and progress are never taken over: the new run starts at iteration 0.

    Returns:
        A one-line description of what was loaded.

    Raises:
        CheckpointError: Wrong model, different architecture or features, gru across entity counts.
    """
    ckpt = load_checkpoint(src)
    check_compatible(ckpt, src, env.feature_names(), env.num_entities, env.task.name, model_name=algo.actor.name)
    check_model_config(ckpt, src, {k: v for k, v in algo.actor.config.items() if k != "feature_names"})
    load_weights(algo.actor, ckpt["actor"], src, "actor")
    trained = f"trained on {ckpt['task']['name']!r}"
    if ckpt["algo"] != algo.name:
        return (f"init_from {src}: actor loaded ({trained} by {ckpt['algo']}); everything else starts fresh "
                f"(a {ckpt['algo']} critic is not a {algo.name} one)")
    return f"init_from {src}: actor loaded ({trained}); {algo.transfer(ckpt, src)}"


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
            if iteration == num_iterations or (every and progress["env_steps"] // every > max(progress["last_eval_env_steps"], 0) // every):
                evaluate_now(metrics)
            logger.log(metrics)
            win = metrics.get("train/win_rate", math.nan)
            bar.set_postfix(sps=f"{metrics.get('perf/sps', math.nan):.0f}", win="-" if math.isnan(win) else f"{win:.2f}",
                            eval=f"{last_eval.win_rate:.2f}" if last_eval else "-", refresh=False)
            boundary = snapshot()
            if iteration % cfg.checkpoint_every == 0 or iteration == num_iterations:
                save_checkpoint(ckpt_dir / "last.pt", boundary)
                logger.plot()
            if callback is not None:
                callback(iteration, metrics)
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
            "iterations": num_iterations}
