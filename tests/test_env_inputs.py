"""Bad input is refused with a message naming the key, the value and the allowed range: PettingZoo actions and
episode ends, task values, VecEnv sizes. Plus: adapters are freed, and a non-editable install finds its data."""

from __future__ import annotations

import dataclasses
import gc
import os
import re
import shutil
import subprocess
import sys
import tomllib
import weakref
import zipfile
from pathlib import Path

import numpy as np
import pytest
import setuptools

import hgap_mj
from hgap_mj.env import ArenaParallelEnv, TaskSpec, VecEnv, load_task
from hgap_mj.env.scenarios import SCENARIOS
from hgap_mj.env.task import FIELDS

REPO = Path(__file__).resolve().parents[1]
STILL = {"move": np.zeros(2), "engage": 0}
NAN, INF = float("nan"), float("inf")


def _live_env(**overrides) -> ArenaParallelEnv:
    env = hgap_mj.make_env("arena_3v3", **{"opponent": "static", **overrides})
    env.reset(seed=0)
    return env


def _frozen(env: ArenaParallelEnv) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """What a refused step must leave untouched: physics state, step counts and health."""
    return env.vec.world.batch.state.copy(), env.vec.steps.copy(), env.vec.health.copy()


def _assert_unchanged(env: ArenaParallelEnv, before: tuple[np.ndarray, ...]) -> None:
    for a, b in zip(before, _frozen(env)):
        np.testing.assert_array_equal(a, b)


# ------------------------------------------------------- PettingZoo actions (item 6)
@pytest.mark.parametrize("engage, match", [
    (1.7, r"engage of agent_0 must hold integers in [0, 5]"),  # used to be cut to 1
    (NAN, r"engage of agent_0 must hold integers in [0, 5]"),
    (True, r"engage of agent_0 must hold integers in [0, 5]"),
    ("1", r"engage of agent_0 must hold integers in [0, 5]"),
    (1 + 0j, r"engage of agent_0 must hold integers in [0, 5]"),
    (6, r"engage of agent_0 must lie in [0, 5]"),
    (-1, r"engage of agent_0 must lie in [0, 5]"),
    ([1, 2], r"action of agent_0 needs 2 move values and 1 engage value"),
])
def test_parallel_env_refuses_an_engage_that_is_not_an_integer_in_range(engage, match):
    """arena_3v3 has M = 5 entity rows: engage must be an integer (or integral float) in [0, 5], as in VecEnv."""
    env = _live_env()
    before = _frozen(env)
    actions = {a: STILL for a in env.agents} | {"agent_0": {"move": np.zeros(2), "engage": engage}}
    with pytest.raises(ValueError, match=re.escape(match)):
        env.step(actions)
    _assert_unchanged(env, before)


@pytest.mark.parametrize("move, match", [
    (["0.5", "0.5"], "move of agent_0 must hold real numbers in [-1, 1], got '0.5' (dtype <U3)"),
    ([True, False], "move of agent_0 must hold real numbers in [-1, 1], got True (dtype bool)"),
    ([0.5 + 1j, 0.0], "move of agent_0 must hold real numbers in [-1, 1]"),
    ([0.5, None], "move of agent_0 must hold real numbers in [-1, 1]"),
    ([NAN, 0.0], "move of agent_0 contains NaN or inf"),
    ([INF, 0.0], "move of agent_0 contains NaN or inf"),
    ([1.5, 0.0], "move of agent_0 must lie in [-1, 1] (got max |move| 1.5)"),
    ([0.1, 0.2, 0.3], "action of agent_0 needs 2 move values and 1 engage value"),
])
def test_parallel_env_refuses_moves_that_are_not_two_finite_reals_in_range(move, match):
    env = _live_env()
    before = _frozen(env)
    actions = {a: STILL for a in env.agents} | {"agent_0": {"move": move, "engage": 0}}
    with pytest.raises(ValueError, match=re.escape(match)):
        env.step(actions)
    _assert_unchanged(env, before)


