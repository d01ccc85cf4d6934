"""MADDPG: sequence replay and episode boundaries, polyak targets, straight-through Gumbel-softmax, the joint-action
Q critic's invariances, resume, and the run machinery end to end.

Fast: tiny arenas, few steps. The short learning check (one robot's spread, in the default run) is
``test_hgap_maddpg_improves_on_a_one_robot_spread_within_a_short_budget``; the bounded ones (``slow``) are
``test_hgap_maddpg_learns_arena_3v3_vs_static`` and ``test_hgap_maddpg_beats_random_commands_on_spread_3``.
"""

from __future__ import annotations

import copy
import dataclasses
import csv
import math
from pathlib import Path

import numpy as np
import pytest
import torch
from nets_helpers import ENTITY_DIM, OWN_DIM, CounterActor, obs_space, randomise_parameters
from run_helpers import interrupt_at, metric_rows

import hgap_mj
from hgap_mj.algos import config as algo_config
from hgap_mj.algos import maddpg, runs
from hgap_mj.algos.acting import Runner
from hgap_mj.algos.checkpoint import load_checkpoint
from hgap_mj.algos.experiment import train
from hgap_mj.algos.optimisers import Optimisers
from hgap_mj.algos.buffers import SequenceReplay, Sequences
from hgap_mj.algos.collector import collect
from hgap_mj.algos.maddpg import MADDPG, MADDPGConfig, NoisyMoves, polyak_update
from hgap_mj.nets.distributions import gumbel_softmax_st
from hgap_mj.algos.value_targets import n_step_targets
from hgap_mj.nets import build_joint_q_critic
from hgap_mj.nets.base import unroll_steps
from hgap_mj.nets.critics import _target_table

SMALL_NET = {"embed_dim": 16, "hidden_dim": 16, "hyper_hidden_dim": 8}


def tiny_config(run_dir: Path | None, **kw) -> dict:
    cfg = {
        "task": {"name": "arena_3v3", "opponent": "static", "episode_limit": 15},  # episodes span sequences
        "model": {"name": "hgap", **SMALL_NET}, "critic": {"name": "hgap", **SMALL_NET},
        "num_envs": 2, "sequence_length": 5, "burn_in": 3, "batch_size": 4, "buffer_size": 16, "learning_starts": 4,
        "updates_per_iteration": 2, "total_steps": 40, "env_threads": 1, "checkpoint_every": 1, "progress": False,
        "tensorboard": False, "eval": {"every": 20, "episodes": 2, "num_envs": 2},
        "run_dir": None if run_dir is None else str(run_dir),
    }
    cfg.update(kw)
    return cfg


# ------------------------------------------------------------------------------ replay of sequences
def test_replay_sequences_continue_episodes_and_mark_every_boundary() -> None:
    """Episodes of 7 steps, sequences of 3 burn-in + 5 steps: the burn-in is the previous rollout's tail, every
    step whose next entry starts another episode is flagged (so it gets no bootstrapped target), and the training
    unroll from the stored hidden state resets at each episode start, reproducing the rollout's hidden states."""
    limit, K, L, B = 7, 3, 5, 2
    env = hgap_mj.make_vec_env("arena_3v3", B, nthread=1, opponent="static", episode_limit=limit)
    N = env.num_agents
    actor = CounterActor(env.num_entities)
    runner = Runner(env, env.reset(seed=0)[0], actor.initial_state(B * N), np.ones(B, dtype=bool),
                    torch.Generator().manual_seed(0))
    pending = Sequences.allocate(B, K + L, N, env.num_entities, env.own_dim, env.entity_dim, actor.hidden_dim)
    replay = SequenceReplay(8, pending)
    for _ in range(4):
        collect(runner, NoisyMoves(actor, N, 0.0, torch.zeros(B * N, 2), 0.0), pending, range(K, K + L))
        replay.add(pending)
        pending.shift(L)
    assert replay.size == 8 and replay.next == 0
    data = replay.data
    # sequence i (iteration i // B) covers global steps 5·it − 3 .. 5·it + 4, and the observation after them
    for c in range(8):
        it = c // B
        first = L * it - K
        steps = torch.arange(first, first + K + L + 1)
        real = steps >= 0  # the first rollout's burn-in is zero padding
        since_start = (steps % limit).float()
        assert torch.equal(data.hidden[c, real, :, 0], since_start[real].view(-1, 1).expand(-1, N)), c
        assert torch.equal(data.starts[c, real], (steps[real] % limit) == 0), c
        ends = (steps[:-1] % limit) == limit - 1
        assert torch.equal(data.truncated[c, real[:-1]], ends[real[:-1]]) and not data.terminated[c].any()
        # the boundary rule: where the next entry is a new episode's first step, the step ended its episode
        assert torch.equal(data.starts[c, 1:][real[1:]] & real[:-1][real[1:]],
                           (data.truncated[c] | data.terminated[c])[real[1:]] & real[:-1][real[1:]])
    # the training unroll (zero padding, then reset at every start) sees exactly the rollout's hidden states
    obs_entities = data.entities * data.entity_mask.unsqueeze(-1)
    mean, _, _ = unroll_steps(actor, data.own, obs_entities, data.entity_mask, data.starts, data.hidden[:, 0])
    assert torch.equal(mean[2:], data.hidden[2:])  # sequences after the first rollout's padding


