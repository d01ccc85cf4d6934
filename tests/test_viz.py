"""Rerun recordings: round trip through the .rrd, engagements, bad input, hooks, CLIs (viz/)."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest
import torch

import hgap_mj
from hgap_mj.algos.checkpoint import FORMAT, VERSION, observation_space, save_checkpoint
from hgap_mj.nets import build_agent, build_critic
from viz import record as record_cli
from viz.episode import EpisodeRecorder, sensed_nodes
from viz.policies import Policy, untrained
from viz.readback import Readback, tensor_values
from viz.scene import LANDMARK_COLORS, SceneInfo
from viz.writer import write_recording

TASK = "arena_3v3"
SHORT = {"episode_limit": 15}  # truncated episodes keep the round trip fast


def drive(env, policy: Policy, rec: EpisodeRecorder, seed: int, max_steps: int = 10_000):
    """Runs ``policy`` like `viz.record.record_episodes`, keeping what the env reports at every step."""
    obs, _ = env.reset(seed=seed)
    policy.reset(env, seed)
    rec.on_reset(obs, seed=seed)
    seen = {"poses": [env.robot_poses()[0].copy()], "health": [env.health[0].copy()], "infos": []}
    while not rec.finished and len(seen["infos"]) < max_steps:
        move, engage = policy.act(env, obs)
        obs, reward, _, _, info = env.step(move, engage)
        rec.on_step(obs, reward, info, actor_out=policy.last_out)
        policy.episode_done(info["episode_done"], env.num_agents)
        seen["poses"].append(env.robot_poses()[0].copy())
        seen["health"].append(env.health[0].copy())
        seen["infos"].append({k: np.array(info[k][0]) for k in
                              ("engaged", "engage_target", "episode_done", "dead_allies", "dead_enemies")})
    return seen


@pytest.fixture(scope="module")
def round_trip(tmp_path_factory):
    torch.set_num_threads(1)
    env = hgap_mj.make_vec_env(TASK, 1, nthread=1, seed=0, **SHORT)
    policy = untrained("hgap", env, seed=0)
    with EpisodeRecorder(env, episodes=2, actor=policy.actor) as rec:
        seen = drive(env, policy, rec, seed=3)
    path = tmp_path_factory.mktemp("viz") / "rt.rrd"
    write_recording(path, SceneInfo.from_env(env), rec.episodes)
    return env, rec.episodes, seen, Readback(path)


def test_round_trip_poses_one_row_per_step(round_trip):
    env, episodes, seen, rb = round_trip
    assert [e.length for e in episodes] == [15, 15] and all(e.done for e in episodes)
    S0 = episodes[0].length + 1
    total = sum(e.length + 1 for e in episodes)
    # what the env showed after reset and each step; a final state is replaced by the next reset at once
    observed = np.array(seen["poses"])  # (31, R, 3): ep0 states 0..14, ep1 states 0..14, ep1 final is lost too
    expected_rows = [*range(0, S0 - 1), *range(S0, total - 1)]
    recorded = np.concatenate([e.poses for e in episodes])
    for i, name in enumerate(SceneInfo.from_env(env).names):
        steps, trans = rb.rows(f"/world/robots/{name}", "Transform3D:translation")
        _, quat = rb.rows(f"/world/robots/{name}", "Transform3D:quaternion")
        assert steps.tolist() == list(range(total)), name  # one row per step, continuing across episodes
        xy = np.array([t[0][:2] for t in trans])
        q = np.array([t[0] for t in quat])
        yaw = 2 * np.arctan2(q[:, 2], q[:, 3])
        np.testing.assert_array_equal(xy, recorded[:, i, :2].astype(np.float32))
        np.testing.assert_array_equal(xy[expected_rows], observed[[*range(0, S0 - 1), *range(S0 - 1, 2 * S0 - 2)], i, :2]
                                      .astype(np.float32))
        dyaw = np.angle(np.exp(1j * (yaw[expected_rows] - observed[[*range(0, S0 - 1), *range(S0 - 1, 2 * S0 - 2)], i, 2])))
        assert np.abs(dyaw).max() < 1e-5
        # the final state (captured before auto-reset) is one physics step from the one before it
        assert np.linalg.norm(xy[S0 - 1] - xy[S0 - 2]) < 0.1
        assert np.allclose(xy[S0], observed[S0 - 1, i, :2].astype(np.float32))  # episode 2 starts at the reset state
        fov_steps, fov = rb.rows(f"/world/sensing/fov/{name}", "LineStrips3D:strips")
        assert fov_steps.tolist() == [0, S0] and len(fov[0]) == 2  # wedge and sight circle, once per episode
        assert rb.static(f"/world/sensing/fov/{name}", "CoordinateFrame:frame") == [f"tf#/world/robots/{name}"]
    # trails: a strip per robot per step, ending where the robot is
    steps, trails = rb.rows("/world/trails", "LineStrips3D:strips")
    assert steps.tolist() == list(range(total))
    for t, strips in enumerate(trails):
        assert len(strips) == env.num_robots
        np.testing.assert_allclose([s[-1][:2] for s in strips], recorded[t, :, :2], atol=1e-6)


def test_round_trip_attention_graph_and_heat_map(round_trip):
    env, episodes, _, rb = round_trip
    scene = SceneInfo.from_env(env)
    total = sum(e.length + 1 for e in episodes)
    names = scene.names
    any_edges = False
    for learner in range(env.num_agents):
        node_robot = scene.node_robots(learner)
        s_nodes, nodes = rb.rows(f"/attention/L{learner}/graph", "GraphNodes:node_ids")
        s_edges, edges = rb.rows(f"/attention/L{learner}/graph", "GraphEdges:edges")
        s_mat, mats = rb.rows(f"/attention/L{learner}/matrix", "Tensor:data")
        assert s_nodes.tolist() == s_edges.tolist() == s_mat.tolist() == list(range(total))
        for ids, es, m in zip(nodes, edges, mats):
            A = tensor_values(m)
            assert A.shape == (env.num_entities + 1,) * 2
            sensed = np.array([names[r] in ids for r in node_robot])
            assert sensed[0] and ids[0] == f"L{learner}"  # the learner itself (alive in a 15-step episode)
            np.testing.assert_allclose(A[sensed][:, sensed].sum(1), 1.0, atol=1e-5)  # rows sum to 1 over sensed nodes
            assert np.all(A[~sensed] == 0) and np.all(A[:, ~sensed] == 0)
            assert all(e["first"] in ids and e["second"] in ids for e in es)
            any_edges |= bool(es)
        s3, strips = rb.rows(f"/world/attention/L{learner}", "LineStrips3D:strips")
        assert s3.tolist() == list(range(total))
    assert any_edges


@pytest.fixture(scope="module")
def battle(tmp_path_factory):
    """A whole scripted 3v3 battle (shots, heals none, kills, a final step that ends it)."""
    env = hgap_mj.make_vec_env(TASK, 1, nthread=1, seed=0)
    policy = Policy(name="scripted", controller="scripted")
    with EpisodeRecorder(env, episodes=1) as rec:
        seen = drive(env, policy, rec, seed=1)
    path = tmp_path_factory.mktemp("viz") / "battle.rrd"
    write_recording(path, SceneInfo.from_env(env), rec.episodes)
    return env, rec.episodes[0], seen, Readback(path)


def test_arrows_exactly_on_hit_steps(battle):
    env, ep, seen, rb = battle
    N = env.num_agents
    infos = seen["infos"]
    assert infos[-1]["episode_done"] and ep.done and len(infos) == ep.length
    engaged = np.array([i["engaged"] for i in infos])  # (T, N)
    assert engaged.any(), "the scripted learners should hit something"
    np.testing.assert_array_equal(ep.target[1:, :N] >= 0, engaged)  # the recorder's derivation matches info
    steps, arrows = rb.rows("/world/engagements/shots/learners", "Arrows3D:vectors")
    assert steps.tolist() == list(range(ep.length + 1))
    counts = np.array([len(a) if a else 0 for a in arrows])
    np.testing.assert_array_equal(counts[1:], engaged.sum(1))  # one arrow per hit, on the step it happened
    assert counts[0] == 0
    # opponents' shots: every learner health drop has an arrow on that step, and only then
    health = np.array(seen["health"])[:, :N]
    dropped = (health[1:] < health[:-1] - 1e-9).any(1)[:-1]  # the last step auto-resets health: skip it
    _, opp = rb.rows("/world/engagements/shots/opponents", "Arrows3D:vectors")
    opp_counts = np.array([len(a) if a else 0 for a in opp])
    np.testing.assert_array_equal(opp_counts[1:-1] > 0, dropped)
    # kill markers exactly where the dead counts grow (the final step included)
    dead = np.array([int(i["dead_allies"]) + int(i["dead_enemies"]) for i in infos])
    new_dead = np.diff(np.concatenate([[0], dead]))
    _, kills = rb.rows("/world/engagements/kills", "Points3D:positions")
    np.testing.assert_array_equal(np.array([len(k) if k else 0 for k in kills])[1:], new_dead)
    assert new_dead[-1] > 0  # the battle ended by a kill, recorded from the state captured before auto-reset
    _, colors = rb.rows(f"/world/robots/{SceneInfo.from_env(env).names[int(np.flatnonzero(~ep.alive[-1])[0])]}/chassis",
                        "Cylinders3D:colors")
    assert colors[-1][0] == 0x696969FF  # the wreck is grey


def test_opponent_arrows_exactly_on_engage_target_steps(battle):
    env, ep, seen, rb = battle
    N, R = env.num_agents, env.num_robots
    target = np.array([i["engage_target"] for i in seen["infos"]])  # (T, R) what the env reports
    assert (target[:, N:] >= 0).any(), "the scripted opponents should engage something"
    np.testing.assert_array_equal(ep.target[1:], target)
    assert (ep.target[0] == -1).all()
    steps, origins = rb.rows("/world/engagements/shots/opponents", "Arrows3D:origins")
    _, vectors = rb.rows("/world/engagements/shots/opponents", "Arrows3D:vectors")
    assert steps.tolist() == list(range(ep.length + 1)) and not origins[0]
    xy = ep.poses[..., :2].astype(np.float32)
    for robot in range(N, R):
        drawn = np.zeros(ep.length, dtype=bool)
        for t in range(1, ep.length + 1):
            o = np.array(origins[t] or np.zeros((0, 3)), dtype=np.float32).reshape(-1, 3)
            v = np.array(vectors[t] or np.zeros((0, 3)), dtype=np.float32).reshape(-1, 3)
            mine = np.all(o[:, :2] == xy[t, robot], axis=1)  # arrows start at the shooter
            assert mine.sum() <= 1
            drawn[t - 1] = mine.any()
            if mine.any():  # and point at the robot it engaged
                want = xy[t, target[t - 1, robot]] - xy[t, robot]
                got = v[mine][0, :2]
                np.testing.assert_allclose(got / np.linalg.norm(got), want / np.linalg.norm(want), atol=1e-4)
        np.testing.assert_array_equal(drawn, target[:, robot] >= 0, err_msg=f"robot {robot}")


# ------------------------------------------------------------------------------ bulk columns
def _by_descriptor(cols) -> dict:
    return {str(c.component_descriptor()): (c.component_descriptor(), c.as_arrow_array()) for c in cols}


def _assert_same_columns(got, want) -> None:
    got, want = _by_descriptor(got), _by_descriptor(want)
    assert got.keys() == want.keys()
    for name, (descriptor, array) in want.items():
        assert got[name][0] == descriptor, name  # archetype, component and component type
        assert got[name][1].type == array.type and got[name][1].equals(array), name


def test_bulk_columns_equal_rerun_item_by_item_conversion():
    """`viz.columns` repeats the Arrow layout rerun's public API gives one item; a rerun release that changes
    a layout (or drops a public call it uses) fails here, not in a recording that opens empty."""
    import pyarrow as pa
    import rerun as rr

    from viz import columns as C

    strict = rr.strict_mode()
    rr.set_strict_mode(True)  # a conversion rerun refuses raises instead of warning
    try:
        _check_bulk_columns(pa, rr, C)
    finally:
        rr.set_strict_mode(strict)


def _check_bulk_columns(pa, rr, C) -> None:
    rng = np.random.default_rng(0)
    counts = np.array([3, 0, 1, 4])
    pts = rng.normal(size=(counts.sum(), 3))
    strips = np.split(pts.astype(np.float32), np.cumsum(counts)[:-1])
    colors = rng.integers(0, 256, size=(4, 4)).astype(np.uint8)
    radii = np.arange(1, 5, dtype=np.float32)
    bulk = C.bulk_columns(rr.LineStrips3D, strips=C.strips3d(pts, counts), radii=radii, colors=C.rgba(colors))
    _assert_same_columns(bulk.partition([1, 3]),  # variable-length strips (trails, FOV shapes), packed colours
                         rr.LineStrips3D.columns(strips=strips, radii=radii, colors=colors).partition([1, 3]))
    a, b = rng.normal(size=(5, 3)), rng.normal(size=(5, 3))
    _assert_same_columns(C.bulk_columns(rr.LineStrips3D, strips=C.segments3d(a, b)),  # sensing and attention lines
                         rr.LineStrips3D.columns(strips=[np.array([p, q], dtype=np.float32) for p, q in zip(a, b)]))
    _assert_same_columns(C.bulk_columns(rr.LineStrips3D, strips=C.segments3d(a[:0], b[:0])),
                         rr.LineStrips3D.columns(strips=[]))
    A = rng.random((4, 3, 3)).astype(np.float32)  # attention matrices: a column of tensors
    for names in (["from node", "to node"], None):
        per_tensor = [batch for k in range(4) for batch in rr.Tensor(A[k], dim_names=names).as_component_batches()
                      if batch.component_descriptor() == rr.Tensor.descriptor_data()]
        (descriptor, column), = _by_descriptor(C.bulk_columns(rr.Tensor, data=C.tensors(A, names))).values()
        assert descriptor == rr.Tensor.descriptor_data() == per_tensor[0].component_descriptor()
        ref = pa.concat_arrays([batch.as_arrow_array() for batch in per_tensor])
        assert column.values.type == ref.type and column.values.equals(ref) and len(column) == 4
        np.testing.assert_array_equal([tensor_values([t]) for t in column.values.to_pylist()], A)
    table = np.array(["L0", "L1", "O0 0.25"], dtype=object)  # graph node ids, labels, edges
    idx = np.array([2, 0, 0, 1])
    _assert_same_columns(
        rr.GraphNodes.columns(node_ids=C.take_strings(table, idx), labels=C.take_strings(table, idx[::-1])),
        rr.GraphNodes.columns(node_ids=[table[i] for i in idx], labels=[table[i] for i in idx[::-1]]))
    _assert_same_columns(rr.GraphEdges.columns(edges=C.utf8_pairs(table, idx, idx[::-1])),
                         rr.GraphEdges.columns(edges=[(table[i], table[j]) for i, j in zip(idx, idx[::-1])]))


def test_viz_uses_no_private_rerun_names():
    import re

    for path in sorted((Path(__file__).resolve().parents[1] / "viz").glob("*.py")):
        src = path.read_text()
        assert not re.search(r"\b(rerun|rr|rrb)\._|_unions|\._[A-Z][A-Z_]+\b", src), path.name


# ------------------------------------------------------------------------------- bad input
def _checkpoint(path: Path, model: str, task: str = TASK, critic: bool = True, algo: str = "mappo") -> Path:
    env = hgap_mj.make_vec_env(task, 1, nthread=1)
    space = observation_space(env.own_dim, env.num_entities, env.entity_dim)
    torch.manual_seed(0)
    actor = build_agent(model, space, feature_names=env.feature_names())
    crit = build_critic("hgap", space, feature_names=env.feature_names())
    cfg = {k: v for k, v in actor.config.items() if k != "feature_names"}
    ccfg = {k: v for k, v in crit.config.items() if k != "feature_names"}
    save_checkpoint(path, {
        "format": FORMAT, "version": VERSION, "algo": algo,
        "model": {"name": model, "config": cfg}, "critic": {"name": "hgap", "config": ccfg},
        "feature_names": env.feature_names(),
        "obs_dims": {"own_dim": env.own_dim, "entity_dim": env.entity_dim, "num_entities": env.num_entities,
                     "num_agents": env.num_agents},
        "task": {**{k: list(v) if isinstance(v, tuple) else v for k, v in dataclasses.asdict(env.task).items()}},
        "config": {}, "progress": {"iteration": 7, "env_steps": 7000}, "actor": actor.state_dict(),
        **({"critic_state": crit.state_dict(),
            "value_norm": {"running_mean": torch.tensor(2.0, dtype=torch.float64),
                           "running_mean_sq": torch.tensor(8.0, dtype=torch.float64),
                           "debiasing_term": torch.tensor(1.0, dtype=torch.float64)}} if critic else {}),
    })
    return path


def _no_rrd(folder: Path) -> bool:
    return not any(p.suffix in (".rrd", ".tmp") for p in folder.iterdir())


@pytest.mark.parametrize("argv, message", [
    (["policy=scripted", "out={tmp}/missing/dir/x.rrd"], "does not exist"),
    (["policy=scripted", "out={tmp}/x.txt"], ".rrd"),
    (["checkpoint={tmp}/nope.pt", "out={tmp}/x.rrd"], "does not exist"),
    (["policy=telepathy", "out={tmp}/x.rrd"], "hgap-untrained"),
    (["polcy=scripted", "out={tmp}/x.rrd"], "valid keys"),
    (["task=arena_99v99", "out={tmp}/x.rrd"], "available tasks"),
    (["policy=scripted", "task.sight_radiuss=2", "out={tmp}/x.rrd"], "valid keys"),
])
def test_bad_input_clear_error_no_file(tmp_path, capsys, argv, message):
    rc = record_cli.main([a.format(tmp=tmp_path) for a in argv])
    err = capsys.readouterr().err
    assert rc == 2 and err.startswith("error: ") and message in err
    assert _no_rrd(tmp_path)


def test_incompatible_checkpoint_clear_error_no_file(tmp_path, capsys):
    gru = _checkpoint(tmp_path / "gru.pt", "gru")
    assert record_cli.main([f"checkpoint={gru}", "task=arena_5v5", f"out={tmp_path}/x.rrd"]) == 2
    err = capsys.readouterr().err
    assert "incompatible" in err or "M=" in err
    hgap = _checkpoint(tmp_path / "hgap.pt", "hgap")
    assert record_cli.main([f"checkpoint={hgap}", "task.lidar_rays=4", f"out={tmp_path}/x.rrd"]) == 2
    assert "features differ" in capsys.readouterr().err
    (tmp_path / "junk.pt").write_bytes(b"not a checkpoint")
    assert record_cli.main([f"checkpoint={tmp_path / 'junk.pt'}", f"out={tmp_path}/x.rrd"]) == 2
    assert "junk.pt" in capsys.readouterr().err  # the trainer's loader names the file and refuses it
    assert _no_rrd(tmp_path)


def test_crash_while_writing_leaves_previous_file(tmp_path, monkeypatch):
    import viz.writer

    out = tmp_path / "ep.rrd"
    out.write_bytes(b"previous recording")

    def boom(*a, **k):
        raise RuntimeError("simulated crash mid-write")

    monkeypatch.setattr(viz.writer, "_log_episode", boom)
    with pytest.raises(RuntimeError, match="simulated"):
        record_cli.run(record_cli.parse_args(["policy=random", "max_steps=3", f"out={out}", f"task={TASK}"]))
    assert out.read_bytes() == b"previous recording"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["ep.rrd"]  # no temporary file left behind


def test_checkpoint_records_attention_and_value(tmp_path, capsys):
    ckpt = _checkpoint(tmp_path / "hgap.pt", "hgap")
    out = tmp_path / "ck.rrd"
    assert record_cli.main([f"checkpoint={ckpt}", "episodes=1", "max_steps=6", f"out={out}"]) == 0
    assert "wrote" in capsys.readouterr().out
    rb = Readback(out)
    steps, values = rb.rows("/plots/return/value", "Scalars:scalars")
    assert steps.tolist() == list(range(7)) and np.isfinite(np.array(values, dtype=float)).all()
    assert rb.rows("/attention/L0/matrix", "Tensor:data")[0].tolist() == list(range(7))
    assert "hgap checkpoint" in str(rb.static("/info", "TextDocument:text"))


def test_record_and_evaluate_take_any_algorithms_checkpoint(tmp_path, capsys):
    """They need only the actor: a checkpoint of another algorithm, without MAPPO's critic state, works."""
    from train.evaluate import run as evaluate

    ckpt = _checkpoint(tmp_path / "other.pt", "hgap", critic=False, algo="maddpg")
    out = tmp_path / "other.rrd"
    assert record_cli.main([f"checkpoint={ckpt}", "episodes=1", "max_steps=4", f"out={out}"]) == 0
    assert Readback(out).rows("/world/robots/L0", "Transform3D:translation")[0].tolist() == list(range(5))
    assert evaluate({"checkpoint": str(ckpt), "task": {"name": TASK, **SHORT},
                     "eval": {"episodes": 2, "num_envs": 2}}).episodes == 2


