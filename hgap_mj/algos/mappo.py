"""MAPPO (Yu et al. 2022) with recurrent entity-set policies on hgap-mj, in one file, top to bottom.

    config → validate → seed → env, nets, optimisers → resume | init_from → run dir
    for each iteration:
        rollout: T steps of B arenas, continuing their running episodes and hidden states,
                 actions sampled from TanhNormal(move) × MaskedCategorical(engage)
        critic: values of every state of the rollout in large batches, bootstrap on truncation
        GAE (γ, λ), value-normaliser update, advantage normalisation over alive agents
        PPO: epochs × minibatches of whole (chunk, arena) sequences, separate Adam for actor/critic
        log (metrics.csv, TensorBoard, tqdm), evaluate, checkpoint

Details, after the MAPPO reference implementation (``marlbenchmark/on-policy``):

* **Centralised critic** on the agent-specific global state (``VecEnv.state()``: own features and
  the true, unmasked rows of every entity). It is feed-forward, so its values are computed after
  the rollout for all ``(T+1)·B·N`` states at once, which is much cheaper than per step.
* **Bootstrapping**: an episode that ends by *termination* (a team wiped out) has value 0 after its
  last step; one that is *truncated* by the time limit bootstraps with the critic's value of its
  final state (``info["final_state"]``); the last step of a rollout bootstraps with the value of
  the state the next rollout continues from. An arena whose physics *faulted* is never
  bootstrapped from its (non-finite) state: its last step gets no advantage and counts in no loss
  or statistic (it is marked inactive).
* **Rollouts carry over**: arenas are not reset between iterations, so ``rollout_length`` (T) is
  far shorter than an episode and there are many more policy updates per env step (the MAPPO
  reference does the same).
* **Recurrence**: hidden states are reset to zero at every episode start, in the rollout and in
  training; training unrolls the actor over chunks of ``chunk_length`` steps starting from the
  hidden states recorded in the rollout (MAPPO's ``data_chunk_length``).
* **Active masks**: an agent that is dead when it acts contributes nothing to the policy, entropy
  and value losses, nor to the advantage statistics.
* **Losses**: clipped surrogate; clipped Huber value loss on normalised targets; one entropy bonus
  per action part (``ent_coef_move``, ``ent_coef_engage``). The engage mask restricts the
  categorical in sampling and in training, so the ratio is that of the masked distribution.
* **Optimisation**: separate Adam for actor and critic, gradient-norm clipping, linear LR annealing.
  Orthogonal initialisation is done by the networks themselves (``hgap_mj.nets.layers``).

**Reproducibility and exact resume.** A checkpoint taken at an iteration boundary (``last.pt``,
also written on Ctrl-C and SIGTERM) holds the whole state of the run: networks, optimisers, the
value normaliser, ``VecEnv.get_state()`` (physics rows, env arrays and the env RNG), the actors'
hidden states and the action-sampling RNG; minibatch shuffling is derived from ``(seed,
iteration)``. ``resume=true`` therefore reproduces the uninterrupted curve bit for bit, at the same
thread counts (torch reductions depend on the thread count, so resume refuses another
``torch_threads``).
"""

from __future__ import annotations

import contextlib
import copy
import signal
import threading
import dataclasses
import datetime as _dt
import math
import os
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch import Tensor
from tqdm.auto import tqdm

