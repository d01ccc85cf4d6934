"""MADDPG (Lowe et al. 2017) with recurrent entity-set actors on hgap-mj, read top to bottom.

``hgap_mj.algos.experiment.train(MADDPG, config)`` runs it (run directory, resume, evaluation,
checkpoints, logging); this file is the algorithm:

    MADDPG(cfg, env): actor and joint-action critic, their polyak targets, Adam for each, the replay
                      buffer of sequences, the rollout state
    MADDPG.iteration():
        rollout: L steps of B arenas, continuing their episodes and hidden states, acting with
                 tanh(move mean) + decaying, time-correlated Gaussian noise and an engagement sampled from
                 the masked categorical
        replay:  one sequence per arena, burn_in steps of the previous rollout + these L steps
        updates: critic n-step TD towards the targets, actor through the critic with a straight-through
                 Gumbel-softmax engagement, polyak targets

Details:

* **Actor**: any ``AgentNet``. The move is deterministic, ``tanh(move_mean)`` (the net's log-std head
  is unused), explored with Gaussian noise whose std decays linearly (``noise_*``), clipped to
  [-1, 1]. The noise is an AR(1) process per wheel (DDPG's Ornstein–Uhlenbeck idea): white noise at
  20 Hz only jitters the wheels, and no random-policy episode against the static opponent, spawned
  just beyond weapon range, ever dealt damage; with correlation 0.99 most did. The engagement is the
  masked categorical of ``HybridActionDist``: sampled in rollouts, a straight-through Gumbel-softmax
  in the update (one-hot forward, softmax gradient; masked options have probability 0 in both).
  Evaluation takes ``HybridActionDist.mode``: the move mean and the likeliest engagement rule, like
  every policy of this project (``acting.act``).
* **Critic**: ``nets.critics.JointQCritic``, ``Q_i(s_i, a_1..a_N)`` on each learner's agent-specific
  state with the joint action joined to the rows (who moves how, who engages which target), PI over
  allies and enemies. The actor loss of learner ``i`` uses every learner's current-policy action,
  with gradient only through its own (as epymarl's MADDPG).
* **Replay of sequences with burn-in** (R2D2): a sequence holds ``burn_in + L`` steps and the
  observation after them, and the actor hidden state recorded at its first step. Training unrolls
  from it, resetting at every episode start inside the sequence; only the last ``L`` steps get a
  loss. Targets are n-step (``value_targets.n_step_targets``): the reward window stops at the end of the sequence
  and of the episode; a termination ends it without bootstrap, a truncation (time limit, physics
  fault) before its last step, which is then left out (the next entry of the sequence is another
  episode's first observation). A step that is itself truncated has no target and is masked out
  (~1 step in ``episode_limit``). Dead agents are masked.
  The buffer stores the true state rows only: the observation is them times the sensing mask (checked).
* **Resume** restores the nets, targets, optimisers, the rollout state and the RNGs, but **not the
  replay buffer** (hundreds of MB, copied at every checkpoint): a resumed run refills it, so its
  updates differ from an uninterrupted run's (docs/maddpg.md).
"""

from __future__ import annotations

import copy
import math
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch import Tensor
from torch.nn import functional as F

from hgap_mj.algos.acting import Acted, RolloutStats, Runner, act, build_actor
from hgap_mj.algos.buffers import SequenceReplay, Sequences
from hgap_mj.algos.checkpoint import load_weights, observation_space, restoring, same_critic
from hgap_mj.algos.collector import collect
from hgap_mj.algos.distributed import RayRollouts
from hgap_mj.algos.maddpg_config import MADDPGConfig
from hgap_mj.algos.normalizers import masked_mean
from hgap_mj.algos.optimisers import Optimisers
from hgap_mj.algos.value_targets import n_step_targets
from hgap_mj.env import VecEnv
from hgap_mj.nets import AgentNet, HybridActionDist, JointQCritic, build_joint_q_critic
from hgap_mj.nets.base import unroll_steps
from hgap_mj.nets.distributions import gumbel_softmax_st


