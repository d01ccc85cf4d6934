"""MAPPO (Yu et al. 2022) with recurrent entity-set policies on hgap-mj, read top to bottom.

``hgap_mj.algos.experiment.train(MAPPO, config)`` runs it (run directory, resume, evaluation,
checkpoints, logging); this file is the algorithm:

    MAPPO(cfg, env): actor, critic, separate Adam optimisers, value normaliser, the rollout state
    MAPPO.iteration():
        rollout: T steps of B arenas, continuing their running episodes and hidden states,
                 actions sampled from TanhNormal(move) × MaskedCategorical(engage)
        targets: the critic's values of the whole rollout, bootstraps, GAE (γ, λ), normalisers
                 (``value_targets``)
        PPO: epochs × minibatches of whole (chunk, arena) sequences, separate Adam for actor/critic

Details, after the MAPPO reference implementation (``marlbenchmark/on-policy``):

* **Centralised critic** on the agent-specific global state (``VecEnv.state()``: own features and
  the true, unmasked rows of every entity). It is feed-forward, so its values are computed after
  the rollout for all ``(T+1)·B·N`` states at once, which is much cheaper than per step.
* **Rollouts carry over**: arenas are not reset between iterations, so episodes and hidden states run
  across rollouts (the MAPPO reference does the same) and ``rollout_length`` (T) is free of the episode
  limit. The default T = 400 was measured: shorter rollouts (50, 200) learned more slowly per env step.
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
* **Exact resume**: ``state_dict`` holds the critic, both optimisers, the value normaliser and the
  ``Runner`` (env state, hidden states, action RNG; with Ray, every worker's); minibatch shuffling is derived
  from ``(seed, iteration)``.
* **Data-parallel updates** (``learn_processes``; ``algos.data_parallel``): helper processes compute ``ppo_loss``'s
  gradient on slices of every minibatch; each term is a sum over a slice divided by the whole minibatch's count, so
  the slices add up to the minibatch.
* **Distributed rollouts** (``distributed=ray``; ``algos.distributed``): Ray workers fill shards of the rollout
  (``RolloutCollection``); everything after the rollout is unchanged.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch import Tensor

from hgap_mj.algos.acting import Acted, RolloutStats, Runner, act, build_actor, on_device
from hgap_mj.algos.buffers import Rollout, minibatch_units
from hgap_mj.algos.collector import Explore, collect
from hgap_mj.algos.checkpoint import load_weights, observation_space, restoring, same_critic
from hgap_mj.algos.data_parallel import GradientHelpers
from hgap_mj.algos.distributed import RayRollouts
from hgap_mj.algos.mappo_config import MAPPOConfig
from hgap_mj.algos.normalizers import ValueNorm
from hgap_mj.algos.optimisers import Optimisers
from hgap_mj.algos.value_targets import compute_targets, critic_values
from hgap_mj.env import VecEnv
from hgap_mj.nets import AgentNet, HybridActionDist, ValueCritic, build_critic
from hgap_mj.nets.base import unroll_steps


METRICS = (
    "train/win_rate", "train/return", "train/episode_length", "train/episodes",
    "loss/policy", "loss/value", "loss/entropy_move", "loss/entropy_engage",
    "stats/approx_kl", "stats/clipfrac", "stats/explained_variance", "stats/value_norm_mean", "stats/value_norm_std",
    "stats/move_std", "stats/grad_norm_actor", "stats/grad_norm_critic", "stats/lr_actor", "stats/lr_critic",
    "stats/invalid_engagements", "stats/physics_faults", "stats/updates", "stats/skipped_updates",
    "perf/sps", "perf/agent_sps", "perf/env_s", "perf/inference_s", "perf/learn_s",
)
"""What ``MAPPO.iteration`` reports: the columns of metrics.csv before the evaluation's."""


# ============================================================================ building blocks
def build_nets(cfg: MAPPOConfig, env: VecEnv) -> tuple[AgentNet, ValueCritic]:
    """The shared actor (``cfg.model``) and the centralised critic (``cfg.critic``) for ``env``'s sizes."""
    space = observation_space(env.own_dim, env.num_entities, env.entity_dim)
    crit = {k: v for k, v in cfg.critic.items() if k != "name"}
    return build_actor(cfg.model, env), build_critic(cfg.critic["name"], space, feature_names=env.feature_names(), **crit)