from hgap_mj.algos.acting import act, obs_tensors, reset_hidden
from hgap_mj.algos.buffers import Rollout, compute_gae, minibatch_units
from hgap_mj.algos.checkpoint import (
    FORMAT,
    RESUME_KEYS,
    VERSION,
    CheckpointError,
    check_compatible,
    check_layout,
    check_model_config,
    load_checkpoint,
    load_weights,
    observation_space,
    save_checkpoint,
)
from hgap_mj.algos.evaluation import EvalResult, evaluate_policy
from hgap_mj.atomic import atomic_write_text, remove_stale
from hgap_mj.algos.normalizers import ValueNorm, masked_mean, normalize_advantages
from hgap_mj.algos.runlog import RunLogger
from hgap_mj.env import TaskSpec, VecEnv, load_task
from hgap_mj.nets import AgentNet, HybridActionDist, ValueCritic, build_agent, build_critic
from hgap_mj.nets.base import unroll_steps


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
class MAPPOConfig:
    """Everything a MAPPO run needs. The Hydra CLI sets the same names (``python -m train.mappo lr_actor=3e-4``)."""

    task: Any = field(default_factory=lambda: {"name": "arena_5v5"})
    """Task preset and overrides: ``{"name": <tasks/*.yaml>, <TaskSpec key>: value, ...}``."""
    model: Any = field(default_factory=lambda: {"name": "hgap"})
    """Agent network and its config: ``{"name": hgap|gru|hpn|updet|deepset, <net config key>: value}``."""
    critic: Any = field(default_factory=lambda: {"name": "mlp"})
    """Centralised value critic and its config: ``{"name": mlp|hgap, ...}``. ``mlp`` (on the flat agent-specific
    state) by default: about 10× cheaper than ``hgap`` per sample, and it learned at least as fast (README)."""

    seed: int = 0
    """Seeds everything: nets' initialisation, env, sampling, shuffling, evaluation."""
    total_steps: int = 10_000_000
    """Training budget in env steps (one per arena per control step; agent steps are N times more)."""
    num_envs: int = 64
    """B, arenas stepped together."""
    rollout_length: int = 50
    """T, control steps per arena per iteration (a multiple of chunk_length); episodes carry over between
    iterations, so T is much shorter than an episode."""

    gamma: float = 0.99
    """Discount."""
    gae_lambda: float = 0.95
    """GAE λ."""
    epochs: int = 5
    """PPO epochs over each rollout."""
    minibatch_size: int = 4096
    """Agent steps per minibatch, rounded to whole (chunk, arena) units (4 minibatches of a default rollout:
    twice the updates of 8192 per sample, which learned faster; README)."""
    chunk_length: int = 10
    """L, length of the recurrent training sequences (must divide T)."""
    clip_coef: float = 0.2
    """PPO ratio clip ε."""
    value_clip_coef: float = 0.0
    """Clip of the value change per update, in normalised units (0 disables value clipping: with 0.2 most
    targets lay out of reach of one update and the critic lagged)."""
    huber_delta: float = 10.0
    """Huber loss threshold of the value loss."""
    value_loss_coef: float = 1.0
    """Weight of the value loss (the critic has its own optimiser, so this scales its step)."""
    ent_coef_move: float = 0.0
    """Entropy bonus of the Gaussian move part."""
    ent_coef_engage: float = 0.01
    """Entropy bonus of the masked categorical engage part."""
    lr_actor: float = 5e-4
    """Actor Adam learning rate."""
    lr_critic: float = 5e-4
    """Critic Adam learning rate."""
    adam_eps: float = 1e-5
    """Adam ε of both optimisers."""
    weight_decay: float = 0.0
    """Adam weight decay of both optimisers."""
    anneal_lr: bool = True
    """Decay both learning rates linearly to 0 over the run."""
    max_grad_norm: float = 10.0
    """Gradient-norm clip of actor and critic (each separately)."""
    norm_advantages: bool = True
    """Normalise advantages over the alive agents of the rollout."""
    value_norm: bool = True
    """Running value normalisation (the critic predicts normalised values)."""
    target_kl: float | None = None
    """Stop the epochs of an iteration early once the approximate KL exceeds this (None: never)."""

    eval: EvalConfig = field(default_factory=EvalConfig)
    """Evaluation settings."""
    record: RecordConfig = field(default_factory=RecordConfig)
    """Recording of evaluation episodes."""
    run_dir: str | None = None
    """Run directory; None: ``runs/<task>/<model>/<seed>-<time>``."""
    init_from: str | None = None
    """Checkpoint whose actor (and critic, when compatible) initialises this run: transfer across tasks."""
    resume: bool = False
    """Continue the run in ``run_dir`` (default: the latest for this task, model and seed) from last.pt."""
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
    def from_any(cls, config: Any) -> MAPPOConfig:
        """A validated config from a MAPPOConfig, a dict or an OmegaConf config.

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
            raise ValueError(f"bad MAPPO config: {err}") from None
        plain = OmegaConf.to_container(merged, resolve=True)
        plain["eval"] = EvalConfig(**plain["eval"])
        plain["record"] = RecordConfig(**plain["record"])
        for key in ("task", "model", "critic"):
            if not isinstance(plain[key], dict) or "name" not in plain[key]:
                raise ValueError(f"config {key!r} must be a mapping with a 'name' key, got {plain[key]!r}")
        cfg = cls(**plain)
        cfg.validate()
        return cfg

    def validate(self) -> None:
        """Checks value ranges (types are checked by OmegaConf).

        Raises:
            ValueError: Naming the field, its value and what is allowed.
        """
        def need(ok: bool, msg: str) -> None:
            if not ok:
                raise ValueError(f"bad MAPPO config: {msg}")

        for name in ("total_steps", "num_envs", "epochs", "minibatch_size", "chunk_length", "checkpoint_every"):
            need(getattr(self, name) >= 1, f"{name} must be >= 1, got {getattr(self, name)}")
        need(self.rollout_length >= 1, f"rollout_length must be >= 1, got {self.rollout_length}")
        need(self.rollout_length % self.chunk_length == 0,
             f"rollout_length ({self.rollout_length}) must be a multiple of chunk_length ({self.chunk_length})")
        for f in dataclasses.fields(self):
            value = getattr(self, f.name)
            need(not (isinstance(value, float) and not math.isfinite(value)),
                 f"{f.name} must be a finite number, got {value}")
        need(0.0 < self.gamma <= 1.0, f"gamma must be in (0, 1], got {self.gamma}")
        need(0.0 <= self.gae_lambda <= 1.0, f"gae_lambda must be in [0, 1], got {self.gae_lambda}")
        for name in ("clip_coef", "lr_actor", "lr_critic", "adam_eps", "huber_delta", "max_grad_norm"):
            need(getattr(self, name) > 0, f"{name} must be > 0, got {getattr(self, name)}")
        for name in ("value_clip_coef", "value_loss_coef", "ent_coef_move", "ent_coef_engage", "weight_decay"):
            need(getattr(self, name) >= 0, f"{name} must be >= 0, got {getattr(self, name)}")
        need(self.target_kl is None or self.target_kl > 0, f"target_kl must be > 0 or null, got {self.target_kl}")
        need(self.eval.every >= 0, f"eval.every must be >= 0, got {self.eval.every}")
        need(self.eval.episodes >= 1 and self.eval.num_envs >= 1, "eval.episodes and eval.num_envs must be >= 1")
        need(self.record.every >= 0 and self.record.episodes >= 1, "record.every must be >= 0 and record.episodes >= 1")
        need(self.torch_threads >= 0 and self.env_threads >= 0, "torch_threads and env_threads must be >= 0")
        need(not (self.resume and self.init_from), "resume=true continues a run from its own last.pt; drop init_from")


RESUME_MAY_CHANGE = ("resume", "run_dir", "init_from", "total_steps", "eval", "record", "checkpoint_every",
                     "env_threads", "progress", "tensorboard")
"""Config keys a resumed run may change; any other difference is an error (it would not be the same run).
``total_steps`` may grow to extend a run (the LR schedule then differs from the original one). The physics
does not depend on ``env_threads``; torch's reductions do depend on ``torch_threads``, which must stay."""