METRICS = (
    "train/win_rate", "train/return", "train/episode_length", "train/episodes",
    "loss/critic", "loss/actor", "stats/q", "stats/target", "stats/grad_norm_actor", "stats/grad_norm_critic",
    "stats/noise_std", "stats/replay_sequences", "stats/invalid_engagements", "stats/physics_faults",
    "stats/updates", "stats/skipped_updates",
    "perf/sps", "perf/agent_sps", "perf/env_s", "perf/inference_s", "perf/learn_s",
)
"""What ``MADDPG.iteration`` reports: the columns of metrics.csv before the evaluation's."""


# ============================================================================ nets and actions
@dataclass
class Nets:
    """The online nets and their polyak targets."""

    actor: AgentNet
    critic: JointQCritic
    target_actor: AgentNet
    target_critic: JointQCritic


def build_nets(cfg: MADDPGConfig, env: VecEnv) -> Nets:
    """Actor (``cfg.model``), joint-action critic (``cfg.critic``) and copies of both as targets, on ``cfg.device``
    (initialised on the CPU, so every device starts from the same weights)."""
    space = observation_space(env.own_dim, env.num_entities, env.entity_dim)
    crit = {k: v for k, v in cfg.critic.items() if k != "name"}
    actor = build_actor(cfg.model, env)
    critic = build_joint_q_critic(cfg.critic["name"], space, feature_names=env.feature_names(), **crit)
    device = torch.device(cfg.device)
    actor, critic = actor.to(device), critic.to(device)
    target_actor, target_critic = copy.deepcopy(actor), copy.deepcopy(critic)
    for net in (target_actor, target_critic):
        net.requires_grad_(False)
    return Nets(actor, critic, target_actor, target_critic)


@torch.no_grad()
def polyak_update(target: torch.nn.Module, online: torch.nn.Module, tau: float) -> None:
    """``target ← target + tau · (online − target)`` for every parameter and floating buffer."""
    for t, o in zip((*target.parameters(), *target.buffers()), (*online.parameters(), *online.buffers()), strict=True):
        if t.is_floating_point():
            t.lerp_(o, tau)
        else:
            t.copy_(o)


def own_gradient_only(x: Tensor) -> Tensor:
    """``(..., N, D) -> (..., N, N, D)``: the joint action in every learner's view, where view ``i``'s gradient
    flows only through learner ``i``'s own action (MADDPG's per-agent policy gradient)."""
    n = x.shape[-2]
    eye = torch.eye(n, dtype=x.dtype, device=x.device).unsqueeze(-1)
    return x.detach().unsqueeze(-3) + eye * (x - x.detach()).unsqueeze(-3)


def noise_std(cfg: MADDPGConfig, env_steps: int) -> float:
    """The exploration std after ``env_steps``: linear from ``noise_start`` to ``noise_end``."""
    frac = min(env_steps / cfg.noise_decay_steps, 1.0)
    return cfg.noise_start + frac * (cfg.noise_end - cfg.noise_start)


# ============================================================================ rollout
class NoisyMoves:
    """MADDPG's exploration (a ``collector.Explore``): the move is ``tanh(move_mean) + std · noise``, clipped, where
    ``noise (B·N, 2)``, a unit-variance AR(1) process of ``correlation``, is advanced in place; the engagement is
    sampled from the masked categorical, which Gumbel-max also samples."""

    def __init__(self, actor: AgentNet, num_agents: int, std: float, noise: Tensor, correlation: float) -> None:
        self.actor, self.num_agents, self.std, self.noise, self.correlation = actor, num_agents, std, noise, correlation

    def __call__(self, inputs: dict[str, Tensor], hidden: Tensor, generator: torch.Generator
                 ) -> tuple[Acted, Tensor, Tensor]:
        step = act(self.actor, inputs, hidden, deterministic=True)
        eps = torch.randn(self.noise.shape, generator=generator, device=self.noise.device)
        self.noise.mul_(self.correlation).add_(math.sqrt(1.0 - self.correlation**2) * eps)
        move = (step.action.move + self.std * self.noise).clamp(-1.0, 1.0)
        engage = step.dist.sample(generator).engage
        return step, move.view(-1, self.num_agents, 2), engage.view(-1, self.num_agents)