def test_parallel_env_takes_integral_floats_numpy_scalars_and_float32_moves():
    """The same actions VecEnv takes: engage 2.0 means entity row 1, like 2; moves may be float32 or ints."""
    env = _live_env()
    actions = {"agent_0": {"move": np.array([0.5, -0.5], np.float32), "engage": 2.0},
               "agent_1": {"move": [1, -1], "engage": np.int64(0)},
               "agent_2": {"move": np.zeros(2), "engage": np.array([0])}}
    obs, *_ = env.step(actions)
    assert list(obs) == env.agents == ["agent_0", "agent_1", "agent_2"] and env.vec.steps[0] == 1


@pytest.mark.parametrize("move, engage, match", [
    (np.full((1, 3, 2), "0.5"), np.zeros((1, 3), int), "move must hold real numbers in [-1, 1]"),
    (np.ones((1, 3, 2), bool), np.zeros((1, 3), int), "move must hold real numbers in [-1, 1]"),
    (np.full((1, 3, 2), 0.5 + 0j), np.zeros((1, 3), int), "move must hold real numbers in [-1, 1]"),
    (np.full((1, 3, 2), 0.5, dtype=object), np.zeros((1, 3), int), "move must hold real numbers in [-1, 1], got "
                                                                     "dtype object"),
    (np.zeros((1, 3, 2)), np.ones((1, 3), bool), "engage must hold integers in [0, 5]"),
    (np.zeros((1, 3, 2)), np.array([[0.0, 1.5, 0.0]]), "engage must hold integers in [0, 5] (0 = none, j+1 = entity "
                                                      "row j), got 1.5 (dtype float64)"),
])
def test_vec_env_refuses_non_real_moves_and_non_integer_engagements(move, engage, match):
    """numpy would turn "0.5", True and 0.5+0j into wheel commands; VecEnv names the problem instead."""
    env = hgap_mj.make_vec_env("arena_3v3", 1, nthread=1, seed=0)
    env.reset(0)
    before = env.world.batch.state.copy(), env.steps.copy()
    with pytest.raises(ValueError, match=re.escape(match)):
        env.step(move, engage)
    assert np.array_equal(before[0], env.world.batch.state) and np.array_equal(before[1], env.steps)


# -------------------------------------------------- PettingZoo episode end (item 6)
def test_parallel_env_refuses_to_step_once_the_episode_is_over_until_reset():
    """episode_limit = 1: after the step that ends it, `agents` is empty and any step raises instead of playing
    the VecEnv's hidden auto-reset episode; reset() starts the next episode."""
    env = _live_env(episode_limit=1)
    *_, trunc, _ = env.step({a: STILL for a in env.agents})
    assert all(trunc.values()) and env.agents == []
    before = _frozen(env)
    for actions in ({}, {a: STILL for a in env.possible_agents}):
        with pytest.raises(RuntimeError, match=r"every agent is done, so call reset\(\) before step\(\)"):
            env.step(actions)
    _assert_unchanged(env, before)
    env.reset(seed=1)
    obs, *_ = env.step({a: STILL for a in env.agents})
    assert list(obs) == env.possible_agents


def test_parallel_env_refuses_to_step_before_the_first_reset():
    env = hgap_mj.make_env("arena_3v3")
    with pytest.raises(RuntimeError, match=r"call reset\(\) before step\(\)"):
        env.step({})


