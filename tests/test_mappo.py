"""MAPPO maths and its run machinery: GAE, value normalisation, chunk layout, active masks, evaluation, checkpoints,
resume.

Fast: tiny arenas, few steps. The bounded learning check is in test_mappo_learning.py (slow).
"""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import numpy as np
import pytest
import torch
from nets_helpers import CounterActor
from run_helpers import interrupt_at, metric_rows
from torch import nn

import hgap_mj
from hgap_mj.algos import config as algo_config
from hgap_mj.algos import runs
from hgap_mj.algos import experiment, mappo
from hgap_mj.algos.acting import RolloutStats, Runner
from hgap_mj.algos.buffers import Rollout, Sequences, chunk_view, compute_gae, minibatch_units
from hgap_mj.algos.collector import collect
from hgap_mj.algos.checkpoint import (
    CheckpointError,
    check_compatible,
    load_checkpoint,
    policy_from_checkpoint,
    save_checkpoint,
)
from hgap_mj.algos.evaluation import EvalResult, evaluate_policy, t_interval, t_quantile_975, wilson_interval
from hgap_mj.algos.experiment import train
from hgap_mj.algos.mappo import MAPPO, MAPPOConfig, ppo_update
from hgap_mj.algos.value_targets import compute_targets
from hgap_mj.algos.optimisers import Optimisers
from hgap_mj.nets.base import NO_CAP, unroll_steps
from hgap_mj.algos.normalizers import ValueNorm, masked_mean, normalize_advantages



# ----------------------------------------------------------------------------------------- GAE
def _gae(rewards, values, next_values, dones, gamma=0.9, lam=0.8):
    t = lambda x: torch.tensor(x, dtype=torch.float64)  # noqa: E731
    return compute_gae(t(rewards), t(values), t(next_values), torch.tensor(dones), gamma, lam)


def test_gae_matches_hand_computation_without_episode_end() -> None:
    # δ = [1 + .9·1 − .5, 2 + .9·1.5 − 1, 3 + .9·2 − 1.5] = [1.4, 2.35, 3.3]; γλ = .72
    adv, ret = _gae([1, 2, 3], [0.5, 1.0, 1.5], [1.0, 1.5, 2.0], [False, False, False])
    expected = [1.4 + 0.72 * (2.35 + 0.72 * 3.3), 2.35 + 0.72 * 3.3, 3.3]
    assert adv.tolist() == pytest.approx(expected)
    assert ret.tolist() == pytest.approx([a + v for a, v in zip(expected, [0.5, 1.0, 1.5])])


def test_gae_termination_cuts_trace_and_does_not_bootstrap() -> None:
    # terminated at t=1: next value 0, and t=2 belongs to a new episode
    adv, _ = _gae([1, 2, 3], [0.5, 1.0, 1.5], [1.0, 0.0, 2.0], [False, True, False])
    assert adv.tolist() == pytest.approx([1.4 + 0.72 * 1.0, 2.0 - 1.0, 3.3])


def test_gae_truncation_bootstraps_with_final_value() -> None:
    # truncated at t=1 with V(final state) = 5: δ1 = 2 + .9·5 − 1 = 5.5
    adv, _ = _gae([1, 2, 3], [0.5, 1.0, 1.5], [1.0, 5.0, 2.0], [False, True, False])
    assert adv.tolist() == pytest.approx([1.4 + 0.72 * 5.5, 5.5, 3.3])


def test_gae_with_unit_gamma_lambda_is_monte_carlo_return() -> None:
    adv, ret = _gae([1, 1, 1, 1], [0, 0, 0, 0], [0, 0, 0, 0], [False, False, False, True], gamma=1.0, lam=1.0)
    assert ret.tolist() == [4, 3, 2, 1]


class _OwnCritic(nn.Module):
    """V(state) = own[:, 0] (a stub critic for bootstrapping tests)."""

    def forward(self, own, entities, entity_mask):
        return own[:, 0]


def test_compute_targets_bootstraps_truncation_and_zeroes_termination() -> None:
    T, B, N = 2, 3, 1
    buf = Rollout.allocate(T, B, N, 1, 1, 1, 1)
    buf.state_own[..., 0] = torch.tensor([[1.0, 1.0, 1.0], [2.0, 2.0, 2.0], [3.0, 3.0, 3.0]]).unsqueeze(-1)
    buf.active[:] = True
    buf.reward[:] = 0.0
    # arena 0 runs on; arena 1 is truncated at t=1 (final state value 7); arena 2 terminates at t=1
    buf.done[1, 1] = buf.done[1, 2] = True
    buf.terminated[1, 2] = True
    finals = RolloutStats(finals=[(1, np.array([1]), torch.full((1, N, 1), 7.0), torch.zeros(1, N, 1, 1))])
    compute_targets(buf, finals, _OwnCritic(), None, gamma=0.5, gae_lambda=1.0, norm_advantages=False)
    # returns at t=1: 0.5·V(s_2)=1.5 (runs on), 0.5·7=3.5 (truncated), 0 (terminated)
    assert buf.returns[1, :, 0].tolist() == pytest.approx([1.5, 3.5, 0.0])
    assert buf.returns[0, :, 0].tolist() == pytest.approx([0.75, 1.75, 0.0])