def _algo(seed: int = 0, **kw) -> MADDPG:
    cfg = MADDPGConfig.from_any(tiny_config(None, **kw))
    env = hgap_mj.make_vec_env("arena_3v3", cfg.num_envs, nthread=1, opponent="static", episode_limit=7)
    torch.manual_seed(seed)
    return MADDPG(cfg, env)


def _filled(algo: MADDPG, iterations: int = 4) -> None:
    for _ in range(iterations):
        burn_in, N = algo.cfg.burn_in, algo.runner.env.num_agents
        collect(algo.runner, NoisyMoves(algo.actor, N, 0.3, algo.noise, 0.9), algo.pending,
                range(burn_in, burn_in + algo.cfg.sequence_length))
        algo.replay.add(algo.pending)
        algo.pending.shift(algo.cfg.sequence_length)


def test_truncated_steps_are_masked_out_of_the_td_loss() -> None:
    """Garbage rewards on the steps that end an episode by truncation change neither loss nor any weight."""
    algo = _algo()
    _filled(algo)
    batch = algo.replay.sample(8, np.random.default_rng(0))
    K = algo.cfg.burn_in
    assert batch["truncated"][:, K:].any()
    garbage = {k: v.clone() for k, v in batch.items()}
    garbage["reward"][garbage["truncated"]] = 1e6
    results = []
    for b in (batch, garbage):
        nets = copy.deepcopy(algo.nets)
        opt = Optimisers(torch.optim.Adam(nets.actor.parameters()), torch.optim.Adam(nets.critic.parameters()))
        torch.manual_seed(1)  # the same Gumbel noise
        results.append((maddpg.maddpg_update(nets, opt, b, algo.cfg), nets))
    (out_a, nets_a), (out_b, nets_b) = results
    assert out_a["stats/updates"] == 1 and out_a["loss/critic"] == out_b["loss/critic"]
    for net in ("actor", "critic", "target_critic"):
        for (k, v), w in zip(getattr(nets_a, net).state_dict().items(), getattr(nets_b, net).state_dict().values()):
            assert torch.equal(v, w), (net, k)


def test_reward_scale_scales_the_rewards_in_the_td_targets_only() -> None:
    """reward_scale 0.25 on a batch gives the update that scale 1 gives on that batch with rewards × 0.25."""
    algo = _algo()
    _filled(algo)
    batch = algo.replay.sample(8, np.random.default_rng(0))
    batch["reward"] = torch.randn(batch["reward"].shape, generator=torch.Generator().manual_seed(0))
    scaled = {k: v.clone() for k, v in batch.items()}
    scaled["reward"] *= 0.25
    results = []
    for b, cfg in ((batch, dataclasses.replace(algo.cfg, reward_scale=0.25)), (scaled, algo.cfg)):
        nets = copy.deepcopy(algo.nets)
        opt = Optimisers(torch.optim.Adam(nets.actor.parameters()), torch.optim.Adam(nets.critic.parameters()))
        torch.manual_seed(1)  # the same Gumbel noise
        results.append((maddpg.maddpg_update(nets, opt, b, cfg), nets))
    (out_a, nets_a), (out_b, nets_b) = results
    assert out_a["stats/target"] == out_b["stats/target"] and out_a["loss/critic"] == out_b["loss/critic"]
    for (k, v), w in zip(nets_a.critic.state_dict().items(), nets_b.critic.state_dict().values()):
        assert torch.equal(v, w), k
    assert batch["reward"].abs().sum() == 4 * scaled["reward"].abs().sum()  # the batch itself is left alone