# ------------------------------------------------------------ task values (item 7)
POOL = ("scout", "tank")
OBSTACLE = {"kind": "box", "x": 0.0, "y": 0.0, "size": [0.2, 0.2]}
BAD_TASK_VALUES = [
    ("name", "", "task key 'name' must be a non-empty string"),
    ("name", 3, "task key 'name' must be a non-empty string"),
    ("learner_units", (), "task key 'learner_units' must be a tuple (a list in YAML) of unit names (trooper"),
    ("learner_units", ("robot",), "task key 'learner_units': unknown unit type 'robot'; valid unit types: trooper"),
    ("learner_units", ["trooper"], "task key 'learner_units' must be a tuple"),
    ("opponent_units", (), "task key 'opponent_units' must be a tuple (a list in YAML) of unit names"),
    ("opponent_units", (3,), "task key 'opponent_units' must be a tuple (a list in YAML) of unit names"),
    ("unit_pool", ("robot",), "task key 'unit_pool': unknown unit type 'robot'"),
    ("unit_probs", (-0.5, 1.5), "task key 'unit_probs' must be a tuple (a list in YAML) of finite numbers >= 0"),
    ("unit_probs", (NAN, 1.0), "task key 'unit_probs' must be a tuple (a list in YAML) of finite numbers >= 0"),
    ("unit_probs", ("a", "b"), "task key 'unit_probs' must be a tuple (a list in YAML) of finite numbers >= 0"),
    ("unit_probs", (0.5, 0.4), "task key 'unit_probs' must sum to 1 (within 1e-08), got (0.5, 0.4) summing to 0.9"),
    ("unit_probs", (1.0,), "unit_probs has 1 entries for 2 units in unit_pool"),
    ("arena_width", 0.0, "task key 'arena_width' must be a finite number > 0 (metres), got 0.0"),
    ("arena_width", NAN, "task key 'arena_width' must be a finite number > 0 (metres), got nan"),
    ("arena_height", -6.0, "task key 'arena_height' must be a finite number > 0 (metres), got -6.0"),
    ("arena_height", "6", "task key 'arena_height' must be a finite number > 0 (metres), got '6'"),
    ("obstacles", ({"kind": "box", "x": 0.0, "y": 0.0},), "task key 'obstacles' entry 0 lacks ['size']"),
    ("obstacles", (OBSTACLE | {"colour": "red"},), "task key 'obstacles' entry 0 has unknown keys ['colour']"),
    ("obstacles", (OBSTACLE | {"kind": "cone"},), "entry 0: obstacle kind must be 'box' or 'cylinder', got 'cone'"),
    ("obstacles", (OBSTACLE | {"size": [0.2]},), "entry 0: box obstacle size must be 2 positive numbers"),
    ("obstacles", (OBSTACLE | {"size": [NAN, 0.2]},), "entry 0: size must be a list of finite numbers"),
    ("obstacles", (OBSTACLE | {"x": 5.0},), "entry 0: x must lie inside the arena, |x| < 4, got 5.0"),
    ("obstacles", (OBSTACLE | {"y": NAN},), "entry 0: y must be a finite number, got nan"),
    ("obstacles", (OBSTACLE | {"height": 0.0},), "entry 0: height must be > 0 (metres), got 0.0"),
    ("obstacles", (OBSTACLE | {"yaw": INF},), "entry 0: yaw must be a finite number, got inf"),
    ("obstacles", ("pillar",), "task key 'obstacles' entry 0 must be a dict of kind, x, y, size, height, yaw"),
    ("formation", "circle", "formation='circle' is not valid; choose one of: lines, reflect, surround, random"),
    ("spawn_jitter", -0.1, "task key 'spawn_jitter' must be a finite number >= 0 (metres)"),
    ("sim", "warp", "task key 'sim' expects a dict of backend, device, got 'warp'"),
    ("sim", {"backend": "gpu"}, "task key 'sim.backend' must be 'batch' or 'warp', got 'gpu'"),
    ("sim", {"backend": "warp", "device": "tpu"}, "task key 'sim.device' must be 'cpu', 'cuda' or 'cuda:<index>'"),
    ("sim", {"device": "cuda"}, "task.sim.device='cuda' needs task.sim.backend=warp"),
    ("sim", {"gpu": True}, "unknown task key(s) ['sim.gpu']; valid: sim.backend, sim.device"),
    ("timestep", 0.0, "task key 'timestep' must be a finite number > 0 (seconds)"),
    ("timestep", NAN, "task key 'timestep' must be a finite number > 0 (seconds)"),
    ("substeps", 0, "task key 'substeps' must be an integer >= 1, got 0"),
    ("substeps", 2.5, "task key 'substeps' must be an integer >= 1, got 2.5"),
    ("episode_limit", True, "task key 'episode_limit' must be an integer >= 1, got True"),
    ("sight_radius", -1.0, "task key 'sight_radius' must be null or a finite number > 0 (metres), got -1.0"),
    ("sight_radius", NAN, "task key 'sight_radius' must be null or a finite number > 0 (metres), got nan"),
    ("sight_radius", INF, "task key 'sight_radius' must be null or a finite number > 0 (metres), got inf"),
    ("fov_deg", 0.0, "task key 'fov_deg' must be null or a number in (0, 360] (degrees), got 0.0"),
    ("fov_deg", 361.0, "task key 'fov_deg' must be null or a number in (0, 360] (degrees), got 361.0"),
    ("lidar_rays", -1, "task key 'lidar_rays' must be an integer >= 0, got -1"),
    ("lidar_range", 0.0, "task key 'lidar_range' must be a finite number > 0 (metres)"),
    ("opponent", "genius", "opponent='genius' is not valid; choose one of: scripted, random, static"),
    ("opponent_difficulty", "insane", "opponent_difficulty='insane' is not valid; choose one of: easy, normal, hard"),
    ("opponent_full_info", 1, "task key 'opponent_full_info' must be true or false, got 1"),
    ("scenario", "race", "scenario='race' is not valid; choose one of: battle, hill, spread"),
    ("rules", "fast", "task key 'rules' expects a dict of reward_kill, reward_win, reward_scale, got 'fast'"),
]