def test_faulted_step_is_cut_out_of_gae() -> None:
    """Arena 1 faults at t=2 with a non-finite state after it: t=1 bootstraps with V(s_2), nothing is NaN."""
    T, B, N = 3, 2, 1
    buf = Rollout.allocate(T, B, N, 1, 1, 1, 1)
    buf.state_own[..., 0] = torch.tensor([[1.0, 1.0], [2.0, 2.0], [3.0, 3.0], [4.0, float("nan")]]).unsqueeze(-1)
    buf.active[:] = True
    buf.reward[:] = 1.0
    buf.reward[2, 1] = 0.0
    buf.done[2, 1] = True
    buf.active[2, 1] = False
    compute_targets(buf, RolloutStats(faults=[(2, np.array([1]))]), _OwnCritic(), None, gamma=0.5, gae_lambda=1.0,
                    norm_advantages=True)
    assert torch.isfinite(buf.advantages).all() and torch.isfinite(buf.returns).all()
    # arena 0: R_2 = 1 + 0.5·4 = 3, R_1 = 1 + 0.5·3 = 2.5, R_0 = 2.25; arena 1: R_1 = 1 + 0.5·V(s_2) = 2.5, R_0 = 2.25
    assert buf.returns[:, 0, 0].tolist() == pytest.approx([2.25, 2.5, 3.0])
    assert buf.returns[:2, 1, 0].tolist() == pytest.approx([2.25, 2.5])
    assert buf.advantages[2, 1, 0].item() == 0.0  # inactive: no advantage


# ------------------------------------------------------------------------------ normalisers
def test_value_norm_matches_hand_computation() -> None:
    vn = ValueNorm(beta=0.5)
    vn.update(torch.tensor([1.0, 2.0, 3.0, 4.0]))
    assert float(vn.mean) == pytest.approx(2.5) and float(vn.var) == pytest.approx(1.25)
    vn.update(torch.tensor([10.0]))
    # EMA weights .25 (first batch) and .5 (second), debiased by .75
    mean = (0.25 * 2.5 + 0.5 * 10) / 0.75
    mean_sq = (0.25 * 7.5 + 0.5 * 100) / 0.75
    assert float(vn.mean) == pytest.approx(mean) and float(vn.var) == pytest.approx(mean_sq - mean**2)
    x = torch.tensor([-3.0, 0.0, 12.0])
    assert vn.normalize(x).tolist() == pytest.approx(((x.double() - mean) / math.sqrt(mean_sq - mean**2)).tolist())
    assert vn.denormalize(vn.normalize(x)).tolist() == pytest.approx(x.tolist(), abs=1e-5)


def test_value_norm_mask_floor_and_state_roundtrip() -> None:
    vn = ValueNorm()
    vn.update(torch.tensor([5.0, 5.0, 99.0]), mask=torch.tensor([True, True, False]))
    assert float(vn.mean) == pytest.approx(5.0)
    assert float(vn.var) == pytest.approx(1e-2)  # constant targets: the variance floor
    other = ValueNorm()
    other.load_state_dict(vn.state_dict())
    assert float(other.mean) == float(vn.mean) and float(other.var) == float(vn.var)


def test_advantage_normalisation_excludes_dead_agents() -> None:
    mask = torch.tensor([True, True, True, False])
    a = normalize_advantages(torch.tensor([1.0, 2.0, 3.0, 100.0]), mask, eps=0.0)
    b = normalize_advantages(torch.tensor([1.0, 2.0, 3.0, -7.0]), mask, eps=0.0)
    z = 1.0 / math.sqrt(2.0 / 3.0)
    assert a.tolist() == pytest.approx([-z, 0.0, z, 0.0])
    assert torch.equal(a, b)
    assert masked_mean(torch.tensor([1.0, 3.0, 1000.0]), torch.tensor([True, True, False])).item() == 2.0
    assert masked_mean(torch.tensor([5.0, 1000.0]), torch.tensor([True, False])).item() == 5.0  # one alive agent
    assert masked_mean(torch.tensor([5.0, 1000.0]), torch.tensor([False, False])).item() == 0.0  # none


def test_confidence_intervals() -> None:
    lo, hi = wilson_interval(0, 10)
    assert lo == 0.0 and hi == pytest.approx(0.27753, abs=1e-4)
    lo, hi = wilson_interval(5, 10)
    assert (lo, hi) == pytest.approx((0.23659, 0.76341), abs=1e-4)
    assert t_quantile_975(1) == pytest.approx(12.706, abs=1e-3)
    assert t_quantile_975(9) == pytest.approx(2.2622, abs=1e-3)
    assert t_quantile_975(99) == pytest.approx(1.9842, abs=1e-3)
    lo, hi = t_interval(np.array([1.0, 2.0, 3.0, 4.0]))
    half = 3.18245 * np.std([1, 2, 3, 4], ddof=1) / 2
    assert (lo, hi) == pytest.approx((2.5 - half, 2.5 + half), abs=1e-4)
    r = EvalResult.from_episodes(np.array([1, 0, 1, 1]), np.array([20.0, 3.0, 20.0, 19.0]), np.array([90, 300, 80, 85]))
    assert r.win_rate == 0.75 and r.episodes == 4 and "Wilson" in r.summary()


# --------------------------------------------------------------------------- chunk layout
def test_chunk_view_keeps_sequences_of_one_arena_contiguous() -> None:
    T, B, L = 6, 2, 3
    x = torch.arange(T * B).view(T, B)  # x[t, b] = t·B + b
    units = chunk_view(x, L)
    assert units.shape == (4, 3)
    # unit k·B + b holds steps kL..kL+L-1 of arena b
    assert units.tolist() == [[0, 2, 4], [1, 3, 5], [6, 8, 10], [7, 9, 11]]
    with pytest.raises(ValueError, match="multiple of chunk_length"):
        chunk_view(torch.zeros(7, 2), 3)
    parts = list(minibatch_units(10, 3, np.random.default_rng(0)))
    assert sorted(np.concatenate(parts).tolist()) == list(range(10)) and len(parts) == 3