def test_builtin_policies_record(tmp_path):
    for policy in ("random", "scripted"):
        out = tmp_path / f"{policy}.rrd"
        assert record_cli.main([f"policy={policy}", f"task={TASK}", "max_steps=5", f"out={out}"]) == 0
        rb = Readback(out)
        assert rb.rows("/world/robots/O2", "Transform3D:translation")[0].tolist() == list(range(6))
        assert not any(e.startswith("/attention") for e in rb.entities)  # no net, no attention
        assert rb.static("/world/arena/walls", "Boxes3D:half_sizes") is not None


def test_record_config_composes_to_dataclass_defaults():
    """Hydra composes viz/conf/record.yaml to `RecordCommandConfig`'s defaults, the task group defaulting to arena_5v5."""
    from omegaconf import OmegaConf

    from hgap_mj.algos.config import to_plain
    from hgap_mj.env.task import legacy_keys

    cfg = OmegaConf.to_container(record_cli.compose_config([]))
    defaults = dataclasses.asdict(record_cli.RecordCommandConfig())
    assert list(cfg) == list(defaults) == ["checkpoint", "policy", "task", "episodes", "out", "seed", "max_steps",
                                           "deterministic", "trail_stride", "edge_min", "threads"]  # the old keys
    assert {k: v for k, v in cfg.items() if k != "task"} == {k: v for k, v in defaults.items() if k != "task"}
    legacy = legacy_keys("battle")  # offered at null: the flat keys of earlier versions still set task.rules
    assert all(cfg["task"][k] is None for k in legacy)
    assert {k: v for k, v in cfg["task"].items() if k not in legacy} == to_plain(
        dataclasses.asdict(hgap_mj.load_task("arena_5v5")))


