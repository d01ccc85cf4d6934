"""VecEnv: B arenas of one task in batched arrays — the training path.

Shapes: B arenas, N learners, E opponents, R = N + E robots, L landmarks, M = R - 1 + L entity slots per agent
(allies N-1 first, then enemies, then landmarks). Dead learners keep their slot and are flagged in `alive`.
Each arena auto-resets when its episode ends; the last observation is kept in `info["final_obs"]`.
The task's scenario (`hgap_mj.env.scenarios`) owns the game: its state (battle's health and cooldowns, spread's
landmarks), its extra entity rows, what engaging means, the reward, termination and its built-in controller.

The env's arrays live where its world's readouts do (`hgap_mj.arrays`): numpy arrays from a world that returns
numpy (both backends today: the Warp world mirrors its state on the host), torch tensors on their device from one
that returns tensors, whose observations then never visit the host. Resets and the random draws stay on the host
(a numpy Generator), and so does `get_state()`.
"""

from __future__ import annotations

import numbers
from typing import Any

import numpy as np

from hgap_mj.arrays import copy, device, host, namespace
from hgap_mj.env.engagement import UnitStats
from hgap_mj.env.opponents import TeamView, random_policy, static_policy
from hgap_mj.env.scenarios import make_scenario
from hgap_mj.env.sensing import (
    ENTITY_FEATURES, OWN_FEATURES, YAW_RATE_SCALE, SPEED_SCALE, body_frame, entity_rows, lidar_directions,
    pair_geometry, visibility,
)
from hgap_mj.env.spawns import draw_layout
from hgap_mj.env.task import TaskSpec
from hgap_mj.sim import UNIT_NAMES, get_unit, make_world

Obs = dict[str, np.ndarray]

# About 80 KB per arena (arena_8v9 after reset, measured): 65536 arenas take ~5 GB and minutes per step on a
# CPU, so a larger count is a typo (num_envs=1e9 would die in std::bad_alloc), not a configuration.
MAX_NUM_ENVS = 65536
MAX_THREADS = 1024  # mujoco.batch takes any count; more threads than this is a typo, not a machine
_REAL_KINDS = "iuf"  # numpy dtype kinds of real numbers: bool, complex, str and object are refused


def _check_count(key: str, value: Any, low: int, high: int, meaning: str) -> int:
    """`value` as an int after checking it is an integer (not a bool) in [low, high]."""
    if not isinstance(value, numbers.Integral) or isinstance(value, bool) or not low <= value <= high:
        raise ValueError(f"{key} must be an integer in [{low}, {high}] ({meaning}), got {value!r}")
    return int(value)


def _example(values: np.ndarray, bad: np.ndarray | None = None) -> str:
    """The first offending entry of `values` (where `bad`; by default the first that is not a real number) and
    the dtype, for error messages."""
    flat = values.ravel().tolist() if bad is None else values[bad].tolist()  # Python scalars read plainly
    culprits = [v for v in flat if bad is not None or isinstance(v, bool) or not isinstance(v, numbers.Real)]
    return f"{culprits[0]!r} (dtype {values.dtype})" if culprits else f"dtype {values.dtype}"


def _is_tensor(x: Any) -> bool:
    return not isinstance(x, np.ndarray) and hasattr(x, "detach")


def check_move(move: Any, name: str = "move") -> np.ndarray:
    """`move` as float64 after checking it holds finite real numbers in [-1, 1] (any shape). A torch tensor is
    checked on its device and returned as one.

    Raises:
        ValueError: naming `name`, the problem, an offending value and the allowed range.
    """
    if _is_tensor(move):
        import torch

        if move.dtype.is_floating_point or not (move.dtype.is_complex or move.dtype == torch.bool):
            values = move.to(torch.float64)
            if bool((values.isfinite() & (values.abs() <= 1.0 + 1e-6)).all()):
                return values
        move = host(move)  # the checks below name the problem
    values = np.asarray(move)
    if values.dtype.kind not in _REAL_KINDS:
        raise ValueError(f"{name} must hold real numbers in [-1, 1], got {_example(values)}")
    values = values.astype(np.float64)
    if not np.isfinite(values).all():
        raise ValueError(f"{name} contains NaN or inf; wheel commands must be finite numbers in [-1, 1]")
    if np.abs(values).max(initial=0.0) > 1.0 + 1e-6:
        raise ValueError(f"{name} must lie in [-1, 1] (got max |move| {np.abs(values).max():.4g}); clip policy outputs")
    return values