def move_std_cap(cfg: MAPPOConfig, progress: float) -> float:
    """The bound on the move std at ``progress`` in [0, 1) of the run: log-linear from ``move_std_cap`` to
    ``move_std_cap_end``."""
    assert cfg.move_std_cap is not None
    start, end = math.log(cfg.move_std_cap), math.log(cfg.move_std_cap_end)
    return math.exp(start + progress * (end - start))


def shuffle_rng(seed: int, iteration: int) -> np.random.Generator:
    """The minibatch-shuffling RNG of an iteration."""
    return np.random.default_rng(np.random.SeedSequence([seed, iteration, 1]))


def huber(err: Tensor, delta: float) -> Tensor:
    """Elementwise Huber loss: ``err²/2`` within ``±delta``, linear beyond."""
    a = err.abs()
    return torch.where(a <= delta, 0.5 * err.square(), delta * (a - 0.5 * delta))


# ============================================================================ rollout
def sampled_policy(actor: AgentNet, num_agents: int) -> Explore:
    """MAPPO's exploration (a ``collector.Explore``): the stochastic policy's own samples."""
    def explore(inputs: dict[str, Tensor], hidden: Tensor, generator: torch.Generator) -> tuple[Acted, Tensor, Tensor]:
        step = act(actor, inputs, hidden, deterministic=False, generator=generator)
        return step, step.action.move.view(-1, num_agents, 2), step.action.engage.view(-1, num_agents)
    return explore


def collect_rollout(runner: Runner, actor: AgentNet, buf: Rollout,
                    on_step: Callable[[int], None] | None = None) -> RolloutStats:
    """Fills ``buf`` with ``T`` steps of the stochastic policy, continuing ``runner``'s episodes (``collector``).

    ``on_step(t)`` is called after every env step (the progress bar; tests inject faults with it).
    """
    return collect(runner, sampled_policy(actor, runner.env.num_agents), buf, range(buf.length), on_step)


# ============================================================================ distributed rollouts (distributed=ray)
class RolloutCollection:
    """MAPPO on a Ray rollout worker (a ``distributed.Collection``): ``rollout_length`` steps of the worker's arenas
    into its own ``Rollout``, of which it sends back what the workers fill (the learner computes the values,
    advantages and returns)."""

    arena_axis = 1
    fields = ("own", "entities", "entity_mask", "engage_mask", "active", "starts", "hidden", "move", "engage",
              "logp", "reward", "done", "terminated", "state_own", "state_entities")

    def __init__(self, cfg: MAPPOConfig, env: VecEnv, seed: int) -> None:
        self.actor = build_actor(cfg.model, env)
        self.runner = Runner.start(env, self.actor, seed)
        self.buf = Rollout.allocate(cfg.rollout_length, env.num_envs, env.num_agents, env.num_entities, env.own_dim,
                                    env.entity_dim, self.actor.hidden_dim)

    def collect(self) -> tuple[dict[str, np.ndarray], RolloutStats]:
        stats = collect_rollout(self.runner, self.actor, self.buf)
        return {k: getattr(self.buf, k).numpy() for k in self.fields}, stats

    def state_dict(self) -> dict[str, Any]:
        return self.runner.state_dict()

    def load_state_dict(self, state: dict[str, Any]) -> None:
        self.runner.load_state_dict(state)


# ============================================================================ update
LOSS_FIELDS = ("own", "entities", "entity_mask", "starts", "hidden", "engage_mask", "move", "engage", "logp",
               "advantages", "active", "state_own", "state_entities", "targets", "values")
"""The chunked rollout fields ``ppo_loss`` reads (``targets``: the returns, normalised)."""


def policy_distribution(actor: AgentNet, mb: dict[str, Tensor]) -> HybridActionDist:
    """The actor's action distribution over chunks of a rollout (``Rollout.chunks``), unrolled from each chunk's
    stored hidden state and reset at episode starts."""
    mean, log_std, logits = unroll_steps(actor, mb["own"], mb["entities"], mb["entity_mask"], mb["starts"],
                                         mb["hidden"][:, 0])
    return HybridActionDist(mean, log_std, logits, mb["engage_mask"])