def _runner(env, actor, seed: int = 0) -> Runner:
    B, N = env.num_envs, env.num_agents
    return Runner(env, env.reset(seed=seed)[0], actor.initial_state(B * N), np.ones(B, dtype=bool),
                        torch.Generator().manual_seed(seed))


def test_rollouts_and_evaluations_act_on_one_torch_thread(monkeypatch) -> None:
    """MAPPO's and MADDPG's rollouts and the evaluations act on one torch thread (``acting_threads``: idle OpenMP
    workers would spin against the env's physics threads), and the thread count the updates use comes back."""
    from hgap_mj.algos import acting, evaluation, maddpg

    seen: list[int] = []

    def counting_act(*args, **kwargs):
        seen.append(torch.get_num_threads())
        return acting.act(*args, **kwargs)

    for module in (mappo, maddpg, evaluation):
        monkeypatch.setattr(module, "act", counting_act)
    B, T = 2, 4
    env = hgap_mj.make_vec_env("arena_3v3", B, nthread=1, opponent="static", episode_limit=5)
    N = env.num_agents
    actor = CounterActor(env.num_entities)
    buf = Rollout.allocate(T, B, N, env.num_entities, env.own_dim, env.entity_dim, actor.hidden_dim)
    seqs = Sequences.allocate(B, T, N, env.num_entities, env.own_dim, env.entity_dim, actor.hidden_dim)
    threads = torch.get_num_threads()
    torch.set_num_threads(2)
    try:
        mappo.collect_rollout(_runner(env, actor), actor, buf)
        collect(_runner(env, actor), maddpg.NoisyMoves(actor, N, 0.1, torch.zeros(B * N, 2), 0.0), seqs, range(T))
        evaluate_policy(actor, env, episodes=2, seed=0)
        assert torch.get_num_threads() == 2
    finally:
        torch.set_num_threads(threads)
    assert len(seen) >= 2 * T and set(seen) == {1}


def test_rollout_and_chunked_unroll_reset_hidden_at_episode_starts() -> None:
    limit, T, L = 7, 20, 5
    env = hgap_mj.make_vec_env("arena_3v3", 2, nthread=1, opponent="static", episode_limit=limit)
    actor = CounterActor(env.num_entities)
    buf = Rollout.allocate(T, 2, env.num_agents, env.num_entities, env.own_dim, env.entity_dim, actor.hidden_dim)
    runner = _runner(env, actor)
    mappo.collect_rollout(runner, actor, buf)
    steps_since_start = torch.tensor([t % limit for t in range(T)], dtype=torch.float32)
    assert torch.equal(buf.hidden[..., 0], steps_since_start.view(T, 1, 1).expand(T, 2, env.num_agents))
    assert buf.starts[:, 0].nonzero().flatten().tolist() == [0, 7, 14]
    assert buf.done[:, 0].nonzero().flatten().tolist() == [6, 13]
    # the chunked training unroll, started from the recorded hidden states, sees exactly the rollout's states
    ch = buf.chunks(L)
    mean, _, _ = unroll_steps(actor, ch["own"], ch["entities"], ch["entity_mask"], ch["starts"], ch["hidden"][:, 0])
    assert torch.equal(mean, ch["hidden"])
    # the next rollout continues the running episodes and hidden states (no reset between iterations)
    mappo.collect_rollout(runner, actor, buf)
    steps_since_start = torch.tensor([t % limit for t in range(T, 2 * T)], dtype=torch.float32)
    assert torch.equal(buf.hidden[..., 0], steps_since_start.view(T, 1, 1).expand(T, 2, env.num_agents))
    assert buf.starts[:, 0].nonzero().flatten().tolist() == [1, 8, 15]


def test_fault_in_one_arena_leaves_other_arenas_advantages_unchanged() -> None:
    """A NaN injected into arena 1 makes its last rollout step fault: arenas 0 and 2 get exactly the advantages of a
    run without the fault, and no advantage, return or normaliser is poisoned. (The fault is injected at the last
    step because the faulted arena's reset draws spawns from the env's shared RNG, which would change the
    opponents' later aim noise in every arena.)"""
    T = 10
    _, _, actor, critic = _tiny_setup()
    env = hgap_mj.make_vec_env("arena_3v3", 3, nthread=1)
    results = []
    for inject in (False, True):
        torch.manual_seed(0)
        buf = Rollout.allocate(T, 3, env.num_agents, env.num_entities, env.own_dim, env.entity_dim, actor.hidden_dim)

        def on_step(t: int) -> None:
            if inject and t == T - 2:
                env.world.batch.bind("qvel")[1, 0] = np.nan

        stats = mappo.collect_rollout(_runner(env, actor), actor, buf, on_step=on_step)
        assert stats.physics_faults == int(inject)
        compute_targets(buf, stats, critic, None, gamma=0.99, gae_lambda=0.95, norm_advantages=False)
        results.append(buf.advantages.clone())
        value_norm = ValueNorm()
        compute_targets(buf, stats, critic, value_norm, gamma=0.99, gae_lambda=0.95)
        assert torch.isfinite(buf.advantages).all() and torch.isfinite(buf.returns).all()
        assert torch.isfinite(value_norm.mean) and torch.isfinite(value_norm.std)
        if inject:
            assert not buf.active[T - 1, 1].any() and (buf.advantages[T - 1, 1] == 0).all()
    clean, faulted = results
    assert torch.equal(clean[:, [0, 2]], faulted[:, [0, 2]])
    assert not torch.equal(clean[:, 1], faulted[:, 1])