class SequenceCollection:
    """MADDPG on a Ray rollout worker (a ``distributed.Collection``): ``sequence_length`` steps of the worker's
    arenas into its own pending ``Sequences`` (whose burn-in is its previous rollout's last steps) with its own
    exploration noise; it sends back the whole sequences, which the learner adds to its replay."""

    arena_axis = 0

    def __init__(self, cfg: MADDPGConfig, env: VecEnv, seed: int) -> None:
        self.cfg = cfg
        self.actor = build_actor(cfg.model, env)
        self.runner = Runner.start(env, self.actor, seed)
        self.pending = Sequences.allocate(env.num_envs, cfg.burn_in + cfg.sequence_length, env.num_agents,
                                          env.num_entities, env.own_dim, env.entity_dim, self.actor.hidden_dim)
        self.noise = torch.randn(env.num_envs * env.num_agents, 2, generator=self.runner.gen)

    def collect(self, std: float) -> tuple[dict[str, np.ndarray], RolloutStats]:
        cfg = self.cfg
        explore = NoisyMoves(self.actor, self.runner.env.num_agents, std, self.noise, cfg.noise_correlation)
        stats = collect(self.runner, explore, self.pending, range(cfg.burn_in, cfg.burn_in + cfg.sequence_length))
        fields = {k: v.numpy().copy() for k, v in self.pending.tensors().items()}  # before the shift below
        self.pending.shift(cfg.sequence_length)
        return fields, stats

    def state_dict(self) -> dict[str, Any]:
        return {**self.runner.state_dict(), "pending": self.pending.tensors(), "noise": self.noise.clone()}

    def load_state_dict(self, state: dict[str, Any]) -> None:
        self.runner.load_state_dict(state)
        for k, v in self.pending.tensors().items():
            v.copy_(state["pending"][k])
        self.noise.copy_(state["noise"])


# ============================================================================ update
def unroll_actions(actor: AgentNet, batch: dict[str, Tensor], steps: slice, tau: float, greedy: bool = False
                   ) -> tuple[Tensor, Tensor, Tensor]:
    """Unrolls ``actor`` over a batch of sequences from their recorded hidden state; returns, for ``steps``,
    the move ``tanh(mean) (U, l, N, 2)``, the engagement ``(U, l, N, M+1)`` (a straight-through Gumbel-softmax
    sample, or with ``greedy`` the one-hot of the policy's deterministic choice), and the pre-tanh mean."""
    end = steps.stop
    obs_entities = batch["entities"][:, :end] * batch["entity_mask"][:, :end].unsqueeze(-1)
    mean, log_std, logits = unroll_steps(actor, batch["own"][:, :end], obs_entities, batch["entity_mask"][:, :end],
                                         batch["starts"][:, :end], batch["hidden"][:, 0])
    mean, logits, mask = mean[:, steps], logits[:, steps], batch["engage_mask"][:, steps]
    if greedy:
        engage = HybridActionDist(mean, log_std[:, steps], logits, mask).mode().engage
        return torch.tanh(mean), F.one_hot(engage, logits.shape[-1]).to(mean.dtype), mean
    return torch.tanh(mean), gumbel_softmax_st(logits, mask, tau), mean


def smoothed(move: Tensor, std: float, clip: float) -> Tensor:
    """TD3's target policy smoothing: ``move`` plus Gaussian noise of ``std`` clipped to ``±clip``, kept in
    [-1, 1], so that the target does not follow a sharp peak of the critic."""
    return (move + (torch.randn_like(move) * std).clamp(-clip, clip)).clamp(-1.0, 1.0)