# ------------------------------------------------------------------------------ targets
def test_n_step_targets_stop_at_sequence_ends_terminations_and_truncations() -> None:
    r = torch.tensor([[1.0, 2.0, 3.0, 4.0, 5.0]])
    q = torch.tensor([[10.0, 20.0, 30.0, 40.0, 50.0]]).unsqueeze(-1)  # Q'(s_{t+1})
    none = torch.zeros(1, 5, dtype=torch.bool)
    one_step, valid = n_step_targets(r, none, none, q, 0.5, 1)
    assert one_step.squeeze(-1)[0].tolist() == [6.0, 12.0, 18.0, 24.0, 30.0] and valid.all()
    two_step, _ = n_step_targets(r, none, none, q, 0.5, 2)
    assert two_step.squeeze(-1)[0].tolist() == [7.0, 11.0, 15.0, 19.0, 30.0]  # the last step's window is cut
    terminated = none.clone()
    terminated[0, 2] = True  # no bootstrap past a termination
    out, valid = n_step_targets(r, terminated, none, q, 0.5, 3)
    assert out.squeeze(-1)[0].tolist() == [2.75, 3.5, 3.0, 19.0, 30.0] and valid.all()
    truncated = none.clone()
    truncated[0, 2] = True  # windows stop before it and bootstrap with Q'(s_2); it has no target itself
    out, valid = n_step_targets(r, none, truncated, q, 0.5, 3)
    assert out[0, [0, 1, 3, 4], 0].tolist() == [7.0, 12.0, 19.0, 30.0] and valid.tolist() == [[1, 1, 0, 1, 1]]


def test_target_networks_move_by_exactly_tau() -> None:
    algo = _algo(tau=0.25)
    nets = algo.nets
    randomise_parameters(nets.actor, seed=3)  # online ≠ target
    before = {n: copy.deepcopy(getattr(nets, n).state_dict()) for n in ("target_actor", "target_critic")}
    polyak_update(nets.target_actor, nets.actor, 0.25)
    for k, v in nets.target_actor.state_dict().items():
        expected = before["target_actor"][k] + 0.25 * (nets.actor.state_dict()[k] - before["target_actor"][k])
        torch.testing.assert_close(v, expected, rtol=0, atol=1e-6)
    # inside an update: target' = target + τ·(online after the step − target)
    _filled(algo)
    before = {n: copy.deepcopy(getattr(nets, n).state_dict()) for n in ("target_actor", "target_critic")}
    out = maddpg.maddpg_update(nets, algo.opt, algo.replay.sample(4, np.random.default_rng(0)), algo.cfg)
    assert out["stats/updates"] == 1
    for target, online in (("target_actor", "actor"), ("target_critic", "critic")):
        moved = False
        for k, v in getattr(nets, target).state_dict().items():
            old, new_online = before[target][k], getattr(nets, online).state_dict()[k]
            torch.testing.assert_close(v, old + 0.25 * (new_online - old), rtol=0, atol=1e-6)
            moved |= not torch.equal(v, old)
        assert moved, target