# ------------------------------------------------------------------------------ active masks
def _tiny_setup(seed: int = 0):
    env = hgap_mj.make_vec_env("arena_3v3", 2, nthread=1)
    cfg = MAPPOConfig(task={"name": "arena_3v3"}, model={"name": "hgap", "embed_dim": 16, "hidden_dim": 16,
                                                          "hyper_hidden_dim": 8},
                      critic={"name": "hgap", "embed_dim": 16, "hidden_dim": 16, "hyper_hidden_dim": 8},
                      chunk_length=5, epochs=2, minibatch_size=30, num_envs=2)
    torch.manual_seed(seed)
    actor, critic = mappo.build_nets(cfg, env)
    return env, cfg, actor, critic


def _random_rollout(env, actor, T: int = 10, seed: int = 0) -> Rollout:
    g = torch.Generator().manual_seed(seed)
    B, N, M = env.num_envs, env.num_agents, env.num_entities
    buf = Rollout.allocate(T, B, N, M, env.own_dim, env.entity_dim, actor.hidden_dim)
    buf.own.normal_(generator=g)
    buf.entities.normal_(generator=g)
    buf.entity_mask.copy_(torch.rand(buf.entity_mask.shape, generator=g) < 0.7)
    buf.engage_mask[..., 0] = True
    buf.engage_mask[..., 1:] = buf.entity_mask
    buf.state_own.normal_(generator=g)
    buf.state_entities.normal_(generator=g)
    # an agent that dies stays dead until its episode ends (one episode here): active before a random death step
    death = torch.randint(1, T + 4, (B, N), generator=g)
    buf.active.copy_(torch.arange(T).view(T, 1, 1) < death)
    buf.starts[0] = True
    buf.move.uniform_(-0.99, 0.99, generator=g)  # wheel commands
    buf.logp.normal_(generator=g)
    buf.advantages.normal_(generator=g)
    buf.returns.normal_(generator=g)
    buf.values.normal_(generator=g)
    return buf


def test_non_finite_update_is_skipped_counted_and_leaves_weights_unchanged() -> None:
    env, cfg, actor, critic = _tiny_setup()
    buf = _random_rollout(env, actor)
    buf.advantages[0, 0, 0] = float("nan")  # every minibatch holding this unit gets a NaN loss
    opt = Optimisers(torch.optim.Adam(actor.parameters()), torch.optim.Adam(critic.parameters()))
    before = {k: v.clone() for k, v in actor.state_dict().items()}
    out = ppo_update(actor, critic, opt, None, buf, dataclasses.replace(cfg, minibatch_size=10_000),
                     np.random.default_rng(0))
    assert out["stats/updates"] == 0 and out["stats/skipped_updates"] == cfg.epochs
    for k, v in actor.state_dict().items():
        assert torch.equal(v, before[k]), k


def test_diverged_run_stops_and_keeps_a_finite_last_checkpoint(tmp_path: Path) -> None:
    """lr_actor=1e4: updates go non-finite and are skipped; the run stops with a clear message or finishes, and
    every checkpoint it wrote holds finite weights only."""
    run = tmp_path / "div"
    try:
        train(MAPPO, tiny_config(run, lr_actor=1e4, lr_critic=1e4, total_steps=400))
    except experiment.DivergedError as err:
        assert "diverged" in str(err) or "non-finite" in str(err)
    for name in ("last.pt", "best.pt"):
        ckpt = load_checkpoint(run / "checkpoints" / name)
        for part in ("actor", "critic_state"):
            assert all(torch.isfinite(v).all() for v in ckpt[part].values() if v.is_floating_point()), (name, part)


def test_active_masks_zero_out_dead_agents_loss() -> None:
    env, cfg, actor, critic = _tiny_setup()
    buf = _random_rollout(env, actor)
    dead = ~buf.active
    other = Rollout(**{k: v.clone() for k, v in vars(buf).items()})
    # garbage in every per-agent training input of dead agents
    for name in ("advantages", "returns", "logp", "values"):
        getattr(other, name)[dead] = 1e3
    other.move[dead] = -50.0
    other.own[dead] = 123.0
    other.state_own[:-1][dead] = -77.0
    results = []
    for b in (buf, other):
        a, c = mappo.build_nets(cfg, env)
        a.load_state_dict(actor.state_dict())
        c.load_state_dict(critic.state_dict())
        opt = Optimisers(torch.optim.Adam(a.parameters(), lr=1e-3), torch.optim.Adam(c.parameters(), lr=1e-3))
        vn = ValueNorm()
        vn.update(b.returns, b.active)
        stats = ppo_update(a, c, opt, vn, b, cfg, np.random.default_rng(0))
        results.append((a.state_dict(), c.state_dict(), stats))
    for key in results[0][0]:
        assert torch.allclose(results[0][0][key], results[1][0][key], atol=1e-6), key
    for key in results[0][1]:
        assert torch.allclose(results[0][1][key], results[1][1][key], atol=1e-6), key
    assert results[0][2]["loss/policy"] == pytest.approx(results[1][2]["loss/policy"], abs=1e-6)
    # and the update did something
    assert any(not torch.equal(results[0][0][k], actor.state_dict()[k]) for k in results[0][0])


def test_all_dead_gives_zero_loss_gradients() -> None:
    env, cfg, actor, critic = _tiny_setup()
    buf = _random_rollout(env, actor)
    buf.active[:] = False
    before = {k: v.clone() for k, v in actor.state_dict().items()}
    opt = Optimisers(torch.optim.SGD(actor.parameters(), lr=1.0), torch.optim.SGD(critic.parameters(), lr=1.0))
    stats = ppo_update(actor, critic, opt, ValueNorm(), buf, cfg, np.random.default_rng(0))
    assert stats["loss/policy"] == 0.0 and stats["loss/value"] == 0.0
    assert all(torch.equal(before[k], v) for k, v in actor.state_dict().items())