def ppo_loss(nets: tuple[AgentNet, ValueCritic], mb: dict[str, Tensor], cfg: MAPPOConfig, denom: Tensor
             ) -> tuple[Tensor, dict[str, Tensor]]:
    """PPO's loss on a minibatch, or on a slice of one. Actor: clipped surrogate minus the per-part entropy bonus
    (the engage mask restricts the categorical); critic: clipped Huber loss on normalised returns, for alive
    agents only (it is feed-forward, so dead agents' states are simply left out). Every term is a sum over the
    active agent steps divided by ``denom``, the active count of the whole minibatch, so that the slices' losses
    and gradients add up to the minibatch's. Returns the loss (actor + ``value_loss_coef`` · critic) and its
    terms and statistics, reduced the same way."""
    actor, critic = nets
    dist = policy_distribution(actor, mb)
    logp = dist.log_prob(mb["move"], mb["engage"]).total
    entropy = dist.entropy()
    logratio = logp - mb["logp"]
    ratio = logratio.exp()
    adv = mb["advantages"]
    surrogate = torch.min(ratio * adv, ratio.clamp(1 - cfg.clip_coef, 1 + cfg.clip_coef) * adv)
    active = mb["active"]
    weight = active.to(surrogate.dtype)

    def active_mean(x: Tensor) -> Tensor:
        return (x * weight).sum() / denom

    policy_loss = -active_mean(surrogate)
    entropy_move = active_mean(entropy.move)
    entropy_engage = active_mean(entropy.engage)
    actor_loss = policy_loss - cfg.ent_coef_move * entropy_move - cfg.ent_coef_engage * entropy_engage

    value_loss = torch.zeros((), device=adv.device)
    if active.any():
        values = critic_values(critic, mb["state_own"][active], mb["state_entities"][active], batch=1 << 30)
        target, v_old = mb["targets"][active], mb["values"][active]
        value_loss_raw = huber(target - values, cfg.huber_delta)
        if cfg.value_clip_coef > 0:
            clipped = v_old + (values - v_old).clamp(-cfg.value_clip_coef, cfg.value_clip_coef)
            value_loss_raw = torch.max(value_loss_raw, huber(target - clipped, cfg.huber_delta))
        value_loss = value_loss_raw.sum() / denom
    with torch.no_grad():
        terms = {"loss/policy": policy_loss.detach(), "loss/value": value_loss.detach(),
                 "loss/entropy_move": entropy_move.detach(), "loss/entropy_engage": entropy_engage.detach(),
                 "stats/approx_kl": active_mean((ratio - 1) - logratio),
                 "stats/clipfrac": active_mean(((ratio - 1).abs() > cfg.clip_coef).float()),
                 "stats/move_std": active_mean(dist.move_std.mean(-1))}
    return actor_loss + cfg.value_loss_coef * value_loss, terms


def ppo_update(actor: AgentNet, critic: ValueCritic, opt: Optimisers, value_norm: ValueNorm | None, buf: Rollout,
               cfg: MAPPOConfig, rng: np.random.Generator, helpers: GradientHelpers | None = None
               ) -> dict[str, float]:
    """PPO epochs over chunked recurrent minibatches; returns the mean of each loss term and statistic.

    With ``helpers`` (``learn_processes`` > 1), each minibatch's sequences are split in near-equal slices: the
    helpers compute the gradients of ``ppo_loss`` on all but the first while this process computes the first,
    then adds theirs to its own, in helper order, and clips and steps.
    """
    N = buf.own.shape[2]
    L = cfg.chunk_length
    ch = buf.chunks(L)  # every field as (U, L, N, ...)
    ch["targets"] = value_norm.normalize(ch["returns"]) if value_norm is not None else ch["returns"]
    ch = {k: ch[k] for k in LOSS_FIELDS}
    U = ch["own"].shape[0]
    num_mb = max(1, round(U * L * N / cfg.minibatch_size))
    if helpers is not None:
        helpers.set_data(ch)
    sums: dict[str, float] = {}
    updates = skipped = 0
    stop = False
    for _epoch in range(cfg.epochs):
        for idx_np in minibatch_units(U, num_mb, rng):
            idx = on_device(idx_np, buf.own.device)
            active = ch["active"][idx]
            denom = active.to(torch.float32).sum().clamp(min=1.0)
            # every process gets at least one sequence (a minibatch of fewer units than processes leaves some idle)
            slices = np.array_split(idx_np, min(1 + len(helpers), len(idx_np))) if helpers is not None else [idx_np]
            for k, part in enumerate(slices[1:]):
                helpers.start(k, part, denom)
            mine = idx if helpers is None else on_device(slices[0], buf.own.device)
            loss, terms = ppo_loss((actor, critic), {k: v[mine] for k, v in ch.items()}, cfg, denom)
            opt.actor.zero_grad(set_to_none=True)
            opt.critic.zero_grad(set_to_none=True)
            loss.backward()
            loss_value = float(loss.detach())
            terms = {k: float(v) for k, v in terms.items()}
            if helpers is not None:  # their slices' gradients join this one's, in a fixed order
                for part_loss, part_terms in helpers.add_gradients(len(slices) - 1):
                    loss_value += part_loss
                    terms = {k: v + part_terms[k] for k, v in terms.items()}
            grad_actor = torch.nn.utils.clip_grad_norm_(actor.parameters(), cfg.max_grad_norm)
            grad_critic = torch.nn.utils.clip_grad_norm_(critic.parameters(), cfg.max_grad_norm)
            move_std = terms.pop("stats/move_std")  # of the last minibatch, not a mean over them

            # a non-finite loss or gradient skips the whole update (it would poison the weights) and is counted
            if not all(math.isfinite(float(x)) for x in (loss_value, grad_actor, grad_critic)):
                skipped += 1
                continue
            opt.actor.step()
            if active.any():
                opt.critic.step()
            terms.update({"stats/grad_norm_actor": float(grad_actor), "stats/grad_norm_critic": float(grad_critic)})
            for k, v in terms.items():
                sums[k] = sums.get(k, 0.0) + v
            updates += 1
            if cfg.target_kl is not None and terms["stats/approx_kl"] > cfg.target_kl:
                stop = True
                break
        if stop:
            break
    out = {k: v / updates for k, v in sums.items()} if updates else {}
    out["stats/updates"] = updates
    out["stats/skipped_updates"] = skipped
    out["stats/move_std"] = move_std
    return out