def check_engage(engage: Any, num_entities: int, name: str = "engage") -> np.ndarray:
    """`engage` as int64 after checking it holds integers (integral floats too) in [0, num_entities] (any shape).
    A torch tensor is checked on its device and returned as one.

    Raises:
        ValueError: naming `name`, the problem, an offending value and the allowed range.
    """
    if _is_tensor(engage):
        import torch

        if engage.dtype.is_floating_point or not (engage.dtype.is_complex or engage.dtype == torch.bool):
            integral = engage == engage.round() if engage.dtype.is_floating_point else True
            if bool(((engage >= 0) & (engage <= num_entities) & integral).all()):
                return engage.to(torch.int64)
        engage = host(engage)  # the checks below name the problem
    values = np.asarray(engage)
    allowed = f"integers in [0, {num_entities}] (0 = none, j+1 = entity row j)"
    if values.dtype.kind not in _REAL_KINDS:
        raise ValueError(f"{name} must hold {allowed}, got {_example(values)}")
    if values.dtype.kind == "f":
        fractional = ~np.isfinite(values) | (values != np.round(values))
        if fractional.any():
            raise ValueError(f"{name} must hold {allowed}, got {_example(values, fractional)}")
    if values.min(initial=0) < 0 or values.max(initial=0) > num_entities:
        raise ValueError(f"{name} must lie in [0, {num_entities}] (0 = none, j+1 = entity row j), "
                         f"got {values.min()}..{values.max()}")
    return values.astype(np.int64)