METRICS = (
    "train/win_rate", "train/return", "train/episode_length", "train/episodes",
    "loss/policy", "loss/value", "loss/entropy_move", "loss/entropy_engage",
    "stats/approx_kl", "stats/clipfrac", "stats/explained_variance", "stats/value_norm_mean", "stats/value_norm_std",
    "stats/move_std", "stats/grad_norm_actor", "stats/grad_norm_critic", "stats/lr_actor", "stats/lr_critic",
    "stats/invalid_engagements", "stats/physics_faults", "stats/updates", "stats/skipped_updates",
    "perf/sps", "perf/agent_sps", "perf/env_s", "perf/inference_s", "perf/learn_s",
    "eval/win_rate", "eval/win_ci_low", "eval/win_ci_high", "eval/return", "eval/return_ci_low",
    "eval/return_ci_high", "eval/episode_length", "perf/eval_s",
)
"""Columns of metrics.csv after iteration, env_steps, agent_steps and wall_time."""
TIMING_COLUMNS = ("wall_time", "perf/sps", "perf/agent_sps", "perf/env_s", "perf/inference_s", "perf/learn_s", "perf/eval_s")
"""Columns that depend on the machine's speed, not on the run's numbers."""


# ============================================================================ building blocks
def build_nets(cfg: MAPPOConfig, env: VecEnv) -> tuple[AgentNet, ValueCritic]:
    """The shared actor (``cfg.model``) and the centralised critic (``cfg.critic``) for ``env``'s sizes."""
    space = observation_space(env.own_dim, env.num_entities, env.entity_dim)
    model = {k: v for k, v in cfg.model.items() if k != "name"}
    crit = {k: v for k, v in cfg.critic.items() if k != "name"}
    actor = build_agent(cfg.model["name"], space, feature_names=env.feature_names(), **model)
    critic = build_critic(cfg.critic["name"], space, feature_names=env.feature_names(), **crit)
    return actor, critic


def start_seeds(seed: int) -> tuple[int, int]:
    """The env's reset seed and the action-sampling seed of a run, derived from its seed."""
    env_ss, act_ss = np.random.SeedSequence([seed, 0]).spawn(2)
    return int(env_ss.generate_state(1, np.uint32)[0]), int(act_ss.generate_state(1, np.uint64)[0] >> np.uint64(1))


def shuffle_rng(seed: int, iteration: int) -> np.random.Generator:
    """The minibatch-shuffling RNG of an iteration."""
    return np.random.default_rng(np.random.SeedSequence([seed, iteration, 1]))


def huber(err: Tensor, delta: float) -> Tensor:
    """Elementwise Huber loss: ``err²/2`` within ``±delta``, linear beyond."""
    a = err.abs()
    return torch.where(a <= delta, 0.5 * err.square(), delta * (a - 0.5 * delta))


def explained_variance(pred: Tensor, target: Tensor, mask: Tensor) -> float:
    """``1 - Var(target - pred) / Var(target)`` over the masked entries (nan if Var(target) is 0)."""
    m = mask.to(torch.bool)
    y, p = target[m].double(), pred[m].double()
    var_y = y.var(unbiased=False) if y.numel() else torch.tensor(0.0)
    return math.nan if var_y.item() == 0 else float(1.0 - (y - p).var(unbiased=False) / var_y)


def critic_values(critic: ValueCritic, own: Tensor, entities: Tensor, batch: int = 8192) -> Tensor:
    """Critic outputs for states ``own (..., d_own)``, ``entities (..., M, d_ent)`` in slices of ``batch``."""
    lead = own.shape[:-1]
    own, entities = own.reshape(-1, own.shape[-1]), entities.reshape(-1, *entities.shape[-2:])
    mask = torch.ones(entities.shape[:2], dtype=torch.bool)
    out = [critic(own[i:i + batch], entities[i:i + batch], mask[i:i + batch]) for i in range(0, own.shape[0], batch)]
    return torch.cat(out).view(lead)


# ============================================================================ rollout
@dataclass
class Runner:
    """What a rollout continues from: the env (with its running episodes), the last observation,
    the actors' hidden states, which arenas start an episode, and the action-sampling RNG."""

    env: VecEnv
    obs: dict[str, np.ndarray]
    hidden: Tensor
    starts: np.ndarray
    gen: torch.Generator

    def state_dict(self) -> dict[str, Any]:
        """Everything a checkpoint needs to continue exactly (tensors and plain data)."""
        return {"env": to_tensors(self.env.get_state()), "hidden": self.hidden.clone(),
                "starts": torch.from_numpy(self.starts.copy()), "gen": self.gen.get_state()}

    def load_state_dict(self, state: dict[str, Any]) -> None:
        self.obs = self.env.set_state(from_tensors(state["env"]))
        self.hidden = state["hidden"].clone()
        self.starts = state["starts"].numpy().copy()
        self.gen.set_state(state["gen"])


def to_tensors(x: Any) -> Any:
    """numpy arrays to tensors, recursively (``torch.load(weights_only=True)`` reads no numpy objects)."""
    if isinstance(x, dict):
        return {k: to_tensors(v) for k, v in x.items()}
    return torch.from_numpy(x.copy()) if isinstance(x, np.ndarray) else x


def from_tensors(x: Any) -> Any:
    """The inverse of ``to_tensors``."""
    if isinstance(x, dict):
        return {k: from_tensors(v) for k, v in x.items()}
    return x.numpy() if isinstance(x, Tensor) else x


@dataclass
class RolloutStats:
    """Episode outcomes and timings of one rollout."""

    wins: list[bool] = field(default_factory=list)
    returns: list[float] = field(default_factory=list)
    lengths: list[int] = field(default_factory=list)
    invalid_engagements: int = 0
    physics_faults: int = 0
    env_s: float = 0.0
    inference_s: float = 0.0
    finals: list[tuple[int, np.ndarray, Tensor, Tensor]] = field(default_factory=list)
    """``(t, arena ids, final state own, final state entities)`` of every episode truncated by the time limit
    at step t."""
    faults: list[tuple[int, np.ndarray]] = field(default_factory=list)
    """``(t, arena ids)`` whose physics faulted in step t."""