# ------------------------------------------------------------------------------ Gumbel-softmax
def test_straight_through_gumbel_is_one_hot_never_masked_and_has_gradients() -> None:
    torch.manual_seed(0)
    logits = torch.randn(2000, 6, requires_grad=True)
    mask = torch.rand(2000, 6) < 0.5
    mask[:, 0] = False  # "none" is allowed even when the mask says otherwise
    y = gumbel_softmax_st(logits, mask, tau=1.0)
    assert torch.equal(y.detach().sum(-1), torch.ones(2000)) and set(y.detach().unique().tolist()) <= {0.0, 1.0}
    allowed = mask.clone()
    allowed[:, 0] = True
    assert not (y.detach().bool() & ~allowed).any()  # masked options are never chosen
    assert (y.detach()[:, 1:].sum(0) > 0).all()  # every target option is chosen somewhere
    (y * torch.randn(6)).sum().backward()
    grad = logits.grad
    assert (grad[~allowed] == 0).all()
    rows = allowed.sum(-1) > 1  # rows with a choice: the gradient reaches their allowed logits
    assert (grad[rows].abs().sum(-1) > 0).all()
    # the sampled frequencies are the masked categorical's probabilities
    probs = torch.softmax(logits.detach()[0].masked_fill(~allowed[0], -math.inf), -1)
    torch.manual_seed(1)
    draws = gumbel_softmax_st(logits.detach()[:1].expand(20000, 6), mask[:1].expand(20000, 6), tau=1.0).mean(0)
    torch.testing.assert_close(draws, probs, atol=0.015, rtol=0)


# ------------------------------------------------------------------------------ the joint-action Q critic
def test_slot_convention_matches_the_env() -> None:
    """``critics._target_table`` assumes the env's slot order (other learners in order, then the rest)."""
    for task in ("arena_3v3", "arena_5v5"):
        env = hgap_mj.make_vec_env(task, 1, nthread=1)
        N, M = env.num_agents, env.num_entities
        ally, target = _target_table(N, M)
        for i in range(N):
            for k in range(N):
                for j in range(M):
                    entity = env.slots[k, j]  # learner k's row j
                    r = int(target[i, k, j].argmax())
                    assert (r == M) if entity == i else (env.slots[i, r] == entity)
                if k != i:
                    assert env.slots[i, int(ally[i, k].argmax())] == k


def world(gen: torch.Generator, n: int = 3, others: int = 4, batch: int = 5):
    """Random per-viewer features of every entity, moves and engagement targets (entity ids, -1 = none):
    learners are ids 0..n-1, enemies n.."""
    ids = n + others
    feats = torch.randn(batch, n, ids, ENTITY_DIM, generator=gen, dtype=torch.float64)
    own = torch.randn(batch, n, OWN_DIM, generator=gen, dtype=torch.float64)
    move = torch.rand(batch, n, 2, generator=gen, dtype=torch.float64) * 2 - 1
    targets = torch.randint(-1, ids, (batch, n), generator=gen)
    targets[targets == torch.arange(n)] = -1  # nobody engages itself
    return own, feats, move, targets


def views(own, feats, move, targets):
    """The critic's inputs for a world: each learner's rows (others in order, then the rest) and its option."""
    B, n, ids, _ = feats.shape
    rows = [[e for e in range(ids) if e != i] for i in range(n)]
    entities = torch.stack([feats[:, i, rows[i]] for i in range(n)], dim=1)
    engage = torch.zeros(B, n, dtype=torch.long)
    for b in range(B):
        for k in range(n):
            if targets[b, k] >= 0:
                engage[b, k] = 1 + rows[k].index(int(targets[b, k]))
    return own, entities, torch.ones(entities.shape[:3], dtype=torch.bool), move, \
        torch.nn.functional.one_hot(engage, ids).double()


def relabel(own, feats, move, targets, learners: torch.Tensor, others: torch.Tensor):
    """The same world with learner ``i'`` being old learner ``learners[i']`` and other ``j'`` old ``others[j']``."""
    n = own.shape[1]
    old_of_new = torch.cat([learners, n + others])
    new_of_old = torch.argsort(old_of_new)
    t = targets[:, learners]
    t = torch.where(t >= 0, new_of_old[t.clamp(min=0)], t)
    return own[:, learners], feats[:, learners][:, :, old_of_new], move[:, learners], t