@pytest.mark.parametrize("key, value, match", BAD_TASK_VALUES)
def test_task_spec_refuses_a_bad_value_naming_the_key_and_the_range(key, value, match):
    """Constructed directly, past load_task's type coercion; unit_probs cases use a two-unit pool."""
    extra = {"unit_pool": POOL} if key == "unit_probs" else {}
    with pytest.raises(ValueError, match=re.escape(match)):
        TaskSpec(**extra, **{key: value})


def test_every_task_field_has_a_bad_value_case():
    """A new TaskSpec field needs its range check and a case in BAD_TASK_VALUES."""
    assert {key for key, _, _ in BAD_TASK_VALUES} == set(FIELDS)


SPREAD = {"scenario": "spread", "opponent_units": ()}
HILL = {"scenario": "hill"}
BAD_RULES_VALUES = [  # (the task's other keys, rules key, value, message)
    ({}, "reward_kill", -10.0, "task key 'rules.reward_kill' must be a finite number >= 0 (health points)"),
    ({}, "reward_win", INF, "task key 'rules.reward_win' must be a finite number >= 0 (health points)"),
    ({}, "reward_scale", NAN,
     "task key 'rules.reward_scale' must be a finite number > 0 (a perfect episode's return), got nan"),
    ({}, "reward_scale", 0.0, "task key 'rules.reward_scale' must be a finite number > 0"),
    ({}, "radius", 0.3, "unknown task key(s) ['rules.radius']; valid: rules.reward_kill, rules.reward_win, "
                        "rules.reward_scale"),
    (SPREAD, "radius", 0.0, "task key 'rules.radius' must be a finite number > 0 (metres), got 0.0"),
    (SPREAD, "distance_weight", -1.0, "task key 'rules.distance_weight' must be a finite number >= 0 (reward per metre)"),
    (SPREAD, "collision_penalty", NAN, "task key 'rules.collision_penalty' must be a finite number >= 0"),
    (SPREAD, "claim_bonus", "1", "task key 'rules.claim_bonus' must be a finite number >= 0"),
    (SPREAD, "conflict_penalty", INF, "task key 'rules.conflict_penalty' must be a finite number >= 0"),
    (HILL, "radius", -0.5, "task key 'rules.radius' must be a finite number > 0 (metres), got -0.5"),
    (HILL, "hold_steps", 0, "task key 'rules.hold_steps' must be an integer >= 1 (control steps), got 0"),
    (HILL, "hold_steps", 2.5, "task key 'rules.hold_steps' must be an integer >= 1 (control steps), got 2.5"),
    (HILL, "hold_reward", -0.1, "task key 'rules.hold_reward' must be a finite number >= 0 (reward per step)"),
    (HILL, "damage_reward", NAN, "task key 'rules.damage_reward' must be a finite number >= 0"),
    (HILL, "win_reward", INF, "task key 'rules.win_reward' must be a finite number >= 0"),
    (SPREAD, "progress_weight", -100.0, "task key 'rules.progress_weight' must be a finite number >= 0 (reward per "
                                        "metre of progress)"),
]


@pytest.mark.parametrize("other, key, value, match", BAD_RULES_VALUES)
def test_task_spec_refuses_a_bad_scenario_rule_naming_the_key_and_the_range(other, key, value, match):
    with pytest.raises(ValueError, match=re.escape(match)):
        TaskSpec(**other, rules={key: value})