def q_values(critic: JointQCritic, batch: dict[str, Tensor], steps: slice, move: Tensor, engage: Tensor) -> Tensor:
    """``Q (U, l, N)`` of the states at ``steps`` and joint actions ``(U, l, N, 2)``/``(U, l, N, M+1)`` (or
    ``(U, l, N, N, ·)`` per view). Dead learners' moves are zeroed: their wheels are braked, whatever they output."""
    own = batch["own"][:, steps]
    U, l, N = own.shape[:3]
    move = move * batch["active"][:, steps].unsqueeze(-1).to(move.dtype).view(U, l, *([1] * (move.ndim - 4)), N, 1)
    entities = batch["entities"][:, steps].flatten(0, 1)
    return critic(own.flatten(0, 1), entities, torch.ones(entities.shape[:3], dtype=torch.bool, device=own.device),
                  move.flatten(0, 1), engage.flatten(0, 1)).view(U, l, N)


def maddpg_update(nets: Nets, opt: Optimisers, batch: dict[str, Tensor], cfg: MADDPGConfig) -> dict[str, float]:
    """One update of the critic (n-step TD on the trained steps), the actor (through the critic) and the targets.

    Returns:
        The loss terms and statistics, with ``stats/updates`` 1, or ``stats/skipped_updates`` 1 if a loss or
        gradient was not finite (nothing is then changed).
    """
    K, S = cfg.burn_in, batch["move"].shape[1]
    trained, following = slice(K, S), slice(K + 1, S + 1)
    active = batch["active"][:, trained]

    # ---- critic: Q(s_t, a_t) towards Σ γ^j r_{t+j} + γ^m Q'(s_{t+m}, μ'(o_{t+m}))
    with torch.no_grad():
        move_next, engage_next, _ = unroll_actions(nets.target_actor, batch, following, cfg.gumbel_tau,
                                                   greedy=cfg.target_engage == "greedy")
        if cfg.target_noise > 0:
            move_next = smoothed(move_next, cfg.target_noise, cfg.target_noise_clip)
        q_next = q_values(nets.target_critic, batch, following, move_next, engage_next)
        target, valid = n_step_targets(cfg.reward_scale * batch["reward"][:, trained], batch["terminated"][:, trained],
                                       batch["truncated"][:, trained], q_next, cfg.gamma, cfg.n_step)
    learn = active & valid.unsqueeze(-1)  # (U, L, N): steps with a target
    engage_taken = F.one_hot(batch["engage"][:, trained], batch["engage_mask"].shape[-1]).to(q_next.dtype)
    q = q_values(nets.critic, batch, trained, batch["move"][:, trained], engage_taken)
    critic_loss = masked_mean(F.huber_loss(q, target, reduction="none", delta=cfg.huber_delta), learn)
    opt.critic.zero_grad(set_to_none=True)
    critic_loss.backward()
    grad_critic = torch.nn.utils.clip_grad_norm_(nets.critic.parameters(), cfg.max_grad_norm)

    # ---- actor: maximise Q_i(s, μ(o)) through learner i's own action (the critic is held fixed)
    move_pi, engage_pi, mean = unroll_actions(nets.actor, batch, trained, cfg.gumbel_tau)
    nets.critic.requires_grad_(False)
    q_pi = q_values(nets.critic, batch, trained, own_gradient_only(move_pi), own_gradient_only(engage_pi))
    actor_loss = -masked_mean(q_pi, active) + cfg.action_reg * masked_mean(mean.square().mean(-1), active)
    opt.actor.zero_grad(set_to_none=True)
    actor_loss.backward()
    nets.critic.requires_grad_(True)
    grad_actor = torch.nn.utils.clip_grad_norm_(nets.actor.parameters(), cfg.max_grad_norm)

    if not all(math.isfinite(float(x.detach())) for x in (critic_loss, actor_loss, grad_critic, grad_actor)):
        return {"stats/updates": 0, "stats/skipped_updates": 1}
    opt.critic.step()
    opt.actor.step()
    polyak_update(nets.target_actor, nets.actor, cfg.tau)
    polyak_update(nets.target_critic, nets.critic, cfg.tau)
    return {"loss/critic": float(critic_loss.detach()), "loss/actor": float(actor_loss.detach()),
            "stats/q": float(masked_mean(q.detach(), learn)), "stats/target": float(masked_mean(target, learn)),
            "stats/grad_norm_actor": float(grad_actor), "stats/grad_norm_critic": float(grad_critic),
            "stats/updates": 1, "stats/skipped_updates": 0}