@torch.inference_mode()
def collect_rollout(runner: Runner, actor: AgentNet, buf: Rollout,
                    on_step: Callable[[int], None] | None = None) -> RolloutStats:
    """Fills ``buf`` with ``T`` steps of the stochastic policy, continuing ``runner``'s episodes.

    ``on_step(t)`` is called after every env step (the progress bar; tests inject faults with it).
    """
    env, T, B, N = runner.env, buf.length, runner.env.num_envs, runner.env.num_agents
    stats = RolloutStats()
    obs, hidden, starts = runner.obs, runner.hidden, runner.starts
    state = env.state()
    for t in range(T):
        t0 = time.perf_counter()
        for key in ("own", "entities", "entity_mask", "engage_mask"):
            getattr(buf, key)[t] = torch.from_numpy(obs[key])
        buf.active[t] = torch.from_numpy(obs["alive"])
        buf.starts[t] = torch.from_numpy(starts)
        buf.state_own[t] = torch.from_numpy(state["own"])
        buf.state_entities[t] = torch.from_numpy(state["entities"])
        buf.hidden[t] = hidden.view(B, N, -1)
        step = act(actor, obs_tensors(obs), hidden, deterministic=False, generator=runner.gen)
        action = step.action
        buf.logp[t] = step.dist.log_prob(action.move_raw, action.engage).total.view(B, N)
        buf.move[t] = action.move_raw.view(B, N, -1)
        buf.engage[t] = action.engage.view(B, N)
        t1 = time.perf_counter()
        obs, reward, terminated, _, info = env.step(action.move.view(B, N, -1).numpy(), buf.engage[t].numpy())
        state = env.state()
        stats.env_s += time.perf_counter() - t1
        stats.inference_s += t1 - t0
        done, faulted = info["episode_done"], info["physics_faults"]
        buf.reward[t] = torch.from_numpy(reward)
        buf.done[t] = torch.from_numpy(done)
        buf.terminated[t] = torch.from_numpy(terminated[:, 0] & done)
        if faulted.any():  # the step's outcome is not physics: no advantage, no loss, no statistics
            buf.active[t, torch.from_numpy(faulted)] = False
            stats.faults.append((t, np.flatnonzero(faulted)))
        stats.invalid_engagements += int(info["invalid_engagements"].sum())
        stats.physics_faults += int(faulted.sum())
        if done.any():
            ids = np.flatnonzero(done)
            truncated = np.flatnonzero(done & ~terminated[:, 0] & ~faulted)
            if truncated.size:
                final = info["final_state"]
                stats.finals.append((t, truncated, torch.from_numpy(final["own"][truncated]),
                                     torch.from_numpy(final["entities"][truncated])))
            stats.wins += info["battle_won"][ids].tolist()
            stats.returns += info["episode_return"][ids].tolist()
            stats.lengths += info["episode_length"][ids].tolist()
        hidden = reset_hidden(step.out.hidden, done, N)
        starts = done
        if on_step is not None:
            on_step(t)
    buf.state_own[T] = torch.from_numpy(state["own"])
    buf.state_entities[T] = torch.from_numpy(state["entities"])
    runner.obs, runner.hidden, runner.starts = obs, hidden, starts
    return stats


# ============================================================================ targets
@torch.inference_mode()
def compute_targets(buf: Rollout, stats: RolloutStats, critic: ValueCritic, value_norm: ValueNorm | None,
                    cfg: MAPPOConfig) -> float:
    """Fills ``buf.values`` (normalised critic outputs), ``buf.advantages`` and ``buf.returns``.

    Bootstraps with ``V(final state)`` where an episode was truncated by the time limit, 0 where it
    terminated, and ``V(state after the last step)`` at the end of the rollout. A step whose physics
    faulted is cut out: the episode ends before it, bootstrapped with ``V`` of the last finite state,
    and the (non-finite) state after it never reaches the critic; the step itself is inactive. Then updates the
    value normaliser with the new returns of active agents and normalises the advantages over them.

    Returns:
        The explained variance of the returns by the values (active agents).
    """
    T = buf.length
    denorm = value_norm.denormalize if value_norm is not None else (lambda x: x)
    v = critic_values(critic, buf.state_own, buf.state_entities)  # (T+1, B, N), normalised
    buf.values.copy_(v[:T])
    values = denorm(v[:T])
    next_values = denorm(v[1:]).clone()
    next_values[buf.terminated] = 0.0
    for t, ids, own, ents in stats.finals:
        next_values[t, torch.from_numpy(ids)] = denorm(critic_values(critic, own, ents))
    cuts = buf.done.clone()
    for t, ids in stats.faults:  # the faulted step is inactive; the episode is cut (and bootstrapped) before it
        next_values[t, torch.from_numpy(ids)] = 0.0
        if t > 0:
            cuts[t - 1, torch.from_numpy(ids)] = True
    adv, ret = compute_gae(buf.reward, values, next_values, cuts.unsqueeze(-1), cfg.gamma, cfg.gae_lambda)
    buf.returns.copy_(ret)
    buf.advantages.copy_(normalize_advantages(adv, buf.active) if cfg.norm_advantages else adv)
    if value_norm is not None:
        value_norm.update(ret, buf.active)
    return explained_variance(values, ret, buf.active)


# ============================================================================ update
@dataclass
class Optimisers:
    actor: torch.optim.Adam
    critic: torch.optim.Adam