def test_record_task_overrides_apply_to_the_preset_or_the_checkpoints_task():
    cfg = record_cli.parse_args(["task=arena_3v3", "task.sight_radius=2.5", "episodes=2", "edge_min=1"])
    assert (cfg.task["name"], cfg.task["sight_radius"], len(cfg.task["learner_units"])) == ("arena_3v3", 2.5, 3)
    assert cfg.episodes == 2 and cfg.edge_min == 1.0 and isinstance(cfg.edge_min, float)
    assert record_cli.parse_args(["checkpoint=x.pt", "task.lidar_rays=4", "task.opponent=static"]).task == \
        {"lidar_rays": 4, "opponent": "static"}  # only the keys given: the rest is the checkpoint's own task
    assert record_cli.parse_args(["checkpoint=x.pt", "task=arena_3v3"]).task["name"] == "arena_3v3"


@pytest.mark.parametrize("argv, message", [
    (["episodes=many"], "episodes"),                  # wrong type
    (["deterministic=maybe"], "deterministic"),
    (["task.episode_limit=long"], "task.episode_limit"),
    (["episodes=0"], "episodes must be >= 1"),        # range
    (["trail_stride=-1"], "trail_stride"),
    (["policy"], "key=value"),                        # malformed
    (["+colour=red"], "valid keys"),                  # forced new key
])
def test_record_bad_override_names_the_key(tmp_path, capsys, argv, message):
    assert record_cli.main([*argv, f"out={tmp_path}/x.rrd"]) == 2
    err = capsys.readouterr().err
    assert err.startswith("error: ") and message in err and "Traceback" not in err
    assert _no_rrd(tmp_path)