# ============================================================================ the algorithm
def replay_rng(seed: int, iteration: int) -> np.random.Generator:
    """The sequence-sampling RNG of an iteration."""
    return np.random.default_rng(np.random.SeedSequence([seed, iteration, 2]))


class MADDPG:
    """MADDPG as an ``config.Algorithm``: what it builds, one iteration, and its checkpointed state."""

    name = "maddpg"
    config_cls = MADDPGConfig
    metrics = METRICS
    state_keys = ("critic_state", "target_actor", "target_critic", "actor_optim", "critic_optim", "runner", "pending",
                  "noise")

    def __init__(self, cfg: MADDPGConfig, env: VecEnv) -> None:
        self.cfg = cfg
        self.nets = build_nets(cfg, env)
        self.actor, self.critic = self.nets.actor, self.nets.critic
        self.opt = Optimisers.adam(self.actor, self.critic, cfg.lr_actor, cfg.lr_critic, cfg.adam_eps)
        self.num_envs, self.num_agents = env.num_envs, env.num_agents
        # the arenas are stepped here (runner, with its exploration noise), or by Ray workers that never touch ``env``
        # and keep their own (workers)
        local = cfg.distributed == "none"
        self.runner = Runner.start(env, self.actor, cfg.seed) if local else None
        self.workers = RayRollouts(SequenceCollection, cfg, env.num_envs) if not local else None
        # the sequences being collected; their burn-in is the previous rollout's last steps
        self.pending = Sequences.allocate(env.num_envs, cfg.burn_in + cfg.sequence_length, env.num_agents,
                                          env.num_entities, env.own_dim, env.entity_dim, self.actor.hidden_dim,
                                          cfg.device)
        self.replay = SequenceReplay(cfg.buffer_size, self.pending)
        self.noise = (torch.randn(env.num_envs * env.num_agents, 2, generator=self.runner.gen, device=cfg.device)
                      if local else torch.zeros(0, 2))
        self.steps_per_iteration = cfg.sequence_length * env.num_envs
        per_seq = self.replay.data.nbytes / cfg.buffer_size
        print(f"maddpg replay buffer: {cfg.buffer_size} sequences of {cfg.burn_in}+{cfg.sequence_length} steps × "
              f"{env.num_agents} agents, {per_seq / 2**10:.0f} KiB each: {self.replay.data.nbytes / 2**20:.0f} MiB "
              f"({cfg.buffer_size // env.num_envs} iterations, {cfg.buffer_size * cfg.sequence_length:,} env steps)")

    def iteration(self, iteration: int, num_iterations: int, on_env_steps: Callable[[int], None]) -> dict[str, float]:
        """Rollout into the replay buffer, then ``updates_per_iteration`` updates; returns ``METRICS``."""
        cfg, nets, B, N = self.cfg, self.nets, self.num_envs, self.num_agents
        it_start = time.perf_counter()
        if iteration == 1:  # targets start as the online nets, after init_from may have loaded the actor
            polyak_update(nets.target_actor, nets.actor, 1.0)
            polyak_update(nets.target_critic, nets.critic, 1.0)

        # ---- rollout into the replay buffer
        std = noise_std(cfg, (iteration - 1) * self.steps_per_iteration)
        self.actor.eval()
        if self.workers is None:
            explore = NoisyMoves(self.actor, N, std, self.noise, cfg.noise_correlation)
            stats = collect(self.runner, explore, self.pending, range(cfg.burn_in, cfg.burn_in + cfg.sequence_length),
                            on_step=lambda _t: on_env_steps(B))
        else:
            stats = self.workers.collect(self.actor, self.pending, std=std)
            on_env_steps(cfg.sequence_length * B)
        self.replay.add(self.pending)
        self.pending.shift(cfg.sequence_length)

        # ---- updates
        t_learn = time.perf_counter()
        self.actor.train()
        sums: dict[str, float] = {}
        rng = replay_rng(cfg.seed, iteration)
        if self.replay.size >= cfg.learning_starts:
            for _ in range(cfg.updates_per_iteration):
                for k, v in maddpg_update(nets, self.opt, self.replay.sample(cfg.batch_size, rng), cfg).items():
                    sums[k] = sums.get(k, 0.0) + v
        updates = int(sums.pop("stats/updates", 0))
        skipped = int(sums.pop("stats/skipped_updates", 0))
        losses = {k: v / updates if updates else math.nan for k, v in sums.items()}
        learn_s = time.perf_counter() - t_learn
        dt = time.perf_counter() - it_start
        return {
            **stats.iteration_metrics(self.steps_per_iteration, N, dt), **losses,
            "stats/noise_std": std, "stats/replay_sequences": self.replay.size,
            "stats/updates": updates, "stats/skipped_updates": skipped,
            "perf/inference_s": stats.inference_s, "perf/learn_s": learn_s,
        }

    def close(self) -> None:
        """Nothing to release: MADDPG learns in this process."""

    def rollouts(self) -> Runner | RayRollouts:
        """What steps the arenas: the local runner, or the Ray workers (whose state is saved in its place)."""
        return self.runner if self.workers is None else self.workers

    def state_dict(self) -> dict[str, Any]:
        """Critic, targets, optimisers, the rollout state, the pending sequences and the exploration noise
        (``state_keys``); not the
        replay buffer (see the module docstring)."""
        return {"critic_state": self.critic.state_dict(), "target_actor": self.nets.target_actor.state_dict(),
                "target_critic": self.nets.target_critic.state_dict(),
                **self.opt.state_dict(), "runner": self.rollouts().state_dict(), "pending": self.pending.tensors(),
                "noise": self.noise.clone()}

    def load_state_dict(self, state: dict[str, Any], path: Path) -> None:
        """Restores ``state_dict()`` from a checkpoint of this run; the replay buffer starts empty.

        Raises:
            CheckpointError: If a net, an optimiser or the rollout state does not fit.
        """
        load_weights(self.critic, state["critic_state"], path, "critic")
        load_weights(self.nets.target_actor, state["target_actor"], path, "target actor")
        load_weights(self.nets.target_critic, state["target_critic"], path, "target critic")
        with restoring(path, "optimiser or rollout state"):
            self.opt.load_state_dict(state)
            self.rollouts().load_state_dict(state["runner"])
            for k, v in self.pending.tensors().items():
                v.copy_(state["pending"][k])
            self.noise.copy_(state["noise"])

    def transfer(self, ckpt: dict[str, Any], path: Path) -> str:
        """``init_from`` a MADDPG checkpoint: its critic too when the critic's config matches (the critic is
        entity-count independent); the targets start as copies of the online nets."""
        if same_critic(ckpt, self.critic):
            load_weights(self.critic, ckpt["critic_state"], path, "critic")
            return "critic loaded"
        return "the critic starts fresh (its config differs)"

    def value_critic(self) -> tuple[None, None]:
        """MADDPG has no state-value critic: recordings plot none."""
        return None, None