# ------------------------------------------------------------------- runs, checkpoints, resume
def tiny_config(run_dir: Path | None, **kw) -> dict:
    cfg = {
        "task": {"name": "arena_3v3", "opponent": "static", "episode_limit": 15},  # episodes span rollouts
        "model": {"name": "hgap", "embed_dim": 16, "hidden_dim": 16, "hyper_hidden_dim": 8},
        "critic": {"name": "hgap", "embed_dim": 16, "hidden_dim": 16, "hyper_hidden_dim": 8},
        "num_envs": 2, "rollout_length": 10, "chunk_length": 5, "epochs": 2, "minibatch_size": 30,
        "total_steps": 80, "env_threads": 1, "checkpoint_every": 1, "progress": False, "tensorboard": False,
        "eval": {"every": 40, "episodes": 2, "num_envs": 2}, "run_dir": None if run_dir is None else str(run_dir),
    }
    cfg.update(kw)
    return cfg


def test_run_dir_checkpoint_roundtrip_and_exact_resume(tmp_path: Path) -> None:
    full = train(MAPPO, tiny_config(tmp_path / "full", tensorboard=True))
    run = Path(full["run_dir"])
    for name in ("config.yaml", "metrics.csv", "curves.png", "checkpoints/last.pt", "checkpoints/best.pt"):
        assert (run / name).is_file(), name
    assert list(run.glob("events.out.tfevents.*"))
    ckpt = load_checkpoint(run / "checkpoints" / "last.pt")  # weights_only=True inside
    assert ckpt["model"]["name"] == "hgap" and ckpt["progress"]["iteration"] == 4
    assert ckpt["feature_names"]["entities"][0] == "rel_x" and ckpt["obs_dims"]["num_entities"] == 5
    assert ckpt["config"]["task"]["opponent"] == "static"

    # round trip: the rebuilt policy gives the trained policy's outputs
    env = hgap_mj.make_vec_env("arena_3v3", 1, nthread=1)
    obs, _ = env.reset(seed=3)
    actor = policy_from_checkpoint(ckpt, run / "checkpoints" / "last.pt", env)
    env2, cfg, _, _ = _tiny_setup()
    ref, _ = mappo.build_nets(MAPPOConfig.from_any(tiny_config(tmp_path)), env2)
    ref.load_state_dict(ckpt["actor"])
    o = {k: torch.from_numpy(v).flatten(0, 1) for k, v in obs.items()}
    h = actor.initial_state(3)
    assert torch.equal(actor(o["own"], o["entities"], o["entity_mask"], h).engage_logits,
                       ref(o["own"], o["entities"], o["entity_mask"], h).engage_logits)

    # interrupted after iteration 2 (Ctrl-C), then resumed: identical metrics and weights
    part = tmp_path / "part"
    with pytest.raises(KeyboardInterrupt):
        train(MAPPO, tiny_config(part, tensorboard=True), callback=interrupt_at(2))
    assert load_checkpoint(part / "checkpoints" / "last.pt")["progress"]["iteration"] == 2
    train(MAPPO, tiny_config(part, resume=True, tensorboard=True))
    assert metric_rows(part) == metric_rows(run)
    resumed = load_checkpoint(part / "checkpoints" / "last.pt")
    for key, value in ckpt["actor"].items():
        assert torch.equal(value, resumed["actor"][key]), key
    for key, value in ckpt["critic_state"].items():
        assert torch.equal(value, resumed["critic_state"][key]), key

    # a resume that changes the algorithm, or torch's thread count (its reductions depend on it), is refused
    with pytest.raises(CheckpointError, match="lr_actor"):
        train(MAPPO, tiny_config(part, resume=True, lr_actor=1e-3))
    with pytest.raises(CheckpointError, match="torch_threads: 0 \\(run\\) vs 1 \\(now\\)"):
        train(MAPPO, tiny_config(part, resume=True, torch_threads=1))
    with pytest.raises(CheckpointError, match="learn_processes: 0 \\(run\\) vs 1 \\(now\\)"):
        train(MAPPO, tiny_config(part, resume=True, learn_processes=1))
    # a run from before learn_processes existed learned in one process: it resumes with learn_processes=1
    old = load_checkpoint(part / "checkpoints" / "last.pt")
    del old["config"]["learn_processes"]
    save_checkpoint(part / "checkpoints" / "last.pt", old)
    with pytest.raises(CheckpointError, match="learn_processes: not in the run's config .* pass learn_processes=1"):
        train(MAPPO, tiny_config(part, resume=True))
    assert train(MAPPO, tiny_config(part, resume=True, learn_processes=1))["iterations"] == old["progress"]["iteration"]
    # a fresh run into an existing run directory is refused
    with pytest.raises(CheckpointError, match="resume=true"):
        train(MAPPO, tiny_config(part))


def _save_initial_checkpoint(path: Path, cfg: MAPPOConfig, env) -> MAPPO:
    """Builds MAPPO for ``env`` and saves its iteration-0 checkpoint to ``path``."""
    algo = MAPPO(cfg, env)
    resolved = runs.resolved_config(cfg, hgap_mj.load_task(cfg.task["name"]), algo.actor, algo.critic)
    save_checkpoint(path, runs.make_checkpoint(resolved, env, algo, {"iteration": 0, "env_steps": 0}))
    return algo