@pytest.fixture(scope="module", params=[None, 4], ids=["full_H_tran", "factorised_H_tran"])
def joint_q(request):
    torch.manual_seed(0)
    critic = build_joint_q_critic("hgap", obs_space(6), embed_dim=12, hyper_hidden_dim=6, hidden_dim=16, num_heads=2,
                                  hyper_rank=request.param)
    return randomise_parameters(critic.double(), seed=2)  # zero biases at init would hide leaks


def test_an_older_checkpoints_critic_without_a_newer_key_still_matches_for_init_from() -> None:
    """``hyper_rank`` joined the critic's config later: a checkpoint without it was made with its default (the
    full ``H_tran``), so it matches a default critic and no factorised one."""
    from hgap_mj.algos.checkpoint import same_critic

    def critic(**kw):
        return build_joint_q_critic("hgap", obs_space(6), embed_dim=12, hyper_hidden_dim=6, hidden_dim=16, **kw)

    saved = {k: v for k, v in critic().config.items() if k not in ("feature_names", "hyper_rank")}
    older = {"critic": {"name": "hgap", "config": saved}}
    assert same_critic(older, critic())
    assert not same_critic(older, critic(hyper_rank=4))
    assert same_critic({"critic": {"name": "hgap", "config": {**saved, "hyper_rank": 4}}}, critic(hyper_rank=4))
    assert not same_critic({"critic": {"name": "hgap", "config": {**saved, "hidden_dim": 32}}}, critic())
    assert not same_critic({"critic": {"name": "mlp", "config": saved}}, critic())


@pytest.mark.parametrize("seed", range(4))
def test_joint_q_critic_is_invariant_to_relabelling_allies_and_enemies(joint_q, seed: int) -> None:
    gen = torch.Generator().manual_seed(seed)
    w = world(gen)
    n, others = 3, 4
    with torch.no_grad():
        q = joint_q(*views(*w))
        for learners, enemies in ((torch.randperm(n, generator=gen), torch.arange(others)),
                                  (torch.arange(n), torch.randperm(others, generator=gen)),
                                  (torch.randperm(n, generator=gen), torch.randperm(others, generator=gen))):
            q_relabelled = joint_q(*views(*relabel(*w, learners, enemies)))
            torch.testing.assert_close(q_relabelled, q[:, learners], atol=1e-10, rtol=0)


def test_joint_q_critic_knows_which_target_each_ally_engaged(joint_q) -> None:
    """Allies 1 and 2 swap their targets: the same number of engagements per enemy, a different Q."""
    gen = torch.Generator().manual_seed(7)
    own, feats, move, targets = world(gen)
    targets[:, 1], targets[:, 2] = 3, 4
    swapped = targets.clone()
    swapped[:, 1], swapped[:, 2] = 4, 3
    with torch.no_grad():
        q, q_swapped = joint_q(*views(own, feats, move, targets)), joint_q(*views(own, feats, move, swapped))
    assert ((q - q_swapped).abs() > 1e-6).all()


def test_joint_q_critic_gradients_reach_every_action_input(joint_q) -> None:
    gen = torch.Generator().manual_seed(3)
    own, entities, mask, move, engage = views(*world(gen))
    move.requires_grad_(True)
    engage.requires_grad_(True)
    joint_q(own, entities, mask, move, engage).sum().backward()
    assert (move.grad.abs().sum(-1) > 0).all() and (engage.grad.abs().sum(-1) > 0).all()
    with pytest.raises(ValueError, match="move, engage: expected shapes"):
        joint_q(own, entities, mask, move[..., :1], engage)


