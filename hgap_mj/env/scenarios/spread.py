"""Spread: N learners cover N landmarks in a walled arena with obstacles (cooperative navigation, as VMAS/MPE
`simple_spread`), with claims.

Landmarks are points at sensor height, not bodies: robots drive through them, walls and obstacles hide them.
The engage action claims a landmark: only landmark rows are valid targets, and only sensed ones. Per step the
team reward is the sum of five named, weighted terms (weights are `task.rules` keys, `SpreadRules`):

* distance: minus `distance_weight` × the sum over landmarks of the distance to the nearest robot (m);
* collision: minus `collision_penalty` × the robot pairs in contact (MuJoCo contact sensors);
* claim: plus `claim_bonus` × the claimers within `radius` of the landmark they claim;
* conflict: minus `conflict_penalty` × the claims of a landmark beyond its first claimer;
* progress: plus `progress_weight` × the decrease of that distance sum over the step (m). It is
  potential-based shaping (Ng et al., 1999, with the distance sum as potential), so it adds no new optimum,
  but it gives each step's move a signal of its own, where the distance term's lies in the critic's values.

There is no win: episodes end at `episode_limit`. `info["coverage"]` is the fraction of landmarks with a robot
within `radius`. The scenario owns the landmarks: their positions, their entity rows and who senses them.
"""

from __future__ import annotations

import dataclasses
from typing import TYPE_CHECKING, Any

import numpy as np

from hgap_mj.arrays import add_at, copy, host, put_along_axis
from hgap_mj.env.engagement import UnitStats
from hgap_mj.env.opponents import TeamView, steer
from hgap_mj.env.scenarios.base import Arena, Scenario, check_rules
from hgap_mj.env.sensing import PairGeometry, point_rows, point_visibility
from hgap_mj.env.spawns import SCATTER_CLEARANCE, scatter_points
from hgap_mj.sim import SIGHT_HEIGHT, UNIT_NAMES, get_unit

if TYPE_CHECKING:
    from hgap_mj.env.task import TaskSpec

REWARD_TERMS = ("distance", "collision", "claim", "conflict", "progress")
"""Names of the reward terms; `info["reward/<name>"]` (B,) holds each one's weighted contribution."""
LANDMARK_CLEARANCE = SCATTER_CLEARANCE  # metres from a landmark to walls and obstacles: a robot fits on it
CONTACT_SLACK = 0.01  # metres: two robots in contact have centres at most their radii plus this apart


@dataclasses.dataclass(frozen=True)
class SpreadRules:
    """Spread's task keys (`task.rules.<key>`); the weights' signs are fixed by their terms, so a negative weight is
    a mistake.

    Attributes:
        radius: a landmark is covered (and a claimer is on it) within this many metres of a robot.
        distance_weight: reward per step is minus this times the sum over landmarks of the distance (metres) to
            the nearest robot.
        collision_penalty: reward per step lost per pair of robots in contact.
        claim_bonus: reward per step per robot that claims (engages) a landmark it is on.
        conflict_penalty: reward per step lost per claim of a landmark beyond its first claimer.
        progress_weight: reward per step is plus this times the decrease of that distance sum over the step
            (potential-based shaping). 100 = 1 / (1 - 0.99): the distance term's discounted sum over a standstill,
            so each step pays what its move changes in that sum.
    """

    radius: float = 0.25
    distance_weight: float = 1.0
    collision_penalty: float = 1.0
    claim_bonus: float = 0.5
    conflict_penalty: float = 0.5
    progress_weight: float = 100.0

    def __post_init__(self) -> None:
        check_rules(self, {
            "radius": (lambda v: v > 0, "a finite number > 0 (metres)"),
            "distance_weight": (lambda v: v >= 0, "a finite number >= 0 (reward per metre)"),
            "collision_penalty": (lambda v: v >= 0, "a finite number >= 0 (reward per colliding pair)"),
            "claim_bonus": (lambda v: v >= 0, "a finite number >= 0 (reward per claimer on its landmark)"),
            "conflict_penalty": (lambda v: v >= 0, "a finite number >= 0 (reward per surplus claimer)"),
            "progress_weight": (lambda v: v >= 0, "a finite number >= 0 (reward per metre of progress)"),
        })


def _ray_ids(arenas: np.ndarray | slice) -> np.ndarray | None:
    return None if isinstance(arenas, slice) else host(arenas)


