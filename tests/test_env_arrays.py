"""The env's sensing and engagement maths on torch tensors (CPU here, and the GPU when there is one) gives what it
gives on numpy arrays: the same booleans, and rows equal to float rounding (torch's libm is not numpy's)."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from hypothesis import given, settings
from hypothesis import strategies as st

from env_helpers import use_torch_readouts

from hgap_mj.env.engagement import UnitStats, engage_mask, resolve
from hgap_mj.env.opponents import DIFFICULTIES, TeamView, random_policy, scripted, static_policy
from hgap_mj.env.sensing import entity_rows, pair_geometry, point_rows, point_visibility, visibility

DEVICES = ["cpu", *(["cuda"] if torch.cuda.is_available() else [])]
N, E = 3, 4
R = N + E
TEAM = np.array([0] * N + [1] * E)
SLOTS = np.array([[j for j in range(R) if j != i and TEAM[j] == TEAM[i]] + [j for j in range(R) if TEAM[j] != TEAM[i]]
                  for i in range(R)])


def scene(seed: int, B: int = 5) -> dict[str, np.ndarray]:
    """Random robots in a 6 m arena: poses, velocities, health, who is alive, unit stats, line of sight."""
    rng = np.random.default_rng(seed)
    max_health = rng.uniform(50, 150, (B, R))
    return {
        "poses": np.concatenate([rng.uniform(-3, 3, (B, R, 2)), rng.uniform(-np.pi, np.pi, (B, R, 1))], axis=-1),
        "vel": rng.normal(0, 0.5, (B, R, 3)), "alive": rng.random((B, R)) < 0.8,
        "health": max_health * rng.uniform(0.2, 1.0, (B, R)), "cooldown": np.maximum(rng.normal(0, 0.3, (B, R)), 0),
        "clear": (lambda c: c & np.swapaxes(c, 1, 2))(rng.random((B, R, R)) < 0.85),
        "points": rng.uniform(-3, 3, (B, 4, 2)), "units": rng.integers(0, 3, (B, R)),
        "stats": [max_health, rng.uniform(1, 3, (B, R)), rng.uniform(5, 20, (B, R)), rng.uniform(0.2, 1, (B, R)),
                  rng.uniform(0.3, 2, (B, R)), rng.uniform(2, 5, (B, R)), rng.uniform(1, 4, (B, R)),
                  rng.random((B, R)) < 0.3],
        "noise": rng.random((B, R, R - 1)),  # picks an allowed target per robot
        "forbidden": rng.integers(0, R, (B, R)),
        "rally": rng.uniform(-3, 3, (B, 2)),
    }


def to_torch(tree, dev: str):
    if isinstance(tree, dict):
        return {k: to_torch(v, dev) for k, v in tree.items()}
    if isinstance(tree, list):
        return [to_torch(v, dev) for v in tree]
    return torch.as_tensor(tree, device=dev)


def maths(s: dict) -> dict:
    """Every sensing, engagement and built-in controller function on one scene, in the scene's own array type
    (the controllers' random draws from one numpy Generator, seeded alike for both)."""
    stats = UnitStats(*s["stats"])
    pairs = pair_geometry(s["poses"])
    seen = visibility(pairs, s["alive"], stats.sight, stats.fov, s["clear"])
    mask = engage_mask(pairs, s["alive"], s["health"], s["cooldown"], seen, s["clear"], stats, TEAM, SLOTS)
    allowed = mask[..., 1:]
    engage = (allowed * s["noise"]).argmax(axis=-1) + 1
    engage = engage * allowed.any(axis=-1) + s["forbidden"] * ~allowed.any(axis=-1)  # some forbidden picks too
    health, fired, invalid = resolve(engage, mask, s["health"], stats, SLOTS)
    sight = stats.sight[:, :N]
    clear_pts = s["clear"][:, :N, :4]
    return {
        "dist": pairs.dist, "bearing": pairs.bearing, "seen": seen, "mask": mask, "health": health, "fired": fired,
        "invalid": invalid,
        "rows": entity_rows(s["poses"], s["vel"], s["health"] / stats.max_health, s["cooldown"], TEAM, s["units"],
                            s["alive"], stats.sight, np.arange(N), SLOTS[:N]),
        "point_seen": point_visibility(s["poses"][:, :N], s["alive"][:, :N], sight, stats.fov[:, :N], s["points"],
                                       clear_pts),
        "point_rows": point_rows(s["poses"][:, :N], s["vel"][:, :N], s["points"], sight),
        **controllers(s, stats, seen, mask),
    }


def controllers(s: dict, stats: UnitStats, seen, mask) -> dict:
    """The opponents' (team 1) actions under each built-in controller and difficulty."""
    members = np.arange(N, R)
    view = TeamView(members=members, poses=s["poses"], alive=s["alive"], health_frac=s["health"] / stats.max_health,
                    known=seen[:, N:], mask=mask[:, N:], slots=SLOTS[N:], enemy=TEAM != 1, heals=stats.heals[:, N:],
                    weapon_range=stats.weapon_range[:, N:], rally=s["rally"])
    out = {}
    for name, difficulty in DIFFICULTIES.items():
        out[f"scripted_{name}_move"], out[f"scripted_{name}_engage"] = scripted(view, difficulty,
                                                                                np.random.default_rng(7))
    out["random_move"], out["random_engage"] = random_policy(view, np.random.default_rng(7))
    out["static_move"], out["static_engage"] = static_policy(view, np.random.default_rng(7))
    return out


@pytest.mark.parametrize("dev", DEVICES)
@settings(max_examples=25, deadline=None)
@given(seed=st.integers(0, 2**32 - 1))
def test_sensing_and_engagement_on_torch_equal_numpy(dev, seed):
    s = scene(seed)
    ref = maths(s)
    out = maths(to_torch(s, dev))
    assert ref["seen"].any() and not ref["seen"].all()
    for k, v in ref.items():
        got = out[k]
        assert isinstance(got, torch.Tensor) and got.device.type == dev and tuple(got.shape) == v.shape, k
        got = got.cpu().numpy()
        assert got.dtype == v.dtype, (k, got.dtype, v.dtype)
        if v.dtype == bool:
            np.testing.assert_array_equal(got, v, err_msg=k)
        else:
            np.testing.assert_allclose(got, v, rtol=1e-6 if v.dtype == np.float32 else 1e-12, atol=1e-6, err_msg=k)


def test_the_scenes_exercise_every_rule():
    """Across a few scenes robots fire, heal, are refused and sense landmarks: the comparison above covers them."""
    out = [maths(scene(seed)) for seed in range(10)]
    assert all(any(o[k].any() for o in out) for k in ("fired", "invalid", "point_seen", "scripted_hard_engage",
                                                       "random_engage"))
    assert any((o["health"] > scene(seed)["health"]).any() for seed, o in enumerate(out))  # a heal


ENV_CASES = [("arena_5v5", {}, "scripted"), ("arena_5v5", {"opponent_difficulty": "hard"}, "random"),
             ("arena_5v5_fullinfo", {}, "scripted"), ("arena_hetero_5v5", {}, "scripted"),
             ("arena_3v3", {"lidar_rays": 8}, "random"), ("spread_6", {}, "scripted")]


@pytest.mark.parametrize("dev", DEVICES)
@pytest.mark.parametrize("task, overrides, controller", ENV_CASES)
def test_the_env_on_torch_tensors_steps_as_on_numpy(monkeypatch, dev, task, overrides, controller):
    """The whole VecEnv step (observation, engage masks, the scenario's act and outcome, opponents, auto-reset)
    on torch tensors, against the numpy env: the torch env is put into the numpy env's state before each step
    (physics rows, env arrays, RNG), both take the same actions, and what they return agrees: booleans and
    integers exactly, floats to rounding. Every array the torch env returns is a tensor on `dev`."""
    import hgap_mj

    B, steps = 6, 120
    overrides = {"episode_limit": 50, **overrides}  # every arena ends an episode at least twice
    ref = hgap_mj.make_vec_env(task, B, nthread=1, seed=3, **overrides)
    use_torch_readouts(monkeypatch, dev)
    env = hgap_mj.make_vec_env(task, B, nthread=1, seed=3, **overrides)
    assert env.xp is not np and env.device.type == dev
    ref.reset(3)
    env.reset(3)
    ends = fired = 0
    for t in range(steps):
        move, engage = ref.team_actions(0, controller)
        env.set_state(ref.get_state())
        want = ref.step(move, engage)
        got = env.step(torch.as_tensor(move, device=dev), torch.as_tensor(engage, device=dev))
        want_tree = {"obs": want[0], "reward": want[1], "terminated": want[2], "truncated": want[3],
                     **{f"info/{k}": v for k, v in want[4].items()}, "state": ref.state()}
        got_tree = {"obs": got[0], "reward": got[1], "terminated": got[2], "truncated": got[3],
                    **{f"info/{k}": v for k, v in got[4].items()}, "state": env.state()}
        assert want_tree.keys() == got_tree.keys(), t
        for key, v in want_tree.items():
            for name, a in (v.items() if isinstance(v, dict) else [("", v)]):
                b = got_tree[key][name] if name else got_tree[key]
                where = f"step {t}: {key} {name}"
                assert isinstance(b, torch.Tensor) and b.device.type == dev, where
                b = b.cpu().numpy()
                assert b.shape == a.shape and b.dtype == np.asarray(a).dtype, (where, b.dtype, np.asarray(a).dtype)
                if a.dtype.kind in "biu":
                    np.testing.assert_array_equal(b, a, err_msg=where)
                else:
                    np.testing.assert_allclose(b, a, rtol=1e-9, atol=1e-9, err_msg=where)
        ends += int(want[4]["episode_done"].sum())
        fired += int(want[4]["engaged"].sum())
    # the run covers what it claims: episodes end and reset, and robots engage (or claim landmarks)
    assert ends > 0 and fired > 0