# ------------------------------------------------------------------------------ runs, checkpoints, resume
def test_end_to_end_run_writes_a_run_dir_and_train_evaluate_reads_it(tmp_path: Path, capsys) -> None:
    out = train(MADDPG, tiny_config(tmp_path / "run"))
    run = Path(out["run_dir"])
    for name in ("config.yaml", "metrics.csv", "curves.png", "checkpoints/last.pt", "checkpoints/best.pt"):
        assert (run / name).is_file(), name
    assert "maddpg replay buffer: 16 sequences" in capsys.readouterr().out  # its memory is reported at start-up
    rows = metric_rows(run)
    assert [int(r["iteration"]) for r in rows] == [0, 1, 2, 3, 4]
    assert sum(int(r["stats/updates"]) for r in rows[1:]) > 0
    assert all(r["stats/skipped_updates"] == "0" for r in rows[1:])
    ckpt = load_checkpoint(run / "checkpoints" / "last.pt")
    assert ckpt["algo"] == "maddpg" and ckpt["critic"]["name"] == "hgap" and ckpt["progress"]["iteration"] == 4
    assert runs.default_run_dir("arena_3v3", MADDPG.name, "hgap", 0).parts[:4] == ("runs", "arena_3v3",
                                                                                       "maddpg", "hgap")
    from train.evaluate import run as evaluate

    res = evaluate({"checkpoint": str(run / "checkpoints" / "best.pt"), "eval": {"episodes": 3, "num_envs": 2}})
    assert res.episodes == 3 and 0.0 <= res.win_rate <= 1.0


def test_resume_restores_everything_but_the_replay_buffer(tmp_path: Path) -> None:
    """As documented (module docstring, README): nets, targets, optimisers, rollout state and RNGs come back
    exactly; the replay buffer starts empty, so the resumed run's updates differ from an uninterrupted run's."""
    full = Path(train(MADDPG, tiny_config(tmp_path / "full"))["run_dir"])

    part = tmp_path / "part"
    with pytest.raises(KeyboardInterrupt):
        train(MADDPG, tiny_config(part), callback=interrupt_at(2))
    ckpt = load_checkpoint(part / "checkpoints" / "last.pt")
    assert ckpt["progress"]["iteration"] == 2

    cfg = MADDPGConfig.from_any(tiny_config(part, resume=True))
    env = hgap_mj.make_vec_env("arena_3v3", 2, nthread=1, opponent="static", episode_limit=15)
    algo = MADDPG(cfg, env)
    resolved = runs.resolved_config(cfg, env.task, algo.actor, algo.critic)
    runs.resume_run(part, algo, resolved)
    for name, key in (("actor", "actor"), ("critic", "critic_state"), ("target_actor", "target_actor"),
                      ("target_critic", "target_critic")):
        for k, v in getattr(algo.nets, name).state_dict().items():
            assert torch.equal(v, ckpt[key][k]), (name, k)
    assert algo.opt.actor.state_dict()["state"][0]["step"] == ckpt["actor_optim"]["state"][0]["step"]
    assert torch.equal(algo.runner.hidden, ckpt["runner"]["hidden"]) and torch.equal(algo.noise, ckpt["noise"])
    assert algo.replay.size == 0  # what a resume loses

    train(MADDPG, tiny_config(part, resume=True))
    resumed, uninterrupted = metric_rows(part), metric_rows(full)
    assert resumed[:3] == uninterrupted[:3]  # iterations 0..2 are the same run
    assert [r["stats/replay_sequences"] for r in resumed[3:]] == ["2", "4"]  # refilled from empty
    assert [r["stats/replay_sequences"] for r in uninterrupted[3:]] == ["6", "8"]
    # the episodes and acting continue exactly (env state and action RNG were restored)
    assert [r["train/episodes"] for r in resumed] == [r["train/episodes"] for r in uninterrupted]


def test_bad_config_values_fail_before_any_work(tmp_path: Path) -> None:
    run = tmp_path / "never"
    for bad, match in (({"critic": {"name": "mlp"}}, "critic must be hgap"), ({"tau": 0.0}, "tau"),
                       ({"batch_size": 64}, "batch_size"), ({"burn_in": -1}, "burn_in"),
                       ({"reward_scale": 0.0}, "reward_scale must be > 0"), ({"rollout_length": 5}, "rollout_length"),
                       ({"target_engage": "argmax"}, "target_engage must be one of \\('sampled', 'greedy'\\)"),
                       ({"target_noise": -0.1}, "target_noise must be >= 0"),
                       ({"target_noise_clip": 0.0}, "target_noise_clip must be > 0")):
        with pytest.raises(ValueError, match=match):
            train(MADDPG, tiny_config(run, **bad))
        assert not run.exists()