def test_bad_checkpoints_give_clear_errors(tmp_path: Path) -> None:
    env, cfg, _, _ = _tiny_setup()
    good = tmp_path / "good.pt"
    _save_initial_checkpoint(good, cfg, env)
    assert not list(tmp_path.glob(".*tmp"))  # atomic write leaves no temp file

    truncated = tmp_path / "truncated.pt"
    truncated.write_bytes(good.read_bytes()[: good.stat().st_size // 2])
    with pytest.raises(CheckpointError, match="truncated or corrupt"):
        load_checkpoint(truncated)
    with pytest.raises(CheckpointError, match="does not exist"):
        load_checkpoint(tmp_path / "missing.pt")
    pickled = tmp_path / "pickled.pt"
    torch.save({"format": "hgap_mj.checkpoint", "evil": Path("x")}, pickled)
    with pytest.raises(CheckpointError, match="pickled Python objects"):
        load_checkpoint(pickled)
    other = tmp_path / "other.pt"
    torch.save({"weights": torch.zeros(2)}, other)
    with pytest.raises(CheckpointError, match="not an hgap_mj checkpoint"):
        load_checkpoint(other)

    ckpt = load_checkpoint(good)
    with pytest.raises(CheckpointError, match="holds a 'hgap' policy but model=gru.*pass model=hgap"):
        check_compatible(ckpt, good, env.feature_names(), env.num_entities, "arena_3v3", model_name="gru")
    lidar = hgap_mj.make_vec_env("arena_3v3", 1, nthread=1, lidar_rays=4)
    with pytest.raises(CheckpointError, match="incompatible.*'own' features.*lidar_0"):
        policy_from_checkpoint(ckpt, good, lidar)
    # training into a task whose features differ is refused before any work
    with pytest.raises(CheckpointError, match="incompatible"):
        train(MAPPO, tiny_config(tmp_path / "r", init_from=str(good),
                                task={"name": "arena_3v3", "lidar_rays": 4}))
    assert not (tmp_path / "r").exists()
    # an architecture mismatch names the key to pass
    with pytest.raises(CheckpointError, match="model.embed_dim=16"):
        train(MAPPO, tiny_config(tmp_path / "r", init_from=str(good),
                                model={"name": "hgap", "embed_dim": 32, "hidden_dim": 16, "hyper_hidden_dim": 8}))


def test_transfer_3v3_to_5v5_and_gru_refusal(tmp_path: Path) -> None:
    env3, cfg, _, _ = _tiny_setup()
    src = tmp_path / "hgap3.pt"
    actor = _save_initial_checkpoint(src, cfg, env3).actor
    env5 = hgap_mj.make_vec_env("arena_5v5", 1, nthread=1)
    algo5 = MAPPO(MAPPOConfig.from_any({**cfg.__dict__, "eval": {}}), env5)
    a5 = algo5.actor
    msg = runs.transfer_weights(src, env5, algo5)
    assert "actor loaded" in msg and "critic and value normaliser loaded" in msg
    for k, v in actor.state_dict().items():
        assert torch.equal(v, a5.state_dict()[k])
    # the transferred policy runs on 5v5
    obs, _ = env5.reset(seed=0)
    o = {k: torch.from_numpy(v).flatten(0, 1) for k, v in obs.items()}
    assert a5(o["own"], o["entities"], o["entity_mask"], a5.initial_state(5)).engage_logits.shape == (5, 10)

    gcfg = MAPPOConfig.from_any({**cfg.__dict__, "eval": {}, "model": {"name": "gru"}, "critic": {"name": "mlp"}})
    gsrc = tmp_path / "gru3.pt"
    _save_initial_checkpoint(gsrc, gcfg, env3)
    with pytest.raises(CheckpointError, match="M=5 .* M=9.*parameter count depends on M"):
        train(MAPPO, tiny_config(tmp_path / "g", init_from=str(gsrc), task={"name": "arena_5v5"},
                                model={"name": "gru"}, critic={"name": "mlp"}))
    assert not (tmp_path / "g").exists()


def test_bad_config_values_fail_before_any_work(tmp_path: Path) -> None:
    run = tmp_path / "never"
    for bad, match in (
        ({"task": {"name": "arena_3v3", "opponent": "rocks"}}, "opponent"),
        ({"task": {"name": "arena_3v3", "sight": 3}}, "unknown task key"),
        ({"task": {"name": "arena_99"}}, "unknown task"),
        ({"num_envs": "many"}, "num_envs"),
        ({"learning_rate": 1e-3}, "learning_rate"),
        ({"rollout_length": 12}, "multiple of chunk_length"),
        ({"gamma": 1.5}, "gamma"),
        ({"lr_actor": float("inf")}, "lr_actor must be a finite number"),
        ({"lr_actor": float("nan")}, "lr_actor"),
        ({"ent_coef_engage": float("inf")}, "ent_coef_engage must be a finite number"),
        ({"model": {"name": "hgap", "width": 3}}, "width"),
        ({"model": {"name": "transformer"}}, "transformer"),
    ):
        with pytest.raises(ValueError, match=match):
            train(MAPPO, tiny_config(run, **bad))
        assert not run.exists()


def test_eval_observer_sees_every_evaluation(tmp_path: Path) -> None:
    import contextlib

    calls, resets = [], []

    class Resets:
        def on_reset(self, obs, seed=None):
            resets.append(seed)

        def on_step(self, obs, reward, info, actor_out=None):
            pass

    @contextlib.contextmanager
    def observer(actor, env, env_steps, critic=None, value_norm=None, run_dir=None):
        calls.append((env_steps, env.num_envs, run_dir is not None, critic is not None))
        yield Resets()

    train(MAPPO, tiny_config(tmp_path / "w", total_steps=40, eval={"every": 20, "episodes": 2, "num_envs": 2}),
          eval_observer=observer)
    assert calls == [(0, 2, True, True), (20, 2, True, True), (40, 2, True, True)]
    assert resets == [1_000_000] * 3  # the evaluation's observer is the one evaluate_policy calls


def test_evaluate_policy_observer_sees_the_reset_and_every_step() -> None:
    """Static opponents and a 7-step limit: 2 arenas × 2 episodes each are exactly 14 steps of both arenas."""
    env = hgap_mj.make_vec_env("arena_3v3", 2, nthread=1, opponent="static", episode_limit=7)
    _, _, actor, _ = _tiny_setup()
    seen: dict[str, list] = {"reset": [], "steps": []}

    class Observer:
        def on_reset(self, obs, seed=None):
            seen["reset"].append((seed, env.robot_poses().copy()))

        def on_step(self, obs, reward, info, actor_out=None):
            seen["steps"].append((reward.copy(), info["episode_done"].copy(), info["episode_length"].copy(), actor_out))

    plain = evaluate_policy(actor, env, episodes=4, seed=9)
    watched = evaluate_policy(actor, env, episodes=4, seed=9, observer=Observer())
    assert watched == plain  # observing changes nothing
    (seed, poses), = seen["reset"]
    env.reset(seed=9)
    assert seed == 9 and np.array_equal(poses, env.robot_poses())  # called after the reset, before any step
    assert len(seen["steps"]) == 14
    assert [t for t, s in enumerate(seen["steps"]) if s[1].all()] == [6, 13]  # both episodes' last steps
    assert all(s[2][0] == 7 for s in seen["steps"] if s[1][0])
    for *_, out in seen["steps"]:  # the output that chose each step's actions, for all B·N agents
        assert out is not None and out.hidden.shape[0] == 2 * env.num_agents


# ------------------------------------------------------------------------------ data-parallel update
def _update_copy(actor, critic, bufs, cfg, helpers: int, threads: int) -> tuple[dict, dict]:
    """One ``ppo_update`` per rollout of ``bufs`` on copies of the nets, with ``helpers`` data-parallel helper
    processes (started once, as in a run: later updates refill the shared fields in place)."""
    import copy

    from hgap_mj.algos.data_parallel import GradientHelpers

    actor, critic = copy.deepcopy(actor), copy.deepcopy(critic)
    opt = Optimisers(torch.optim.Adam(actor.parameters(), lr=1e-3), torch.optim.Adam(critic.parameters(), lr=1e-3))
    pool = GradientHelpers((actor, critic), mappo.ppo_loss, (cfg,), helpers, 1) if helpers else None
    before = torch.get_num_threads()
    torch.set_num_threads(threads)
    try:
        for i, buf in enumerate(bufs):
            stats = ppo_update(actor, critic, opt, ValueNorm(), buf, cfg, np.random.default_rng(i), pool)
    finally:
        torch.set_num_threads(before)
        if pool is not None:
            pool.close()
    weights = {f"actor.{k}": v.clone() for k, v in actor.state_dict().items()}
    return weights | {f"critic.{k}": v.clone() for k, v in critic.state_dict().items()}, stats


def test_data_parallel_update_matches_one_process_and_is_deterministic() -> None:
    """Helpers computing slices of every minibatch give the one-process update up to float rounding (the
    gradient is summed in another order), the same bits on every run, and the same statistics."""
    env, cfg, actor, critic = _tiny_setup()
    bufs = [_random_rollout(env, actor, T=20, seed=s) for s in (0, 1)]  # two updates, on different rollouts
    cfg = dataclasses.replace(cfg, minibatch_size=60)  # 2 minibatches of 4 (chunk, arena) sequences per epoch
    one, one_stats = _update_copy(actor, critic, bufs, cfg, helpers=0, threads=1)
    two, two_stats = _update_copy(actor, critic, bufs, cfg, helpers=1, threads=1)
    again, again_stats = _update_copy(actor, critic, bufs, cfg, helpers=1, threads=1)
    three, _ = _update_copy(actor, critic, bufs, cfg, helpers=2, threads=1)
    assert two_stats == again_stats and all(torch.equal(two[k], again[k]) for k in two)
    start = {f"actor.{k}": v for k, v in actor.state_dict().items()} | {f"critic.{k}": v for k, v in critic.state_dict().items()}
    for net in ("actor.", "critic."):  # the update did something to both nets
        assert max(float((one[k] - start[k]).abs().max()) for k in one if k.startswith(net)) > 1e-4, net
    for other in (two, three):
        for k in one:
            torch.testing.assert_close(other[k], one[k], rtol=1e-5, atol=1e-6, msg=k)
    for k, v in one_stats.items():
        assert two_stats[k] == pytest.approx(v, rel=1e-5, abs=1e-7), k


def test_data_parallel_update_of_one_sequence_minibatches_leaves_the_helpers_idle() -> None:
    """A minibatch of fewer (chunk, arena) sequences than processes is learned by the processes it fills: with
    one sequence each, the update is the one-process update bit for bit (a helper given no rows used to fail)."""
    env, cfg, actor, critic = _tiny_setup()
    bufs = [_random_rollout(env, actor, T=20, seed=0)]
    cfg = dataclasses.replace(cfg, minibatch_size=1)  # one sequence per minibatch
    one, one_stats = _update_copy(actor, critic, bufs, cfg, helpers=0, threads=1)
    two, two_stats = _update_copy(actor, critic, bufs, cfg, helpers=1, threads=1)
    assert one_stats["stats/updates"] == cfg.epochs * 8 and two_stats == one_stats
    assert all(torch.equal(two[k], one[k]) for k in one)


def _failing_loss(modules, mb, denom):
    raise ValueError("no loss for this slice")


def test_data_parallel_helper_failure_and_death_raise_clear_errors() -> None:
    from hgap_mj.algos.data_parallel import GradientHelpers

    env, cfg, actor, critic = _tiny_setup()
    buf = _random_rollout(env, actor)
    fields = {k: v for k, v in buf.chunks(cfg.chunk_length).items() if k in mappo.LOSS_FIELDS}
    pool = GradientHelpers((actor, critic), _failing_loss, (), 1, 1)
    try:
        pool.set_data(fields)
        pool.start(0, np.arange(2), torch.tensor(1.0))
        with pytest.raises(RuntimeError, match="(?s)helper 0 failed.*no loss for this slice"):
            pool.add_gradients()
        pool.procs[0].kill()
        with pytest.raises(RuntimeError, match="helper 0 died .*learn_processes=1"):
            pool.start(0, np.arange(2), torch.tensor(1.0))
            pool.add_gradients()
    finally:
        pool.close()


def test_an_unguarded_training_script_gets_told_to_guard_its_top_level(tmp_path: Path) -> None:
    """Spawned helpers import the script that trains: without the ``__main__`` guard they fail at start-up, and
    the main process's error names the guard."""
    import subprocess
    import sys
    import textwrap

    script = tmp_path / "unguarded.py"
    script.write_text(textwrap.dedent(f"""
        from hgap_mj.algos import MAPPO
        from hgap_mj.algos.experiment import train
        train(MAPPO, {{"task": {{"name": "arena_3v3", "episode_limit": 15}}, "progress": False, "tensorboard": False,
                       "eval": {{"every": 0, "at_start": False, "episodes": 1, "num_envs": 1}}, "num_envs": 2,
                       "rollout_length": 10, "chunk_length": 5, "minibatch_size": 60, "epochs": 1, "total_steps": 20,
                       "torch_threads": 2, "learn_processes": 2, "run_dir": {str(tmp_path / "run")!r}}})
    """))
    out = subprocess.run([sys.executable, str(script)], capture_output=True, text=True, timeout=300)
    assert out.returncode != 0
    assert 'helper 0 died (exit code 1)' in out.stderr and 'if __name__ == "__main__":' in out.stderr


def test_learn_processes_is_checked(monkeypatch: pytest.MonkeyPatch) -> None:
    with pytest.raises(ValueError, match="learn_processes must be >= 0"):
        MAPPOConfig.from_any({"learn_processes": -1})
    monkeypatch.setattr(algo_config, "device_problem", lambda name: None)  # as on a machine with a GPU
    with pytest.raises(ValueError, match="learn_processes=2 splits minibatches between CPU processes"):
        MAPPOConfig(learn_processes=2, device="cuda").validate()


def test_the_move_std_cap_bounds_the_sampled_std_and_falls_log_linearly_to_its_end() -> None:
    """Each iteration caps the actor's move std at the schedule's value before its rollout, and the update's
    distribution is the capped one (its reported std is at most the cap); without the cap the policy's std
    (init e^0 = 1) is above it."""
    env = hgap_mj.make_vec_env("arena_3v3", 2, nthread=1)
    model = {"name": "gru", "hidden_dim": 16, "init_log_std": 0.0}
    caps = []
    for cap in (None, 0.5):
        cfg = MAPPOConfig(task={"name": "arena_3v3"}, model=model, critic={"name": "mlp"}, num_envs=2,
                          rollout_length=10, chunk_length=5, epochs=1, minibatch_size=40, learn_processes=1,
                          move_std_cap=cap, move_std_cap_end=0.05)
        torch.manual_seed(0)
        algo = MAPPO(cfg, env)
        stds = [algo.iteration(i, 3, lambda _n: None)["stats/move_std"] for i in (1, 2, 3)]
        caps.append((stds, float(algo.actor.ego.max_move_log_std)))
    (free, no_cap), (capped, last) = caps
    assert min(free) > 0.9 and no_cap == NO_CAP
    expected = [0.5 * (0.1 ** (k / 3)) for k in range(3)]  # 0.5 → 0.05 log-linearly; iteration k starts at k/3
    assert all(s <= e * (1 + 1e-6) for s, e in zip(capped, expected)) and capped[0] == pytest.approx(0.5, rel=1e-5)
    assert last == pytest.approx(math.log(expected[-1]))


def test_weights_saved_before_the_move_std_cap_existed_load_uncapped() -> None:
    _, _, actor, _ = _tiny_setup()
    actor.cap_move_std(0.2)
    state = {k: v for k, v in actor.state_dict().items() if not k.endswith("max_move_log_std")}
    actor.load_state_dict(state)  # strict: the missing bound is filled in, no other key may be missing
    assert float(actor.ego.max_move_log_std) == NO_CAP
    with pytest.raises(RuntimeError, match="Missing key"):
        actor.load_state_dict({k: v for k, v in state.items() if not k.endswith("move_mean.bias")})


def test_move_std_cap_values_are_checked() -> None:
    for bad, match in (({"move_std_cap_end": 0.0}, "move_std_cap_end must be > 0"),
                       ({"move_std_cap": 0.05, "move_std_cap_end": 0.1}, "move_std_cap must be null or >=")):
        with pytest.raises(ValueError, match=match):
            MAPPOConfig(**bad).validate()