def ppo_update(actor: AgentNet, critic: ValueCritic, opt: Optimisers, value_norm: ValueNorm | None, buf: Rollout,
               cfg: MAPPOConfig, rng: np.random.Generator) -> dict[str, float]:
    """PPO epochs over chunked recurrent minibatches; returns the mean of each loss term and statistic."""
    N = buf.own.shape[2]
    L = cfg.chunk_length
    ch = buf.chunks(L)  # every field as (U, L, N, ...)
    U = ch["own"].shape[0]
    num_mb = max(1, round(U * L * N / cfg.minibatch_size))
    sums: dict[str, float] = {}
    updates = skipped = 0
    stop = False
    for _epoch in range(cfg.epochs):
        for idx_np in minibatch_units(U, num_mb, rng):
            idx = torch.from_numpy(idx_np)
            mb = {k: v[idx] for k, v in ch.items()}
            active = mb["active"]

            # ---- actor: clipped surrogate + per-part entropy bonus, with the engage mask
            mean, log_std, logits = unroll_steps(actor, mb["own"], mb["entities"], mb["entity_mask"], mb["starts"],
                                                 mb["hidden"][:, 0])
            dist = HybridActionDist(mean, log_std, logits, mb["engage_mask"])
            logp = dist.log_prob(mb["move"], mb["engage"]).total
            entropy = dist.entropy()
            logratio = logp - mb["logp"]
            ratio = logratio.exp()
            adv = mb["advantages"]
            surrogate = torch.min(ratio * adv, ratio.clamp(1 - cfg.clip_coef, 1 + cfg.clip_coef) * adv)
            policy_loss = -masked_mean(surrogate, active)
            entropy_move = masked_mean(entropy.move, active)
            entropy_engage = masked_mean(entropy.engage, active)
            actor_loss = policy_loss - cfg.ent_coef_move * entropy_move - cfg.ent_coef_engage * entropy_engage
            opt.actor.zero_grad(set_to_none=True)
            actor_loss.backward()
            grad_actor = torch.nn.utils.clip_grad_norm_(actor.parameters(), cfg.max_grad_norm)

            # ---- critic: clipped Huber loss on normalised returns, evaluated for alive agents only
            # (the critic is feed-forward, so dead agents' states are simply left out: same loss, less compute)
            value_loss, grad_critic = torch.zeros(()), torch.zeros(())
            if active.any():
                values = critic_values(critic, mb["state_own"][active], mb["state_entities"][active], batch=1 << 30)
                returns = mb["returns"][active]
                target = value_norm.normalize(returns) if value_norm is not None else returns
                v_old = mb["values"][active]
                value_loss_raw = huber(target - values, cfg.huber_delta)
                if cfg.value_clip_coef > 0:
                    clipped = v_old + (values - v_old).clamp(-cfg.value_clip_coef, cfg.value_clip_coef)
                    value_loss_raw = torch.max(value_loss_raw, huber(target - clipped, cfg.huber_delta))
                value_loss = value_loss_raw.mean()
                opt.critic.zero_grad(set_to_none=True)
                (cfg.value_loss_coef * value_loss).backward()
                grad_critic = torch.nn.utils.clip_grad_norm_(critic.parameters(), cfg.max_grad_norm)

            # a non-finite loss or gradient skips the whole update (it would poison the weights) and is counted
            if not all(math.isfinite(float(x.detach())) for x in (actor_loss, value_loss, grad_actor, grad_critic)):
                skipped += 1
                continue
            opt.actor.step()
            if active.any():
                opt.critic.step()

            with torch.no_grad():
                approx_kl = masked_mean((ratio - 1) - logratio, active)
                clipfrac = masked_mean(((ratio - 1).abs() > cfg.clip_coef).float(), active)
            terms = {
                "loss/policy": policy_loss, "loss/value": value_loss, "loss/entropy_move": entropy_move,
                "loss/entropy_engage": entropy_engage, "stats/approx_kl": approx_kl, "stats/clipfrac": clipfrac,
                "stats/grad_norm_actor": grad_actor, "stats/grad_norm_critic": grad_critic,
            }
            for k, v in terms.items():
                sums[k] = sums.get(k, 0.0) + float(v.detach())
            updates += 1
            if cfg.target_kl is not None and float(approx_kl) > cfg.target_kl:
                stop = True
                break
        if stop:
            break
    out = {k: v / updates for k, v in sums.items()} if updates else {}
    out["stats/updates"] = updates
    out["stats/skipped_updates"] = skipped
    out["stats/move_std"] = float(masked_mean(dist.move_std.mean(-1), active).detach())
    return out