def test_record_cli_prints_the_full_config_and_sets_checkpoint_task_keys(tmp_path, capsys):
    ckpt = _checkpoint(tmp_path / "hgap.pt", "hgap")  # trained on arena_3v3 (episode_limit 300)
    out = tmp_path / "ck.rrd"
    assert record_cli.main([f"checkpoint={ckpt}", "task.episode_limit=4", f"out={out}"]) == 0
    text = capsys.readouterr().out
    assert "--- config ---" in text and "name: arena_3v3" in text and "episode_limit: 4" in text
    rb = Readback(out)
    assert rb.rows("/world/robots/L0", "Transform3D:translation")[0].tolist() == list(range(5))
    assert "task `arena_3v3` with overrides `{'episode_limit': 4}`" in str(rb.static("/info", "TextDocument:text"))


def test_record_help_is_hydras_with_every_key_and_leaves_logging_alone(capsys):
    import logging

    root = logging.getLogger()
    handlers, level = list(root.handlers), root.level
    assert record_cli.main(["--help"]) == 0
    text = capsys.readouterr().out
    assert "python -m viz.record" in text and "task: arena_3v3, arena_5v5" in text  # usage, the task presets
    for key in dataclasses.asdict(record_cli.RecordCommandConfig()):
        assert f"\n{key}:" in text, key  # Hydra's config listing, with defaults
    assert root.handlers == handlers and root.level == level