# ============================================================================ the algorithm
class MAPPO:
    """MAPPO as an ``config.Algorithm``: what it builds, one iteration, and its checkpointed state."""

    name = "mappo"
    config_cls = MAPPOConfig
    metrics = METRICS
    state_keys = ("critic_state", "actor_optim", "critic_optim", "value_norm", "runner")

    def __init__(self, cfg: MAPPOConfig, env: VecEnv) -> None:
        self.cfg = cfg
        device = torch.device(cfg.device)
        actor, critic = build_nets(cfg, env)  # initialised on the CPU, so every device starts from the same weights
        self.actor, self.critic = actor.to(device), critic.to(device)
        self.opt = Optimisers.adam(self.actor, self.critic, cfg.lr_actor, cfg.lr_critic, cfg.adam_eps, cfg.weight_decay)
        self.value_norm = ValueNorm(device=device) if cfg.value_norm else None
        self.num_envs, self.num_agents, self.num_entities = env.num_envs, env.num_agents, env.num_entities
        # the arenas are stepped here (runner), or by Ray workers (workers) that never touch ``env``
        self.runner = Runner.start(env, self.actor, cfg.seed) if cfg.distributed == "none" else None
        self.workers = RayRollouts(RolloutCollection, cfg, env.num_envs) if cfg.distributed == "ray" else None
        self.buf = Rollout.allocate(cfg.rollout_length, env.num_envs, env.num_agents, env.num_entities, env.own_dim,
                                    env.entity_dim, self.actor.hidden_dim, device)
        self.steps_per_iteration = cfg.rollout_length * env.num_envs
        self.learn_processes = cfg.learn_processes or (2 if device.type == "cpu" and torch.get_num_threads() >= 2 else 1)
        self.helpers: GradientHelpers | None = None  # started by the first update, so that the weights are final

    def rollouts(self) -> Runner | RayRollouts:
        """What steps the arenas: the local runner, or the Ray workers (whose state is saved in its place)."""
        return self.runner if self.workers is None else self.workers

    def iteration(self, iteration: int, num_iterations: int, on_env_steps: Callable[[int], None]) -> dict[str, float]:
        """LR schedule, rollout, targets, PPO update; returns ``METRICS``."""
        cfg, actor, critic, opt, value_norm, buf = self.cfg, self.actor, self.critic, self.opt, self.value_norm, self.buf
        T, B, N = buf.length, self.num_envs, self.num_agents
        it_start = time.perf_counter()
        frac = 1.0 - (iteration - 1) / num_iterations if cfg.anneal_lr else 1.0
        for group, lr in ((opt.actor, cfg.lr_actor), (opt.critic, cfg.lr_critic)):
            for g in group.param_groups:
                g["lr"] = lr * frac
        if cfg.move_std_cap is not None:  # sampled by the rollout and the update alike, and sent to Ray workers
            actor.cap_move_std(move_std_cap(cfg, (iteration - 1) / num_iterations))

        # ---- rollout
        actor.eval(), critic.eval()
        if self.workers is None:
            stats = collect_rollout(self.runner, actor, buf, on_step=lambda _t: on_env_steps(B))
        else:
            stats = self.workers.collect(actor, buf)
            on_env_steps(T * B)

        # ---- values, bootstrap, GAE, normalisers
        t_values = time.perf_counter()
        ev = compute_targets(buf, stats, critic, value_norm, cfg.gamma, cfg.gae_lambda, cfg.norm_advantages)

        # ---- PPO update
        t_learn = time.perf_counter()
        actor.train(), critic.train()
        rng = shuffle_rng(cfg.seed, iteration)
        if self.learn_processes == 1:
            losses = ppo_update(actor, critic, opt, value_norm, buf, cfg, rng)
        else:  # P processes with 1/P of the threads each
            threads = torch.get_num_threads()
            per_process = max(1, threads // self.learn_processes)
            if self.helpers is None:
                self.helpers = GradientHelpers((actor, critic), ppo_loss, (cfg,), self.learn_processes - 1, per_process)
            torch.set_num_threads(per_process)
            try:
                losses = ppo_update(actor, critic, opt, value_norm, buf, cfg, rng, self.helpers)
            finally:
                torch.set_num_threads(threads)
        learn_s = time.perf_counter() - t_learn
        dt = time.perf_counter() - it_start
        return {
            **stats.iteration_metrics(T * B, N, dt), **losses,
            "stats/explained_variance": ev,
            "stats/value_norm_mean": float(value_norm.mean) if value_norm is not None else 0.0,
            "stats/value_norm_std": float(value_norm.std) if value_norm is not None else 1.0,
            "stats/lr_actor": opt.actor.param_groups[0]["lr"], "stats/lr_critic": opt.critic.param_groups[0]["lr"],
            "perf/inference_s": stats.inference_s + (t_learn - t_values), "perf/learn_s": learn_s,
        }

    def close(self) -> None:
        """Stops the data-parallel helpers, if any (idempotent; a later iteration starts them again)."""
        if self.helpers is not None:
            self.helpers.close()
            self.helpers = None

    def state_dict(self) -> dict[str, Any]:
        """Critic, optimisers, value normaliser and the rollout state (``state_keys``)."""
        return {"critic_state": self.critic.state_dict(), **self.opt.state_dict(),
                "value_norm": self.value_norm.state_dict() if self.value_norm is not None else {},
                "runner": self.rollouts().state_dict()}

    def load_state_dict(self, state: dict[str, Any], path: Path) -> None:
        """Restores ``state_dict()`` from a checkpoint of this run.

        Raises:
            CheckpointError: If the critic, an optimiser, the normaliser or the rollout state does not fit.
        """
        load_weights(self.critic, state["critic_state"], path, "critic")
        with restoring(path, "optimiser, value-normaliser or rollout state"):
            self.opt.load_state_dict(state)
            if self.value_norm is not None:
                self.value_norm.load_state_dict(state["value_norm"])
            self.rollouts().load_state_dict(state["runner"])

    def transfer(self, ckpt: dict[str, Any], path: Path) -> str:
        """``init_from`` a MAPPO checkpoint: its critic and value normaliser when the critic's name and config match
        and it is entity-count independent (``hgap``) or M is unchanged; otherwise the critic starts fresh."""
        critic = self.critic
        if same_critic(ckpt, critic) and (critic.name == "hgap"
                                       or ckpt["obs_dims"]["num_entities"] == self.num_entities):
            load_weights(critic, ckpt["critic_state"], path, "critic")
            if self.value_norm is not None and ckpt["value_norm"]:
                self.value_norm.load_state_dict(ckpt["value_norm"])
            return "critic and value normaliser loaded"
        return "the critic starts fresh (its config differs, or it depends on the entity count, which changed)"

    def value_critic(self) -> tuple[ValueCritic, ValueNorm | None]:
        """The value critic and its normaliser (recordings plot the values)."""
        return self.critic, self.value_norm