def test_every_scenario_rule_has_a_bad_value_case():
    """A new scenario's Rules fields need their range checks and cases in BAD_RULES_VALUES."""
    cased = {(other.get("scenario", "battle"), key) for other, key, _, _ in BAD_RULES_VALUES}
    wanted = {(name, f.name) for name, game in SCENARIOS.items() for f in dataclasses.fields(game.Rules)}
    assert wanted <= cased


def test_flat_scenario_keys_of_earlier_versions_still_set_their_rules():
    """`spread_radius=`, `reward_win=` (the keys before `rules`) set rules.radius and rules.reward_win, and win over
    a `rules` entry; another scenario's flat keys (every old run config holds them) are dropped."""
    assert load_task("spread_3", spread_radius=0.4, rules={"radius": 0.3}).rules.radius == 0.4
    assert load_task("spread_3", spread_progress_weight=2, reward_win=5.0).rules.progress_weight == 2.0
    battle = load_task("arena_3v3", reward_win=100, spread_radius=1.0, spread_claim_bonus=None)
    assert battle.rules.reward_win == 100.0 and battle.rules.reward_kill == 10.0
    assert load_task("spread_3", spread_radius=None).rules == load_task("spread_3").rules


def test_task_values_are_checked_when_loaded_not_at_reset():
    """The reported failures: a NaN reward scale, bad probabilities (a numpy error at reset) and an obstacle
    without size (a KeyError at build) are ValueErrors from load_task, before any env exists."""
    with pytest.raises(ValueError, match="'rules.reward_scale'"):
        load_task("arena_5v5", reward_scale=NAN)
    with pytest.raises(ValueError, match="'unit_probs' must sum to 1"):
        load_task("arena_hetero_5v5", unit_probs=[0.5, 0.5, 0.5, 0.0, 0.0])
    with pytest.raises(ValueError, match=re.escape("'obstacles' entry 1 lacks ['size']")):
        load_task("arena_5v5", obstacles=[OBSTACLE, {"kind": "cylinder", "x": 1.0, "y": 1.0}])


def test_task_spec_accepts_values_on_the_edges_of_their_ranges():
    task = TaskSpec(fov_deg=360.0, sight_radius=None, spawn_jitter=0.0, lidar_rays=0,
                    rules={"reward_kill": 0.0, "reward_win": 0},
                    unit_pool=("scout", "tank", "medic"), unit_probs=(0.1, 0.2, 0.7),  # sums to 1 + 2e-16
                    obstacles=({"kind": "cylinder", "x": 3, "y": -2, "size": [0.3]},), substeps=np.int64(2))
    env = VecEnv(task, 1, 1, seed=0)
    env.reset(0)
    assert np.isfinite(env.step(np.zeros((1, 5, 2)), np.zeros((1, 5), int))[1]).all()


# ------------------------------------------------------------- VecEnv sizes (item 7)
@pytest.mark.parametrize("num_envs", [2.5, 0, -1, True, 1e9, 10**9, "2", None])
def test_vec_env_refuses_a_num_envs_that_is_not_an_integer_in_range(num_envs):
    """2.5 used to end in a pybind TypeError dump and 10**9 in std::bad_alloc."""
    with pytest.raises(ValueError, match=re.escape(f"num_envs must be an integer in [1, 65536] (arenas; the bound "
                                                   f"keeps memory sane), got {num_envs!r}")):
        VecEnv(load_task("arena_3v3"), num_envs, 1)


@pytest.mark.parametrize("nthread", [-1, 2.5, 10**6, False])
def test_vec_env_refuses_a_thread_count_that_is_not_an_integer_in_range(nthread):
    with pytest.raises(ValueError, match=re.escape(f"nthread must be an integer in [0, 1024] (mujoco.batch threads; "
                                                   f"0 = all cores), got {nthread!r}")):
        VecEnv(load_task("arena_3v3"), 2, nthread)


def test_vec_env_takes_numpy_integer_sizes():
    env = VecEnv(load_task("arena_3v3"), np.int64(2), np.int32(1))
    assert type(env.num_envs) is int and env.num_envs == 2 and env.world.batch.nthread == 1