# ----------------------------------------------------------------------------------- hooks
def test_eval_recorder_records_every_evaluation_step_without_patching(tmp_path):
    from hgap_mj.algos.evaluation import evaluate_policy
    from viz.hooks import EvalRecorder, ScalarStream, should_record

    assert [should_record(i, 2) for i in range(4)] == [True, False, True, False] and not should_record(0, 0)
    env = hgap_mj.make_vec_env(TASK, 2, nthread=1, **SHORT)
    actor = untrained("hgap", env, seed=0).actor
    plain = evaluate_policy(actor, env, episodes=2, seed=5)
    untouched = (dict(vars(env)), dict(vars(actor)), dict(actor._forward_hooks), dict(actor._forward_pre_hooks))
    hook = EvalRecorder(every=2)
    with hook.evaluation(actor, env, env_steps=100, run_dir=tmp_path) as rec:
        assert rec is not None
        assert (dict(vars(env)), dict(vars(actor)), dict(actor._forward_hooks), dict(actor._forward_pre_hooks)) == untouched
        recorded = evaluate_policy(actor, env, episodes=2, seed=5, observer=rec)  # the recorder is its observer
    assert recorded == plain  # observing does not change what is evaluated
    assert hook.last_path == tmp_path / "recordings" / "eval_000000000100.rrd" and hook.last_path.is_file()
    with hook.evaluation(actor, env, env_steps=200, run_dir=tmp_path) as rec:
        assert rec is None  # every=2: the second evaluation is not recorded
    rb = Readback(hook.last_path)
    assert rb.rows("/world/robots/L0", "Transform3D:translation")[0].tolist() == list(range(16))  # reset + 15 steps
    assert rb.rows("/attention/L0/matrix", "Tensor:data")[0].tolist() == list(range(16))  # from the evaluation's acting
    stream = ScalarStream(tmp_path)
    for it in range(3):
        stream.log({"iteration": it, "env_steps": 1000 * it, "train/win_rate": 0.1 * it, "perf/sps": float("nan")})
    stream.close()
    steps, vals = Readback(tmp_path / "metrics.rrd").rows("/train/win_rate", "Scalars:scalars", timeline="env_steps")
    assert steps.tolist() == [0, 1000, 2000] and np.allclose(np.ravel(vals), [0.0, 0.1, 0.2])


