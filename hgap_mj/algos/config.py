"""The configs every trainer shares and the ``Algorithm`` protocol: the bottom floor of ``algos/``.

An algorithm's config extends ``ExperimentConfig`` with its hyperparameters; ``experiment.train`` runs any class that
follows ``Algorithm``. Neither algorithm imports the runner, and the runner imports neither algorithm.
"""

from __future__ import annotations

import dataclasses
import importlib.util
import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, ClassVar, Protocol, Self

import torch

from hgap_mj.algos.normalizers import ValueNorm
from hgap_mj.env import VecEnv
from hgap_mj.nets import AgentNet, ValueCritic
from hgap_mj.nets.critics import Critic
from hgap_mj.provenance import KEYS as PROVENANCE_KEYS


# ============================================================================ configuration
@dataclass
class EvalConfig:
    """Periodic deterministic evaluation."""

    every: int = 128_000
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
    stop_at: float | None = 0.95
    """End the run at the first periodic evaluation whose win rate reaches this (None: train to ``total_steps``;
    tasks without wins, such as spread, always train to it). The schedules (learning rate, move-std bound) still
    span ``total_steps``, so a stopped run is the first part of the full one, and ``resume=true eval.stop_at=null``
    trains it on. Fixed-budget comparisons (``train.compare`` suites) set it to null."""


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

        Unknown keys and wrongly typed values are rejected by OmegaConf against this dataclass. A run's saved
        config is taken as it is: its provenance records (``hgap_mj.provenance.KEYS``) are not settings and are
        dropped.

        Raises:
            ValueError: On an unknown key, a wrong type or an invalid value, naming it.
        """
        from omegaconf import OmegaConf
        from omegaconf.errors import OmegaConfBaseException

        if isinstance(config, cls):
            config = dataclasses.asdict(config)
        elif isinstance(config, Mapping) or OmegaConf.is_dict(config):
            config = {k: v for k, v in config.items() if k not in PROVENANCE_KEYS}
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
        stop_at = self.eval.stop_at
        need(stop_at is None or 0.0 < stop_at <= 1.0, f"eval.stop_at is a win rate in (0, 1] (or null), got {stop_at}")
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


def to_plain(x: Any) -> Any:
    """Tuples to lists, recursively (plain YAML / weights_only-safe metadata)."""
    if isinstance(x, dict):
        return {k: to_plain(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [to_plain(v) for v in x]
    return x