# ---------------------------------------------------------------- lifetime (item 8)
def test_dropped_parallel_envs_are_freed():
    """Asking for the spaces used to pin every env in a functools.cache (15 of 15 stayed alive, +30 MiB)."""
    task = load_task("arena_3v3")
    refs = []
    for _ in range(50):
        env = ArenaParallelEnv(task, nthread=1)
        assert env.observation_space("agent_0") is env.observation_space("agent_1")  # PettingZoo: the same space
        assert env.action_space("agent_2") is env.action_space("agent_0")
        refs.append(weakref.ref(env))
        del env
    gc.collect()
    assert sum(r() is not None for r in refs) == 0


# ------------------------------------------------------ non-editable install (item 10)
def test_pyproject_lists_every_package_on_disk_and_maps_the_data_folders():
    """pyproject.toml lists its packages (packages.find cannot map tasks/ and assets/ into hgap_mj); a subpackage
    missing from the list would be missing from the wheel."""
    config = tomllib.loads((REPO / "pyproject.toml").read_text())["tool"]["setuptools"]
    on_disk = {p for p in setuptools.find_namespace_packages(str(REPO), include=["hgap_mj*", "train*", "viz*"])
               if "__pycache__" not in p}
    data = {"hgap_mj.tasks": "tasks", "hgap_mj.assets": "assets"}
    listed, expected = set(config["packages"]), on_disk | set(data)
    assert listed == expected, (f"[tool.setuptools] packages in pyproject.toml: add {sorted(expected - listed)}, "
                                f"drop {sorted(listed - expected)}")
    assert config["package-dir"] == data


def _run(args: list[str], cwd: Path, env: dict[str, str] | None = None) -> str:
    """stdout of `python *args`, which must succeed."""
    out = subprocess.run([sys.executable, *args], cwd=cwd, env=env, capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stderr[-3000:]
    return out.stdout


def test_a_wheel_ships_its_presets_assets_and_hydra_configs_and_runs_from_elsewhere(tmp_path):
    """Build the wheel from a copy of the checkout, unpack it as pip would, and use it from a folder outside the
    checkout: the presets, the MJCF and the Hydra configs all come from the wheel."""
    src, site, elsewhere = tmp_path / "src", tmp_path / "site", tmp_path / "elsewhere"
    for name in ("hgap_mj", "train", "viz", "tasks", "assets"):
        shutil.copytree(REPO / name, src / name, ignore=shutil.ignore_patterns("__pycache__"))
    for name in ("pyproject.toml", "README.md"):
        shutil.copy(REPO / name, src / name)
    build = "import sys; from setuptools import build_meta; print(build_meta.build_wheel(sys.argv[1]))"
    wheel = zipfile.ZipFile(tmp_path / _run(["-c", build, str(tmp_path)], src).split()[-1])
    names = set(wheel.namelist())
    assert {"hgap_mj/assets/robot.xml", "hgap_mj/assets/arena.xml", "train/conf/mappo.yaml",
            "train/conf/evaluate.yaml"} <= names
    assert {f"hgap_mj/tasks/{t}.yaml" for t in hgap_mj.list_tasks()} <= names
    wheel.extractall(site)
    elsewhere.mkdir()
    env = {**os.environ, "PYTHONPATH": str(site), "OMP_NUM_THREADS": "1"}  # the wheel before the editable install
    probe = ("import hgap_mj; from hgap_mj.env.task import TASKS_DIR; from hgap_mj.sim.builder import ASSETS; "
             "hgap_mj.make_env('arena_5v5_obstacles').reset(seed=0); "
             "print(hgap_mj.__file__, TASKS_DIR, ASSETS, *hgap_mj.list_tasks())")
    file, tasks_dir, assets, *tasks = _run(["-c", probe], elsewhere, env).split()
    assert Path(file).parent == Path(tasks_dir).parent == Path(assets).parent == site / "hgap_mj"
    assert tasks == hgap_mj.list_tasks()
    config = _run(["-m", "train.mappo", "--cfg", "job", "task=arena_5v5_obstacles"], elsewhere, env)
    assert "name: arena_5v5_obstacles" in config and "total_steps:" in config