class Spread(Scenario):
    """Cooperative navigation with landmark claims; see the module docstring for the reward."""

    name = "spread"
    Rules = SpreadRules
    legacy_keys = {f"spread_{f.name}": f.name for f in dataclasses.fields(SpreadRules)}
    has_opponents = False
    robot_contacts = True
    has_wins = False
    state_keys = ("landmarks", "distance_sum")
    episode_info = ("coverage",)

    @classmethod
    def landmark_count(cls, task: "TaskSpec") -> int:
        """As many landmarks as learners."""
        return task.num_agents

    def __init__(self, env: Arena):
        super().__init__(env)
        self._radius = np.array([get_unit(name).chassis_radius for name in UNIT_NAMES])  # per unit type
        self._claims = env.put(np.full((env.num_envs, env.num_agents), -1))
        self.distance_sum = env.put(np.zeros(env.num_envs))  # (B,) the distance term's sum at the end of the last step

    def reset(self, ids: np.ndarray, poses: np.ndarray, rng: np.random.Generator) -> None:
        """Scatter each arena's landmarks, far enough apart that all of them can be covered at once."""
        env, xp = self.env, self.env.xp
        gap = 2 * self.rules.radius + 0.4  # two of the largest chassis fit on neighbouring landmarks
        points = [scatter_points(env.task, self.num_landmarks, gap, LANDMARK_CLEARANCE, rng) for _ in ids]
        at = env.put(ids)
        self.landmarks[at] = env.put(np.stack(points).reshape(len(ids), self.num_landmarks, 2))
        self.distance_sum[at] = xp.sum(xp.min(self.distances(at), axis=1), axis=1)

    def place_landmarks(self, points: np.ndarray) -> dict[str, np.ndarray]:
        """Put every arena's landmarks at `points` (B, L, 2) and return the new observation: hand-made scenes for
        tests and demos, after `VecEnv.reset_to` (which draws landmarks of its own)."""
        points, xp = np.asarray(host(points), dtype=np.float64), self.env.xp
        if points.shape != tuple(self.landmarks.shape) or not np.isfinite(points).all():
            raise ValueError(f"landmarks must be finite with shape {tuple(self.landmarks.shape)}, got {points.shape}")
        self.landmarks[...] = self.env.put(points)
        self.distance_sum[...] = xp.sum(xp.min(self.distances(), axis=1), axis=1)
        return self.env.observe()

    def landmark_rows(self, arenas: np.ndarray | slice, poses: np.ndarray, vel: np.ndarray, alive: np.ndarray,
                      stats: UnitStats) -> tuple[np.ndarray, np.ndarray]:
        """Landmark rows as static points (`sensing.point_rows`), sensed by sight radius and FOV, then occlusion:
        one batched ray query, cast only for the pairs within sight and FOV (most landmarks are out of sight in
        big arenas)."""
        env, xp, dev, n, N, L = self.env, self.env.xp, self.env.device, poses.shape[0], self.env.num_agents, \
            self.num_landmarks
        landmarks = self.landmarks[arenas]
        rows = xp.astype(point_rows(poses[:, :N], vel[:, :N], landmarks, stats.sight[:, :N]), xp.float32)
        near = xp.reshape(point_visibility(poses[:, :N], alive[:, :N], stats.sight[:, :N], stats.fov[:, :N], landmarks,
                                           xp.ones((n, N, L), dtype=xp.bool, device=dev)), (n, N * L))
        K = int(xp.max(xp.sum(xp.astype(near, xp.int64), axis=1))) if n else 0
        if K == 0:
            return rows, xp.reshape(near, (n, N, L))
        pick = xp.argsort(xp.astype(~near, xp.int8), axis=1, stable=True)[:, :K]  # (n, K) candidates first
        landmark = xp.broadcast_to((pick % L)[..., None], (n, K, 2))
        points = xp.concat([xp.take_along_axis(landmarks, landmark, axis=1),
                            xp.full((n, K, 1), SIGHT_HEIGHT, dtype=landmarks.dtype, device=dev)], axis=-1)
        clear = xp.ones((n, N * L), dtype=xp.bool, device=dev)
        put_along_axis(xp, clear, pick, env.world.line_of_sight_to_points(host(pick // L), points, _ray_ids(arenas)),
                       axis=1)
        return rows, xp.reshape(near & clear, (n, N, L))

    def _first_landmark_column(self) -> int:
        return self.env.num_robots  # column 0 is "none", then R - 1 robot rows, then the landmark rows

    def engage_mask(self, arenas: np.ndarray | slice, poses: np.ndarray, pairs: PairGeometry, alive: np.ndarray,
                    seen: np.ndarray, clear: np.ndarray, landmark_seen: np.ndarray) -> np.ndarray:
        """Claims only: robot columns are never valid, a landmark column is valid while that landmark is sensed."""
        xp, dev, (B, R) = self.env.xp, self.env.device, tuple(alive.shape)
        none = xp.ones((B, R, 1), dtype=xp.bool, device=dev)
        return xp.concat([none, xp.zeros((B, R, R - 1), dtype=xp.bool, device=dev), landmark_seen], axis=-1)

    def act(self, engage: np.ndarray, mask: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Record this step's claims (landmark index per learner, -1 for none); no robot is engaged."""
        xp = self.env.xp
        allowed = xp.take_along_axis(mask, engage[..., None], axis=-1)[..., 0]
        fired = allowed & (engage > 0)
        self._claims = xp.where(fired, engage - self._first_landmark_column(), -1)
        return fired, ~allowed, xp.full(tuple(engage.shape), -1, dtype=xp.int64, device=self.env.device)

    def distances(self, arenas: np.ndarray | slice = slice(None)) -> np.ndarray:
        """(n, N, L) distance (m) from each learner to each landmark of `arenas` (all by default)."""
        xy = self.env.robot_poses()[arenas, : self.env.num_agents, :2]
        return self.env.xp.linalg.vector_norm(xy[:, :, None] - self.landmarks[arenas, None], axis=-1)

    def collisions(self) -> np.ndarray:
        """(B,) robot pairs in contact: both chassis report contact with another robot and they are that close."""
        env, xp = self.env, self.env.xp
        touching = env.put(env.world.robot_contacts()) > 0  # (B, R)
        i, j = env.pair_rows
        xy = env.robot_poses()[..., :2]
        radii = env.put(self._radius[env.world.units])  # (B, R)
        close = xp.linalg.vector_norm(xy[:, i] - xy[:, j], axis=-1) <= radii[:, i] + radii[:, j] + CONTACT_SLACK
        return xp.sum(xp.astype(touching[:, i] & touching[:, j] & close, xp.int64), axis=1)

    def outcome(self, alive_before: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, dict[str, Any]]:
        env, xp, dev = self.env, self.env.xp, self.env.device
        rules, B, L = self.rules, env.num_envs, self.num_landmarks
        dist = self.distances()
        nearest = xp.min(dist, axis=1)  # (B, L)
        claimed = self._claims >= 0
        on_claim = claimed & (xp.take_along_axis(dist, xp.clip(self._claims, 0, None)[..., None], axis=-1)[..., 0]
                              <= rules.radius)
        claimers = xp.zeros((B, L), dtype=xp.int64, device=dev)
        arena = xp.broadcast_to(xp.arange(B, device=dev)[:, None], tuple(self._claims.shape))
        add_at(xp, claimers, (arena[claimed], self._claims[claimed]), xp.astype(claimed[claimed], xp.int64))
        collisions = self.collisions()
        distance_sum = xp.sum(nearest, axis=1)
        progress, self.distance_sum = self.distance_sum - distance_sum, distance_sum

        def real(counts: Any) -> Any:  # float64 in both namespaces (torch would make float x int64 float32)
            return xp.astype(counts, xp.float64)

        terms = {
            "distance": -rules.distance_weight * distance_sum,
            "collision": -rules.collision_penalty * real(collisions),
            "claim": rules.claim_bonus * real(xp.sum(xp.astype(on_claim, xp.int64), axis=1)),
            "conflict": -rules.conflict_penalty * real(xp.sum(xp.clip(claimers - 1, 0, None), axis=1)),
            "progress": rules.progress_weight * progress,
        }
        reward = sum(terms.values())
        info = {
            "coverage": xp.mean(xp.astype(nearest <= rules.radius, xp.float64), axis=1),
            "collisions": collisions,
            "claims": copy(self._claims),
            **{f"reward/{k}": v for k, v in terms.items()},
        }
        return reward, xp.zeros(B, dtype=xp.bool, device=dev), xp.zeros(B, dtype=xp.bool, device=dev), info

    def scripted(self, view: TeamView, hold: bool) -> tuple[np.ndarray, np.ndarray]:
        """A greedy baseline: head for the nearest sensed landmark and claim it once on it; with none in sight,
        turn on the spot to look around."""
        env, xp, dev = self.env, self.env.xp, self.env.device
        members = env.put(view.members)
        dist = self.distances()[:, members]  # (B, K, L)
        seen = view.mask[..., self._first_landmark_column():]
        target = xp.argmin(xp.where(seen, dist, xp.inf), axis=-1)  # (B, K)
        has = xp.any(seen, axis=-1)
        goal = xp.take_along_axis(self.landmarks, xp.broadcast_to(target[..., None], (*target.shape, 2)), axis=1)
        poses = env.robot_poses()[:, members]
        still = xp.zeros(tuple(has.shape), dtype=poses.dtype, device=dev)
        look_around = xp.asarray([-0.5, 0.5], dtype=poses.dtype, device=dev)
        move = xp.where(has[..., None], steer(poses, goal, still, still), look_around)
        here = xp.take_along_axis(dist, target[..., None], axis=-1)[..., 0] <= self.rules.radius
        return move, xp.where(has & here, target + self._first_landmark_column(), 0)