# ------------------------------------------------------------------------------------ CLIs
def test_play_cli(tmp_path, capsys, monkeypatch, round_trip):
    from viz import play

    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    out = tmp_path / "p.rrd"
    env, episodes = round_trip[0], round_trip[1]
    write_recording(out, SceneInfo.from_env(env), episodes)
    assert play.main([str(out), "--dry-run"]) == 0
    text = capsys.readouterr().out
    assert "no display" in text and "http://localhost:9090/?url=" in text and "--web-viewer" in text
    assert play.main([str(tmp_path / "missing.rrd")]) == 2
    assert "does not exist" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        play.main(["--help"])
    assert "web viewer" in capsys.readouterr().out
    assert record_cli.main(["--help"]) == 0 and "checkpoint=" in capsys.readouterr().out


def test_spread_recording_draws_landmarks_covered_and_attends_to_them(tmp_path):
    """A spread_3 episode from an untrained HGAP: landmark discs at the episode's landmarks, green exactly on
    the states where a robot is within the cover radius, and landmark nodes in the attention graphs."""
    torch.set_num_threads(1)
    env = hgap_mj.make_vec_env("spread_3", 1, nthread=1, seed=0, episode_limit=12)
    policy = untrained("hgap", env, seed=0)
    with EpisodeRecorder(env, episodes=1, actor=policy.actor) as rec:
        drive(env, policy, rec, seed=5)
    (ep,) = rec.episodes
    scene = SceneInfo.from_env(env)
    write_recording(tmp_path / "spread.rrd", scene, rec.episodes)
    rb = Readback(tmp_path / "spread.rrd")
    R, L, S = scene.num_robots, scene.num_landmarks, ep.length + 1
    assert ep.landmarks.shape == (L, 2) and ep.seen.shape == (S, R, R + L)

    steps, centers = rb.rows("/world/landmarks", "Cylinders3D:centers")
    _, colors = rb.rows("/world/landmarks", "Cylinders3D:colors")
    assert steps.tolist() == list(range(S))
    np.testing.assert_allclose(np.array(centers)[..., :2], np.broadcast_to(ep.landmarks, (S, L, 2)), atol=1e-6)
    dist = np.linalg.norm(ep.poses[:, :, None, :2] - ep.landmarks[None, None], axis=-1).min(1)  # (S, L)
    green = int.from_bytes(bytes(LANDMARK_COLORS[1]), "big")
    assert ((np.array(colors) == green) == (dist <= env.task.rules.radius)).all()

    seen_landmark = False
    for learner in range(env.num_agents):
        _, nodes = rb.rows(f"/attention/L{learner}/graph", "GraphNodes:node_ids")
        for t, ids in enumerate(nodes):
            want = [scene.node_names[n] for n, s in zip(scene.node_robots(learner), sensed_nodes(ep, scene.entity_nodes,
                                                                                                  learner)[t]) if s]
            assert sorted(ids) == sorted(want)
            seen_landmark |= any(i.startswith("LM") for i in ids)
    assert seen_landmark