# ============================================================================ checkpoints and runs
def to_plain(x: Any) -> Any:
    """Tuples to lists, recursively (plain YAML / weights_only-safe metadata)."""
    if isinstance(x, dict):
        return {k: to_plain(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [to_plain(v) for v in x]
    return x


def resolved_config(cfg: MAPPOConfig, task: TaskSpec, actor: AgentNet, critic: ValueCritic) -> dict[str, Any]:
    """The full config as plain data: every task, model and critic key spelled out."""
    d = to_plain(dataclasses.asdict(cfg))
    d["task"] = to_plain(dataclasses.asdict(task))
    d["model"] = {"name": actor.name, **{k: v for k, v in actor.config.items() if k != "feature_names"}}
    d["critic"] = {"name": critic.name, **{k: v for k, v in critic.config.items() if k != "feature_names"}}
    return d


def make_checkpoint(resolved: dict[str, Any], runner: Runner, actor: AgentNet, critic: ValueCritic, opt: Optimisers,
                    value_norm: ValueNorm | None, progress: dict[str, Any]) -> dict[str, Any]:
    """A self-contained, deep-copied checkpoint dict (tensors and plain metadata only)."""
    env = runner.env
    return copy.deepcopy({
        "format": FORMAT, "version": VERSION, "algo": "mappo",
        "model": {"name": resolved["model"]["name"], "config": {k: v for k, v in resolved["model"].items() if k != "name"}},
        "critic": {"name": resolved["critic"]["name"], "config": {k: v for k, v in resolved["critic"].items() if k != "name"}},
        "feature_names": env.feature_names(),
        "obs_dims": {"own_dim": env.own_dim, "entity_dim": env.entity_dim, "num_entities": env.num_entities,
                     "num_agents": env.num_agents},
        "task": resolved["task"], "config": resolved, "progress": dict(progress),
        "actor": actor.state_dict(), "critic_state": critic.state_dict(),
        "actor_optim": opt.actor.state_dict(), "critic_optim": opt.critic.state_dict(),
        "value_norm": value_norm.state_dict() if value_norm is not None else {},
        "rng": {"torch": torch.get_rng_state()},
        "runner": runner.state_dict(),
    })


def default_run_dir(task: str, model: str, seed: int) -> Path:
    """``runs/<task>/<model>/<seed>-<YYYYmmdd-HHMMSS>``, with a ``-k`` suffix if that exists already."""
    base = Path("runs") / task / model / f"{seed}-{_dt.datetime.now():%Y%m%d-%H%M%S}"
    path, k = base, 1
    while path.exists():
        path, k = base.with_name(f"{base.name}-{k}"), k + 1
    return path


def find_run_to_resume(task: str, model: str, seed: int) -> Path:
    """The latest ``runs/<task>/<model>/<seed>-*`` with a checkpoints/last.pt.

    Raises:
        CheckpointError: If there is none.
    """
    parent = Path("runs") / task / model
    runs = sorted((p for p in parent.glob(f"{seed}-*") if (p / "checkpoints" / "last.pt").is_file()),
                  key=lambda p: (p / "checkpoints" / "last.pt").stat().st_mtime)
    if not runs:
        raise CheckpointError(f"resume=true found no run with checkpoints/last.pt under {parent}/{seed}-*; "
                              "pass run_dir=<the run's directory>")
    return runs[-1]


def check_resume(saved: dict[str, Any], now: dict[str, Any], path: Path) -> None:
    """Raises unless ``now`` equals the checkpoint's config up to ``RESUME_MAY_CHANGE`` keys.

    Differences inside a group (``task``, ``model``, ``critic``) are named key by key (``task.sight_radius``).
    """
    diff = []
    for k in sorted(set(saved) | set(now)):
        a, b = saved.get(k), now.get(k)
        if k in RESUME_MAY_CHANGE or a == b:
            continue
        if isinstance(a, dict) and isinstance(b, dict):
            diff += [f"{k}.{sub}: {a.get(sub)!r} (run) vs {b.get(sub)!r} (now)"
                     for sub in sorted(set(a) | set(b)) if a.get(sub) != b.get(sub)]
        else:
            diff.append(f"{k}: {a!r} (run) vs {b!r} (now)")
    if diff:
        raise CheckpointError(
            f"resume=true continues {str(path)!r} with the config it was started with, but these differ:\n  "
            + "\n  ".join(diff)
            + "\nDrop those overrides to resume, or start a new run (init_from=<checkpoint> starts from its weights)"
        )


def transfer_weights(src: Path, env: VecEnv, actor: AgentNet, critic: ValueCritic, value_norm: ValueNorm | None) -> str:
    """``init_from``: loads a checkpoint's actor (and its critic and value normaliser when they fit) for ``env``.

    Entity-set nets (hgap, hpn, updet, deepset) load on any team size; gru only on the same M.
    The critic is loaded when its name and config match and it is entity-count independent
    (``hgap``) or M is unchanged; otherwise it starts fresh. Optimiser state and progress are not
    taken over: the new run starts at iteration 0.

    Returns:
        A one-line description of what was loaded.

    Raises:
        CheckpointError: Wrong model, different architecture or features, gru across entity counts.
    """
    ckpt = load_checkpoint(src)
    check_compatible(ckpt, src, env.feature_names(), env.num_entities, env.task.name, model_name=actor.name)
    check_model_config(ckpt, src, {k: v for k, v in actor.config.items() if k != "feature_names"})
    load_weights(actor, ckpt["actor"], src, "actor")
    mine = {"name": critic.name, "config": {k: v for k, v in critic.config.items() if k != "feature_names"}}
    trained_on = ckpt["task"]["name"]
    if ckpt["critic"] == mine and (critic.name == "hgap" or ckpt["obs_dims"]["num_entities"] == env.num_entities):
        load_weights(critic, ckpt["critic_state"], src, "critic")
        if value_norm is not None and ckpt["value_norm"]:
            value_norm.load_state_dict(ckpt["value_norm"])
        return f"init_from {src}: actor, critic and value normaliser loaded (trained on {trained_on!r})"
    return (f"init_from {src}: actor loaded (trained on {trained_on!r}); the critic starts fresh (its config "
            "differs, or it depends on the entity count, which changed)")


# ============================================================================ the training loop
DIVERGED_ITERATIONS = 3
"""A run stops once this many consecutive iterations had only non-finite updates."""


class DivergedError(RuntimeError):
    """Training diverged: losses or gradients stayed non-finite; the last good checkpoint is kept."""


def _interrupt(signum: int, frame: Any) -> None:
    raise KeyboardInterrupt(f"signal {signum}")


def train(config: Any, callback: Callable[[int, dict[str, Any]], None] | None = None,
          eval_wrapper: Callable[..., contextlib.AbstractContextManager] | None = None) -> dict[str, Any]:
    """Trains MAPPO; returns the run directory, the last evaluation and the last iteration's metrics.

    Args:
        config: A ``MAPPOConfig``, or a dict / OmegaConf config of its fields.
        callback: Called as ``callback(iteration, metrics)`` after every iteration's checkpoint
            snapshot (tests use it to interrupt a run; ``viz`` can stream the metrics from it).
        eval_wrapper: Wraps every evaluation as ``with eval_wrapper(actor, eval_env, env_steps,
            critic=critic, value_norm=value_norm, run_dir=run_dir): evaluate_policy(...)``, e.g.
            ``viz.hooks.EvalRecorder(every=k).evaluation`` to record evaluation episodes. It may
            observe the evaluation but must not change it.

    Raises:
        ValueError: Bad config or task overrides (before any work starts).
        CheckpointError: Unusable ``init_from`` / resume checkpoint.
        KeyboardInterrupt: After saving checkpoints/last.pt and closing the progress bar.
    """
    # ---- config, task and seeding: everything that can be wrong fails here, before any work
    cfg = MAPPOConfig.from_any(config)
    task = load_task(cfg.task["name"], **{k: v for k, v in cfg.task.items() if k != "name"})
    torch.set_num_threads(cfg.torch_threads or os.cpu_count() or 1)  # the env is idle while torch runs
    torch.manual_seed(cfg.seed)
    np.random.seed(cfg.seed % 2**32)

    # ---- env, networks, optimisers, value normaliser
    env = VecEnv(task, cfg.num_envs, cfg.env_threads, seed=cfg.seed)
    B, N, M = env.num_envs, env.num_agents, env.num_entities
    T = cfg.rollout_length
    actor, critic = build_nets(cfg, env)
    opt = Optimisers(
        torch.optim.Adam(actor.parameters(), lr=cfg.lr_actor, eps=cfg.adam_eps, weight_decay=cfg.weight_decay),
        torch.optim.Adam(critic.parameters(), lr=cfg.lr_critic, eps=cfg.adam_eps, weight_decay=cfg.weight_decay),
    )
    value_norm = ValueNorm() if cfg.value_norm else None
    resolved = resolved_config(cfg, task, actor, critic)
    steps_per_iter = T * B
    num_iterations = math.ceil(cfg.total_steps / steps_per_iter)
    progress: dict[str, Any] = {"iteration": 0, "env_steps": 0, "best_win_rate": -1.0, "best_return": -math.inf,
                                "last_eval_env_steps": -1, "wall_time": 0.0}

    # ---- resume (same run) or init_from (transfer); both fully checked before the run dir is touched
    env_seed, act_seed = start_seeds(cfg.seed)
    runner = Runner(env, env.reset(seed=env_seed)[0], actor.initial_state(B * N), np.ones(B, dtype=bool),
                    torch.Generator().manual_seed(act_seed))
    if cfg.run_dir and Path(cfg.run_dir).exists() and not Path(cfg.run_dir).is_dir():
        raise CheckpointError(f"run_dir {cfg.run_dir!r} is a file; pass a directory (new, or the run to resume)")
    if cfg.resume:
        run_dir = Path(cfg.run_dir) if cfg.run_dir else find_run_to_resume(task.name, actor.name, cfg.seed)
        last = run_dir / "checkpoints" / "last.pt"
        if not last.is_file():
            raise CheckpointError(f"resume=true: {str(run_dir)!r} holds no checkpoints/last.pt, so there is no run to "
                                  "continue there; pass run_dir=<a run directory with checkpoints/last.pt>, or drop "
                                  "resume=true to start a new run")
        ckpt = load_checkpoint(last)
        check_layout(ckpt, last, RESUME_KEYS)
        check_resume(ckpt["config"], resolved, last)
        load_weights(actor, ckpt["actor"], last, "actor")
        load_weights(critic, ckpt["critic_state"], last, "critic")
        try:
            opt.actor.load_state_dict(ckpt["actor_optim"])
            opt.critic.load_state_dict(ckpt["critic_optim"])
            if value_norm is not None:
                value_norm.load_state_dict(ckpt["value_norm"])
            runner.load_state_dict(ckpt["runner"])
        except (KeyError, ValueError, RuntimeError, TypeError) as err:
            raise CheckpointError(f"checkpoint {str(last)!r}: its optimiser, value-normaliser or rollout state does not "
                                  f"fit this run ({type(err).__name__}: {err}); it is damaged or from another "
                                  "version. Start a new run (init_from=<checkpoint> keeps its weights)") from None
        torch.set_rng_state(ckpt["rng"]["torch"])
        progress.update(ckpt["progress"])
        if progress["iteration"] >= num_iterations:  # nothing to train: say so, and leave every file as it is
            print(f"resume=true: {run_dir} has already trained {progress['env_steps']:,} env steps "
                  f"({progress['iteration']} iterations), at least total_steps={cfg.total_steps:,}; nothing to do. "
                  "Pass a larger total_steps to train further")
            return {"run_dir": str(run_dir), "eval": None, "metrics": {}, "iterations": progress["iteration"]}
        print(f"resuming {run_dir} at iteration {progress['iteration']} ({progress['env_steps']:,} env steps)")
    else:
        if cfg.init_from:
            print(transfer_weights(Path(cfg.init_from), env, actor, critic, value_norm))
        run_dir = Path(cfg.run_dir) if cfg.run_dir else default_run_dir(task.name, actor.name, cfg.seed)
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
    atomic_write_text(run_dir / "config.yaml", yaml_text)  # on resume: the same config, with resume=true and the new budget
    logger = RunLogger(run_dir, METRICS, resume_iteration=progress["iteration"] if cfg.resume else None,
                       tensorboard=cfg.tensorboard)
    eval_env = VecEnv(task, min(cfg.eval.num_envs, cfg.eval.episodes), cfg.env_threads)
    eval_seed = cfg.eval.seed if cfg.eval.seed is not None else cfg.seed + 1_000_000
    buf = Rollout.allocate(T, B, N, M, env.own_dim, env.entity_dim, actor.hidden_dim)
    last_eval: EvalResult | None = None
    metrics: dict[str, Any] = {}
    start_wall = time.time() - progress["wall_time"]  # wall time accumulates across resumes

    def snapshot() -> dict[str, Any]:
        bad = [name for net in (actor, critic) for name, p in net.state_dict().items()
               if p.is_floating_point() and not torch.isfinite(p).all()]
        if bad:  # never checkpoint non-finite weights: the previous snapshot stays the one to save
            raise DivergedError(f"non-finite weights ({', '.join(bad[:4])}{', ...' if len(bad) > 4 else ''}) after "
                                f"iteration {progress['iteration']}; checkpoints/last.pt keeps the last good state")
        return make_checkpoint(resolved, runner, actor, critic, opt, value_norm, progress)

    def evaluate_now(row: dict[str, Any]) -> None:
        nonlocal last_eval
        t0 = time.perf_counter()
        wrap = (eval_wrapper(actor, eval_env, progress["env_steps"], critic=critic, value_norm=value_norm,
                             run_dir=run_dir) if eval_wrapper is not None else contextlib.nullcontext())
        with wrap:
            res = evaluate_policy(actor, eval_env, cfg.eval.episodes, eval_seed, cfg.eval.deterministic)
        row.update({"eval/win_rate": res.win_rate, "eval/win_ci_low": res.win_ci_low, "eval/win_ci_high": res.win_ci_high,
                    "eval/return": res.mean_return, "eval/return_ci_low": res.return_ci_low,
                    "eval/return_ci_high": res.return_ci_high, "eval/episode_length": res.mean_length,
                    "perf/eval_s": time.perf_counter() - t0})
        last_eval = res
        progress["last_eval_env_steps"] = progress["env_steps"]
        if (res.win_rate, res.mean_return) > (progress["best_win_rate"], progress["best_return"]):
            progress["best_win_rate"], progress["best_return"] = res.win_rate, res.mean_return
            save_checkpoint(ckpt_dir / "best.pt", snapshot())
        tqdm.write(f"[eval @ {progress['env_steps']:,} env steps] {res.summary()}")

    bar = tqdm(total=num_iterations * steps_per_iter, initial=progress["env_steps"], unit="step", unit_scale=True,
               dynamic_ncols=True, disable=not cfg.progress, desc=f"mappo {task.name} {actor.name}",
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
            it_start = time.perf_counter()
            frac = 1.0 - (iteration - 1) / num_iterations if cfg.anneal_lr else 1.0
            for group, lr in ((opt.actor, cfg.lr_actor), (opt.critic, cfg.lr_critic)):
                for g in group.param_groups:
                    g["lr"] = lr * frac

            # ---- rollout
            actor.eval(), critic.eval()
            stats = collect_rollout(runner, actor, buf, on_step=lambda _t: bar.update(B))

            # ---- values, bootstrap, GAE, normalisers
            t_values = time.perf_counter()
            ev = compute_targets(buf, stats, critic, value_norm, cfg)

            # ---- PPO update
            t_learn = time.perf_counter()
            actor.train(), critic.train()
            losses = ppo_update(actor, critic, opt, value_norm, buf, cfg, shuffle_rng(cfg.seed, iteration))
            learn_s = time.perf_counter() - t_learn
            diverged = diverged + 1 if losses["stats/updates"] == 0 else 0
            if diverged >= DIVERGED_ITERATIONS:
                raise DivergedError(
                    f"every update of the last {diverged} iterations had a non-finite loss or gradient (skipped): the run "
                    f"has diverged. checkpoints/last.pt keeps iteration {boundary['progress']['iteration']}, the last "
                    "good state; start again with smaller lr_actor / lr_critic or max_grad_norm")
            progress["iteration"] = iteration
            progress["env_steps"] = iteration * steps_per_iter
            progress["wall_time"] = time.time() - start_wall

            # ---- log, evaluate, checkpoint
            dt = time.perf_counter() - it_start
            n_ep = len(stats.wins)
            metrics = {
                "iteration": iteration, "env_steps": progress["env_steps"], "agent_steps": progress["env_steps"] * N,
                "wall_time": progress["wall_time"],
                "train/win_rate": float(np.mean(stats.wins)) if n_ep else math.nan,
                "train/return": float(np.mean(stats.returns)) if n_ep else math.nan,
                "train/episode_length": float(np.mean(stats.lengths)) if n_ep else math.nan,
                "train/episodes": n_ep, **losses,
                "stats/explained_variance": ev,
                "stats/value_norm_mean": float(value_norm.mean) if value_norm is not None else 0.0,
                "stats/value_norm_std": float(value_norm.std) if value_norm is not None else 1.0,
                "stats/lr_actor": opt.actor.param_groups[0]["lr"], "stats/lr_critic": opt.critic.param_groups[0]["lr"],
                "stats/invalid_engagements": stats.invalid_engagements / (T * B * N),
                "stats/physics_faults": stats.physics_faults,
                "perf/sps": steps_per_iter / dt, "perf/agent_sps": steps_per_iter * N / dt,
                "perf/env_s": stats.env_s, "perf/inference_s": stats.inference_s + (t_learn - t_values),
                "perf/learn_s": learn_s,
            }
            every = cfg.eval.every
            if iteration == num_iterations or (every and progress["env_steps"] // every > max(progress["last_eval_env_steps"], 0) // every):
                evaluate_now(metrics)
            logger.log(metrics)
            win = metrics["train/win_rate"]
            bar.set_postfix(sps=f"{metrics['perf/sps']:.0f}", win="-" if math.isnan(win) else f"{win:.2f}",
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
              f"continue with: python -m train.mappo resume=true run_dir={run_dir}")
        raise
    finally:
        if previous_sigterm is not None:
            signal.signal(signal.SIGTERM, previous_sigterm)
        bar.close()
        if logger.rows:
            logger.plot()
        logger.close()
    return {"run_dir": str(run_dir), "eval": last_eval.as_dict() if last_eval else None, "metrics": metrics,
            "iterations": num_iterations}