def test_hydra_config_equals_dataclass_defaults() -> None:
    from hydra import compose, initialize_config_dir
    from omegaconf import OmegaConf

    from train.config import GROUPS, register_configs

    register_configs()
    with initialize_config_dir(version_base=None, config_dir=str(Path(__file__).resolve().parents[1] / "train/conf")):
        cfg = OmegaConf.to_container(compose("maddpg", overrides=["task=arena_3v3", "model=gru"]), resolve=True)
    defaults = algo_config.to_plain(dataclasses.asdict(MADDPGConfig()))
    assert {k: v for k, v in cfg.items() if k not in GROUPS} == {k: v for k, v in defaults.items() if k not in GROUPS}
    assert cfg["critic"]["name"] == "hgap" and cfg["model"]["name"] == "gru" and cfg["task"]["name"] == "arena_3v3"
    assert cfg["critic"]["hyper_rank"] == defaults["critic"]["hyper_rank"] == 32  # the CLI and the dataclass agree


# ------------------------------------------------------------------------------ bounded learning check
LEARNING_BUDGET = 128_000
"""400 iterations of 16 arenas × 20 steps."""
LEARNING_CONFIG = {
    "task": {"name": "arena_3v3", "opponent": "static"},
    "num_envs": 16, "sequence_length": 20, "burn_in": 10, "batch_size": 32, "updates_per_iteration": 4,
    "buffer_size": 2048, "learning_starts": 64, "noise_decay_steps": 64_000,
    "model": {"name": "hgap", "embed_dim": 32, "hidden_dim": 32},
    "critic": {"name": "hgap", "embed_dim": 32, "hidden_dim": 64, "hyper_rank": None},  # measured with the full H_tran
    "seed": 0, "total_steps": LEARNING_BUDGET, "torch_threads": 1, "env_threads": 1, "progress": False,
    "tensorboard": False, "checkpoint_every": 50, "eval": {"every": 32_000, "episodes": 100, "num_envs": 50, "stop_at": None},
}
LEARNING_TARGET = 0.8


@pytest.mark.slow
def test_hgap_maddpg_learns_arena_3v3_vs_static(tmp_path: Path) -> None:
    """HGAP-MADDPG against the static opponent (spawned just beyond weapon range): deterministic win rate on
    100 fixed-seed episodes after ``LEARNING_BUDGET`` env steps (measured: 0% at 0/32k/64k, 100% at 96k/128k)."""
    out = train(MADDPG, {**LEARNING_CONFIG, "run_dir": str(tmp_path / "run")})
    with (Path(out["run_dir"]) / "metrics.csv").open() as f:
        rows = list(csv.DictReader(f))
    curve = [(int(r["env_steps"]), float(r["eval/win_rate"]), float(r["eval/return"]), float(r["wall_time"]))
             for r in rows if r["eval/win_rate"] != ""]
    print("\nenv steps | deterministic eval win rate | eval return | wall s")
    for steps, win, ret, wall in curve:
        print(f"{steps:>9} | {win:6.2f} | {ret:6.2f} | {wall:6.0f}")
    assert curve[0][1] <= 0.1, f"the initial policy should (almost) never win: {curve}"
    assert out["eval"]["win_rate"] >= LEARNING_TARGET, f"final deterministic win rate {out['eval']['win_rate']:.2f}"


SHORT_SPREAD_CONFIG = {
    **LEARNING_CONFIG, "total_steps": 32_000, "gamma": 0.95, "noise_correlation": 0.9, "reward_scale": 0.02,
    "updates_per_iteration": 8, "noise_decay_steps": 16_000,
    "task": {"name": "spread_3", "learner_units": ["trooper"], "episode_limit": 50},
    "eval": {"every": 8_000, "episodes": 50, "num_envs": 50},
}
"""One robot, one landmark, 50-step episodes: the smallest spread, where MADDPG's curve flattens by ~20k steps."""
SHORT_SPREAD_MARGIN = 25.0
"""Deterministic evaluation return the last evaluation must gain over the initial policy's (about -80)."""