class VecEnv:
    """B arenas of one task.

    Args:
        task: the task spec.
        num_envs: B.
        nthread: mujoco.batch threads (0: all cores).
        seed: seed for spawns, unit mixes and opponent noise (reset(seed) reseeds).

    Raises:
        ValueError: num_envs not an integer in [1, MAX_NUM_ENVS], or nthread not one in [0, MAX_THREADS].
    """

    def __init__(self, task: TaskSpec, num_envs: int, nthread: int = 0, seed: int | None = None):
        self.task = task
        self.num_envs = B = _check_count("num_envs", num_envs, 1, MAX_NUM_ENVS, "arenas; the bound keeps memory sane")
        nthread = _check_count("nthread", nthread, 0, MAX_THREADS, "mujoco.batch threads; 0 = all cores")
        self.num_agents = N = task.num_agents
        self.num_opponents = E = task.num_opponents
        self.num_robots = R = N + E
        self.num_landmarks = L = task.num_landmarks
        self.num_entities = R - 1 + L
        self.world = make_world(task.build_arena(), B, task.physics, nthread, task.sim.backend, task.sim.device)
        poses = self.world.robot_poses()
        self.xp, self.device = namespace(poses), device(poses)  # where the env's arrays live: with the world's
        self.team = self.world.team
        # entity slots of every robot: its own team (minus itself) first, then the other team
        self.slots = np.array(
            [[j for j in range(R) if j != i and self.team[j] == self.team[i]]
             + [j for j in range(R) if self.team[j] != self.team[i]] for i in range(R)], dtype=np.int64
        ).reshape(R, R - 1)
        pairs = np.array([(i, j) for i in range(R) for j in range(i + 1, R)], dtype=np.int64).reshape(-1, 2)
        self.pair_rows = self.put(pairs[:, 0]), self.put(pairs[:, 1])  # put once: sight queries copy no indices
        self._learner_slots = self.put(np.arange(N)[:, None]), self.put(self.slots[:N])
        self.slot_index = self.put(self.slots)
        self._lidar_dirs = self.put(lidar_directions(task.lidar_rays))
        self._lidar_robots = self.put(np.arange(N).repeat(task.lidar_rays))  # (N·rays,) the robot of each ray
        self._rng = np.random.default_rng(seed)
        units = np.array([[UNIT_NAMES.index(u) for u in (*task.learner_units, *task.opponent_units)]] * B)
        self.units = self.put(units)
        self.stats = self._stats(units)
        self.steps = self.put(np.zeros(B, dtype=np.int64))
        self.episode_return = self.put(np.zeros(B))
        self._obs: Obs | None = None
        self.scenario = make_scenario(self)  # the game: its state, rows, engage rule, reward and ends

    def put(self, x: Any) -> Any:
        """`x` (a numpy array or a tensor) as an array of this env's kind, on its device."""
        return host(x) if self.xp is np else self.xp.asarray(x, device=self.device)

    # ------------------------------------------------------------ properties
    @property
    def alive(self) -> np.ndarray:
        """(B, R) bool."""
        return ~self.world.disabled_xp

    @property
    def rng(self) -> np.random.Generator:
        """The host random generator of spawns, unit mixes and built-in controllers (`reset(seed)` reseeds it)."""
        return self._rng

    @property
    def health(self) -> np.ndarray:
        """(B, R) health points of every robot: the scenario's (battle: its state, writable in place)."""
        return self.scenario.health_points()

    def feature_names(self) -> dict[str, list[str]]:
        """Column names of `own` and `entities`."""
        lidar = [f"lidar_{k}" for k in range(self.task.lidar_rays)]
        return {"own": [*OWN_FEATURES, *lidar], "entities": list(ENTITY_FEATURES)}

    @property
    def own_dim(self) -> int:
        return len(OWN_FEATURES) + self.task.lidar_rays

    @property
    def entity_dim(self) -> int:
        return len(ENTITY_FEATURES)

    def robot_poses(self) -> np.ndarray:
        """(B, R, 3) x, y, yaw of every robot, learners first."""
        return self.put(self.world.robot_poses())

    def _stats(self, units: np.ndarray) -> UnitStats:
        """The UnitStats of unit types `units` (B, R), a host array, as arrays of this env's kind."""
        table = [get_unit(n) for n in UNIT_NAMES]

        def col(attr: str) -> np.ndarray:
            return np.array([getattr(u, attr) for u in table], dtype=float)[units]

        sight = col("sight_radius") if self.task.sight_radius is None else np.full(units.shape, self.task.sight_radius)
        fov = col("fov") if self.task.fov_deg is None else np.full(units.shape, np.radians(self.task.fov_deg))
        return UnitStats(*map(self.put, (col("health"), col("weapon_range"), col("damage"), col("cooldown"),
                                          col("firing_arc"), sight, fov, col("heals").astype(bool))))

    # ----------------------------------------------------------------- reset
    def reset(self, seed: int | None = None) -> tuple[Obs, dict[str, Any]]:
        """Reset every arena. Returns obs and an (empty) info dict."""
        if seed is not None:
            self._rng = np.random.default_rng(seed)
        self._reset_arenas(np.arange(self.num_envs))
        return self.observe(), {}

    def reset_to(self, poses: np.ndarray) -> Obs:
        """Place every arena's robots at `poses` (B, R, 3) at rest with full health: hand-made scenes for tests and demos."""
        self._reset_arenas(np.arange(self.num_envs), np.asarray(poses, dtype=np.float64))
        return self.observe()

    def _reset_arenas(self, ids: np.ndarray, poses: np.ndarray | None = None) -> None:
        if ids.size == 0:
            return
        task, rng, at = self.task, self._rng, self.put(ids)
        if task.unit_pool:
            probs = np.asarray(task.unit_probs) if task.unit_probs else None
            pool = np.array([UNIT_NAMES.index(u) for u in task.unit_pool])
            units = rng.choice(pool, size=(len(ids), self.num_robots), p=probs)
            self.world.set_units(ids, units)
            self.units[at] = self.put(units)
            fresh = self._stats(units)
            for f in fresh.__dataclass_fields__:
                getattr(self.stats, f)[at] = getattr(fresh, f)
        if poses is None:
            poses = np.stack([draw_layout(task, rng) for _ in ids])
        self.world.reset(ids, poses)
        self.steps[at] = 0
        self.episode_return[at] = 0.0
        self.scenario.reset(ids, poses, rng)

    # ----------------------------------------------------------------- state
    _ARRAYS = ("steps", "episode_return", "units")
    # env state keys of earlier versions, before the scenario owned them: renamed on load (None: dropped)
    _LEGACY_STATE = {"health": "scenario/health", "cooldown_left": "scenario/cooldown_left",
                     "_credited": "scenario/credited", "_rally": "scenario/rally", "held_move": "scenario/held_move",
                     "held_engage": None}

    def get_state(self) -> dict[str, Any]:
        """Everything that determines the future of every arena, as numpy arrays and plain data.

        The physics state rows, wrecks and unit types (``BatchedWorld.get_state``), the env arrays (step counts,
        returns, units), the scenario's per-arena arrays (``scenario/<name>``: battle's health, cooldowns, credited
        damage, rally points and held opponent moves; spread's landmarks) and the RNG state. ``set_state`` of it on
        an env of the same task and size continues bit-identically: training carries running episodes across
        iterations with it.
        """
        assert self._obs is not None, "call reset() before get_state()"
        state: dict[str, Any] = {f"world/{k}": v for k, v in self.world.get_state().items()}
        state.update({k: host(copy(getattr(self, k))) for k in self._ARRAYS})
        state["rng"] = self._rng.bit_generator.state
        state.update({f"scenario/{k}": host(copy(getattr(self.scenario, k))) for k in self.scenario.state_keys})
        return state

    def set_state(self, state: dict[str, Any]) -> Obs:
        """Restores a ``get_state()`` and returns the observation of the restored state (a state saved before the
        scenario owned its arrays loads too).

        Raises:
            ValueError: If the state does not fit this env (a key is missing, or a shape differs).
        """
        state = dict(state)
        for old, new in self._LEGACY_STATE.items():
            if old in state:
                value = state.pop(old)
                if new is not None and new.removeprefix("scenario/") in self.scenario.state_keys:
                    state.setdefault(new, value)
        scenario_keys = [f"scenario/{k}" for k in self.scenario.state_keys]
        missing = [k for k in (*self._ARRAYS, "rng", *scenario_keys) if k not in state]
        if missing:
            raise ValueError(f"env state lacks {missing}; pass what VecEnv.get_state() returned")
        for k in (*self._ARRAYS, *scenario_keys):
            expected = tuple(getattr(self.scenario if k.startswith("scenario/") else self,
                                     k.removeprefix("scenario/")).shape)
            if np.shape(state[k]) != expected:
                raise ValueError(f"env state {k!r}: expected shape {expected} (this env), got {np.shape(state[k])}")
        self.world.set_state({k.removeprefix("world/"): v for k, v in state.items() if k.startswith("world/")})
        for k in self._ARRAYS:
            setattr(self, k, self.put(np.array(state[k], dtype=host(getattr(self, k)).dtype)))
        for k in self.scenario.state_keys:
            now = host(getattr(self.scenario, k))
            setattr(self.scenario, k, self.put(np.array(state[f"scenario/{k}"], dtype=now.dtype)))
        self.stats = self._stats(host(self.units))
        rng = np.random.default_rng()
        rng.bit_generator.state = state["rng"]
        self._rng = rng
        return self.observe()

    # ----------------------------------------------------------- observation
    def _line_of_sight(self, arenas: np.ndarray | slice) -> np.ndarray:
        """(n, R, R) symmetric clear-line matrix from one batched ray query (every pair: rays are cheap next to the
        bookkeeping it would take to skip the pairs out of sight)."""
        xp, (i, j) = self.xp, self.pair_rows
        ok = self.world.line_of_sight(i, j, None if isinstance(arenas, slice) else host(arenas))
        clear = xp.ones((ok.shape[0], self.num_robots, self.num_robots), dtype=xp.bool, device=self.device)
        clear[:, i, j] = ok
        clear[:, j, i] = ok
        return clear

    def _lidar(self, arenas: np.ndarray | slice, poses: np.ndarray) -> np.ndarray:
        """(n, N, rays) normalised range readings (1 = nothing within lidar_range)."""
        xp, n, N, K = self.xp, poses.shape[0], self.num_agents, self.task.lidar_rays
        angles = poses[:, :N, 2:3] + self._lidar_dirs  # (n, N, K)
        vec = xp.stack([xp.cos(angles), xp.sin(angles), xp.zeros_like(angles)], axis=-1) * self.task.lidar_range
        robots = xp.broadcast_to(self._lidar_robots, (n, N * K))
        dist = self.world.ray_from_robots(robots, xp.reshape(vec, (n, -1, 3)),
                                          None if isinstance(arenas, slice) else host(arenas))
        dist = xp.where(dist < 0, 1.0, xp.clip(dist, None, 1.0))
        return xp.reshape(dist, (n, N, K))

    def observe(self, arenas: np.ndarray | None = None) -> Obs:
        """Sense, and build every learner's observation and the engage masks of all robots, from the current state;
        it becomes the last observation, which is returned.

        With `arenas` (indices), only those are observed again (after their reset) and written into the last
        observation; the other arenas keep theirs."""
        if arenas is None:
            self._obs, self._seen, self._mask, self._health_frac, self._state_rows, self._poses = \
                self._observe(slice(None))
            return self._obs
        assert self._obs is not None, "observe(arenas) updates the last observation: call observe() first"
        arenas = self.put(arenas)
        obs, seen, mask, health_frac, state_rows, poses = self._observe(arenas)
        for k, v in obs.items():
            self._obs[k][arenas] = v
        self._seen[arenas], self._mask[arenas], self._health_frac[arenas] = seen, mask, health_frac
        self._state_rows[arenas], self._poses[arenas] = state_rows, poses
        return self._obs

    def _observe(self, arenas: np.ndarray | slice) -> tuple[Obs, np.ndarray, np.ndarray, np.ndarray, np.ndarray,
                                                          np.ndarray]:
        """The observation of some arenas, and the robots' sensing, engage masks, health fractions, true entity
        rows and poses that the built-in controllers and `state()` read."""
        task, xp, dev, N, R = self.task, self.xp, self.device, self.num_agents, self.num_robots
        poses = self.world.robot_poses()[arenas]
        vel = self.world.robot_velocities()[arenas]
        alive = self.alive[arenas]
        stats, units = self.stats.take(arenas), self.units[arenas]
        clear = self._line_of_sight(arenas)
        pairs = pair_geometry(poses)
        seen = visibility(pairs, alive, stats.sight, stats.fov, clear)
        if task.opponent_full_info:
            seen[:, N:] = alive[:, N:, None]
            seen[:, xp.arange(N, R, device=dev), xp.arange(N, R, device=dev)] = False
        health_frac = self.scenario.health_fraction(arenas, stats)
        cool_frac = self.scenario.cooldown_fraction(arenas, stats)
        learners, slots = self._learner_slots
        rows = entity_rows(poses, vel, health_frac, cool_frac, self.team, units, alive, stats.sight,
                           learners[:, 0], slots)
        sensed = seen[:, learners, slots]  # (n, N, R - 1)
        landmark_seen = xp.zeros((poses.shape[0], N, self.num_landmarks), dtype=xp.bool, device=dev)
        landmarks = self.scenario.landmark_rows(arenas, poses, vel, alive, stats)
        if landmarks is not None:
            points, landmark_seen = landmarks
            rows = xp.concat([rows, points], axis=2)
            sensed = xp.concat([sensed, landmark_seen], axis=2)  # (n, N, M)
        mask = self.scenario.engage_mask(arenas, poses, pairs, alive, seen, clear, landmark_seen)
        own_v = body_frame(poses[:, :N], vel[:, :N, None, :2])[:, :, 0] / SPEED_SCALE
        own = xp.concat([
            health_frac[:, :N, None], cool_frac[:, :N, None], own_v, vel[:, :N, 2:3] / YAW_RATE_SCALE,
            xp.sin(poses[:, :N, 2:3]), xp.cos(poses[:, :N, 2:3]),
            poses[:, :N, 0:1] / (task.arena_width / 2), poses[:, :N, 1:2] / (task.arena_height / 2),
            xp.eye(len(UNIT_NAMES), dtype=poses.dtype, device=dev)[units[:, :N]],
            stats.weapon_range[:, :N, None] / 3.0, stats.sight[:, :N, None] / 5.0,
        ], axis=-1)
        if task.lidar_rays:
            own = xp.concat([own, self._lidar(arenas, poses)], axis=-1)
        own = own * alive[:, :N, None]
        obs = {
            "own": xp.astype(own, xp.float32),
            "entities": rows * sensed[..., None],
            "entity_mask": sensed,
            "engage_mask": copy(mask[:, :N]),  # the caller may write into it; the rules read self._mask
            "alive": copy(alive[:, :N]),
        }
        return obs, seen, mask, health_frac, rows, poses

    def state(self) -> dict[str, np.ndarray]:
        """Agent-specific global state for a centralised critic: each agent's own features and the true,
        unmasked rows of every entity, (B, N, d_own) and (B, N, M, d_ent), plus `flat` (B, N, d_state)."""
        assert self._obs is not None, "call reset() first"
        xp, own, ents = self.xp, self._obs["own"], self._state_rows
        flat = xp.concat([own, xp.reshape(ents, (*ents.shape[:2], -1))], axis=-1)
        return {"own": own, "entities": ents,
                "entity_mask": xp.ones(tuple(ents.shape[:3]), dtype=xp.bool, device=self.device), "flat": flat}

    # ------------------------------------------------------------------ step
    def _check_actions(self, move: np.ndarray, engage: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        B, N = self.num_envs, self.num_agents
        move, engage = (a if _is_tensor(a) else np.asarray(a) for a in (move, engage))
        if tuple(move.shape) != (B, N, 2):
            raise ValueError(f"move: expected shape {(B, N, 2)} (arenas, agents, wheels), got {tuple(move.shape)}")
        if tuple(engage.shape) != (B, N):
            raise ValueError(f"engage: expected shape {(B, N)} (arenas, agents), got {tuple(engage.shape)}")
        return self.put(check_move(move)), self.put(check_engage(engage, self.num_entities))

    def opponent_actions(self) -> tuple[np.ndarray, np.ndarray]:
        """The opponents' moves (B, E, 2) and engagements (B, E) for this step."""
        if not self.num_opponents:
            xp, dev = self.xp, self.device
            return (xp.zeros((self.num_envs, 0, 2), dtype=xp.float64, device=dev),
                    xp.zeros((self.num_envs, 0), dtype=xp.int64, device=dev))
        return self.team_actions(1, self.task.opponent, hold=True)

    def team_actions(self, team: int, controller: str = "scripted", hold: bool = False) -> tuple[np.ndarray, np.ndarray]:
        """Built-in controller actions for one team's robots (team 0 = learners), from the last observation:
        "scripted" is the scenario's controller (the battle AI; the greedy spread baseline); `hold`: they are this
        step's opponent actions."""
        if self._obs is None:
            raise RuntimeError("call reset() before asking for built-in controller actions")
        if team not in (0, 1) or controller not in ("scripted", "random", "static"):
            raise ValueError(f"team must be 0 or 1 and controller scripted|random|static, got {team}, {controller!r}")
        N, R = self.num_agents, self.num_robots
        members = np.arange(N) if team == 0 else np.arange(N, R)
        at = self.put(members)
        view = TeamView(
            members=members, poses=self._poses, alive=self.alive, health_frac=self._health_frac,
            known=self._seen[:, at], mask=self._mask[:, at], slots=self.slots[members],
            enemy=self.team != team, heals=self.stats.heals[:, at],
            weapon_range=self.stats.weapon_range[:, at], rally=self.scenario.rally_point(team),
        )
        if controller == "static":
            return static_policy(view, self._rng)
        if controller == "random":
            return random_policy(view, self._rng)
        return self.scenario.scripted(view, hold)

    def step(self, move: np.ndarray, engage: np.ndarray) -> tuple[Obs, np.ndarray, np.ndarray, np.ndarray, dict]:
        """Advance every arena by one control step.

        Args:
            move: (B, N, 2) wheel commands in [-1, 1] (fraction of each unit's top wheel speed).
            engage: (B, N) ints in [0, M]: 0 none, j+1 engages entity row j. Forbidden ones are ignored and counted.

        Returns:
            obs, reward (B, N), terminated (B, N), truncated (B, N), info. Ended arenas are already reset;
            `info["final_obs"]` holds their last observation and `info["episode_done"]` (B,) marks them.

        Raises:
            ValueError: bad shapes, NaN/inf or out-of-range moves, engage indices out of range; the state is unchanged.
        """
        assert self._obs is not None, "call reset() before step()"
        move, engage = self._check_actions(move, engage)
        xp, N = self.xp, self.num_agents
        opp_move, opp_engage = self.opponent_actions()
        all_engage = xp.concat([engage, opp_engage], axis=1)
        alive_before = self.alive
        fired, invalid, target = self.scenario.act(all_engage, self._mask)
        faulted = self.put(self.world.step(xp.concat([move, opp_move], axis=1)))
        self.steps += 1
        alive = self.alive
        reward, ended, won, extra = self.scenario.outcome(alive_before)
        reward = xp.where(faulted, 0.0, reward)
        self.episode_return += reward
        terminated = ended & ~faulted
        truncated = ((self.steps >= self.task.episode_limit) | faulted) & ~terminated
        done = terminated | truncated
        info: dict[str, Any] = {
            "invalid_engagements": xp.astype(invalid[:, :N], xp.int64),
            "engaged": copy(fired[:, :N]),
            # every robot's engagement this step, opponents too: the robot index engaged, -1 for none
            "engage_target": target,
            "physics_faults": faulted,
            "episode_done": done,
            "battle_won": won & done,
            "dead_allies": xp.sum(xp.astype(~alive[:, :N], xp.int64), axis=1),
            "dead_enemies": xp.sum(xp.astype(~alive[:, N:], xp.int64), axis=1),
            "episode_return": copy(self.episode_return),
            "episode_length": copy(self.steps),
            **extra,
        }
        obs = self.observe()  # state() below reads the new observation
        if bool(xp.any(done)):
            ids = np.flatnonzero(host(done))
            info["final_obs"] = {k: copy(v) for k, v in obs.items()}
            info["final_state"] = {k: copy(v) for k, v in self.state().items()}
            # the ended arenas' last physical state, before the reset overwrites it
            info["final_poses"] = copy(self.put(self.world.robot_poses()))
            info["final_health"] = copy(self.health)
            info["final_alive"] = copy(alive)
            self._reset_arenas(ids)
            obs = self.observe(ids)
        team_reward = xp.astype(xp.broadcast_to(reward[:, None], (self.num_envs, N)), xp.float32)
        return (obs, team_reward, copy(xp.broadcast_to(terminated[:, None], (self.num_envs, N))),
                copy(xp.broadcast_to(truncated[:, None], (self.num_envs, N))), info)