@pytest.mark.learning
def test_hgap_maddpg_improves_on_a_one_robot_spread_within_a_short_budget(tmp_path: Path) -> None:
    """One seed, 32k env steps of the one-robot spread: the last evaluation's return (50 fixed-seed episodes)
    beats the initial policy's, on the same episodes, by ``SHORT_SPREAD_MARGIN``."""
    out = train(MADDPG, {**SHORT_SPREAD_CONFIG, "run_dir": str(tmp_path / "run")})
    with (Path(out["run_dir"]) / "metrics.csv").open() as f:
        curve = [(int(r["env_steps"]), float(r["eval/return"]), float(r["eval/coverage"]))
                 for r in csv.DictReader(f) if r["eval/return"] != ""]
    print("\nenv steps | deterministic eval return | coverage")
    for steps, ret, cov in curve:
        print(f"{steps:>9} | {ret:6.2f} | {cov:.3f}")
    assert curve[0][0] == 0 and curve[-1][0] == SHORT_SPREAD_CONFIG["total_steps"], curve
    gain = curve[-1][1] - curve[0][1]
    assert gain >= SHORT_SPREAD_MARGIN, f"the return gained {gain:.1f} < {SHORT_SPREAD_MARGIN}: {curve}"


SPREAD_CONFIG = {
    **LEARNING_CONFIG, "total_steps": 64_000, "gamma": 0.95, "noise_correlation": 0.9, "reward_scale": 0.02,
    "task": {"name": "spread_3", "episode_limit": 100},
    "eval": {"every": 32_000, "episodes": 50, "num_envs": 50},
}
SPREAD_MARGIN = 25.0
"""Return the learned policy must gain over random wheel commands on the same 50 evaluation episodes (~9% of the
random policy's return, about -280; each mean's 95% t half-width is ~20-35)."""
SPREAD_SEEDS = (0, 1, 2)


@pytest.mark.slow
def test_hgap_maddpg_beats_random_commands_on_spread_3(tmp_path: Path) -> None:
    """HGAP-MADDPG on spread_3 (64k env steps, seeds 0-2): the median seed's deterministic evaluation return beats
    the random policy's, measured on the same episodes, by ``SPREAD_MARGIN``.

    Measured on a CPU without AVX-512 (0 / 32k / 64k env steps; random): seed 0 -287 / -323 / -269 (-293), seed 1
    -274 / -226 / -174 (-273), seed 2 -272 / -296 / -174 (-279), gains 24 / 99 / 105; seed 0 went -287 / -307 /
    -211 on a CPU with AVX-512. The greedy built-in controller scores about -50. Less correlated exploration noise
    (0.9, not the 0.99 the arena needs) and spread's progress term are what it needs: without either it stayed at
    the random level (README, "Using the env")."""
    from hgap_mj.env import VecEnv, load_task

    episodes = SPREAD_CONFIG["eval"]["episodes"]
    gains = {}
    for seed in SPREAD_SEEDS:
        out = train(MADDPG, {**SPREAD_CONFIG, "seed": seed, "run_dir": str(tmp_path / f"seed{seed}")})
        with (Path(out["run_dir"]) / "metrics.csv").open() as f:
            curve = [(int(r["env_steps"]), float(r["eval/return"]), float(r["eval/coverage"]))
                     for r in csv.DictReader(f) if r["eval/return"] != ""]
        env = VecEnv(load_task(**SPREAD_CONFIG["task"]), episodes, 1)
        env.reset(seed=seed + 1_000_000)  # the evaluation's episodes (EvalConfig.seed is None)
        random_return = sum(env.step(*env.team_actions(0, "random"))[1][:, 0]
                            for _ in range(env.task.episode_limit)).mean()
        print(f"\nseed {seed}: random commands {random_return:.2f}\nenv steps | deterministic eval return | coverage")
        for steps, ret, cov in curve:
            print(f"{steps:>9} | {ret:6.2f} | {cov:.3f}")
        assert curve[-1][0] == SPREAD_CONFIG["total_steps"], curve
        gains[seed] = curve[-1][1] - float(random_return)
    median = sorted(gains.values())[len(gains) // 2]
    assert median >= SPREAD_MARGIN, f"median gain over random commands {median:.1f} < {SPREAD_MARGIN} over seeds: {gains}"
