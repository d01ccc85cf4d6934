"""Spread: N learners cover N landmarks in a walled arena with obstacles (cooperative navigation, as VMAS/MPE
`simple_spread`), with claims.

Landmarks are points at sensor height, not bodies: robots drive through them, walls and obstacles hide them.
The engage action claims a landmark: only landmark rows are valid targets, and only sensed ones. Per step the
team reward is the sum of five named, weighted terms (weights are TaskSpec keys):

* distance: minus `spread_distance_weight` × the sum over landmarks of the distance to the nearest robot (m);
* collision: minus `spread_collision_penalty` × the robot pairs in contact (MuJoCo contact sensors);
* claim: plus `spread_claim_bonus` × the claimers within `spread_radius` of the landmark they claim;
* conflict: minus `spread_conflict_penalty` × the claims of a landmark beyond its first claimer;
* progress: plus `spread_progress_weight` × the decrease of that distance sum over the step (m). It is
  potential-based shaping (Ng et al., 1999, with the distance sum as potential), so it adds no new optimum,
  but it gives each step's move a signal of its own, where the distance term's lies in the critic's values.

There is no win: episodes end at `episode_limit`. `info["coverage"]` is the fraction of landmarks with a robot
within `spread_radius`.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

import numpy as np

from hgap_mj.arrays import add_at, copy, host
from hgap_mj.env.opponents import steer
from hgap_mj.env.scenarios import Scenario
from hgap_mj.env.sensing import PairGeometry
from hgap_mj.env.spawns import SCATTER_CLEARANCE, scatter_points
from hgap_mj.sim import UNIT_NAMES, get_unit

if TYPE_CHECKING:
    from hgap_mj.env.vec_env import VecEnv

REWARD_TERMS = ("distance", "collision", "claim", "conflict", "progress")
"""Names of the reward terms; `info["reward/<name>"]` (B,) holds each one's weighted contribution."""
LANDMARK_CLEARANCE = SCATTER_CLEARANCE  # metres from a landmark to walls and obstacles: a robot fits on it
CONTACT_SLACK = 0.01  # metres: two robots in contact have centres at most their radii plus this apart


class Spread(Scenario):
    """Cooperative navigation with landmark claims; see the module docstring for the reward."""

    state_keys = ("landmarks", "distance_sum")
    episode_info = ("coverage",)
    has_wins = False

    def __init__(self, env: "VecEnv"):
        self.num_landmarks = env.task.num_landmarks
        super().__init__(env)
        self._radius = np.array([get_unit(name).chassis_radius for name in UNIT_NAMES])  # per unit type
        self._claims = env.put(np.full((env.num_envs, env.num_agents), -1))
        self.distance_sum = env.put(np.zeros(env.num_envs))  # (B,) the distance term's sum at the end of the last step

    def reset(self, ids: np.ndarray, rng: np.random.Generator) -> None:
        """Scatter each arena's landmarks, far enough apart that all of them can be covered at once."""
        env, xp = self.env, self.env.xp
        gap = 2 * env.task.spread_radius + 0.4  # two of the largest chassis fit on neighbouring landmarks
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
        self.env._obs = self.env.observe()
        return self.env._obs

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
        i, j = env._pair_rows
        xy = env.robot_poses()[..., :2]
        radii = env.put(self._radius[env.world.units])  # (B, R)
        close = xp.linalg.vector_norm(xy[:, i] - xy[:, j], axis=-1) <= radii[:, i] + radii[:, j] + CONTACT_SLACK
        return xp.sum(xp.astype(touching[:, i] & touching[:, j] & close, xp.int64), axis=1)

    def outcome(self, alive_before: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, dict[str, Any]]:
        env, xp, dev = self.env, self.env.xp, self.env.device
        task, B, L = env.task, env.num_envs, self.num_landmarks
        dist = self.distances()
        nearest = xp.min(dist, axis=1)  # (B, L)
        claimed = self._claims >= 0
        on_claim = claimed & (xp.take_along_axis(dist, xp.clip(self._claims, 0, None)[..., None], axis=-1)[..., 0]
                              <= task.spread_radius)
        claimers = xp.zeros((B, L), dtype=xp.int64, device=dev)
        arena = xp.broadcast_to(xp.arange(B, device=dev)[:, None], tuple(self._claims.shape))
        add_at(xp, claimers, (arena[claimed], self._claims[claimed]), xp.astype(claimed[claimed], xp.int64))
        collisions = self.collisions()
        distance_sum = xp.sum(nearest, axis=1)
        progress, self.distance_sum = self.distance_sum - distance_sum, distance_sum

        def real(counts: Any) -> Any:  # float64 in both namespaces (torch would make float x int64 float32)
            return xp.astype(counts, xp.float64)

        terms = {
            "distance": -task.spread_distance_weight * distance_sum,
            "collision": -task.spread_collision_penalty * real(collisions),
            "claim": task.spread_claim_bonus * real(xp.sum(xp.astype(on_claim, xp.int64), axis=1)),
            "conflict": -task.spread_conflict_penalty * real(xp.sum(xp.clip(claimers - 1, 0, None), axis=1)),
            "progress": task.spread_progress_weight * progress,
        }
        reward = sum(terms.values())
        info = {
            "coverage": xp.mean(xp.astype(nearest <= task.spread_radius, xp.float64), axis=1),
            "collisions": collisions,
            "claims": copy(self._claims),
            **{f"reward/{k}": v for k, v in terms.items()},
        }
        return reward, xp.zeros(B, dtype=xp.bool, device=dev), xp.zeros(B, dtype=xp.bool, device=dev), info

    def scripted(self, members: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """A greedy baseline: head for the nearest sensed landmark and claim it once on it; with none in sight,
        turn on the spot to look around."""
        env, xp, dev = self.env, self.env.xp, self.env.device
        members = env.put(members)
        dist = self.distances()[:, members]  # (B, K, L)
        seen = env._mask[:, members, self._first_landmark_column():]
        target = xp.argmin(xp.where(seen, dist, xp.inf), axis=-1)  # (B, K)
        has = xp.any(seen, axis=-1)
        goal = xp.take_along_axis(self.landmarks, xp.broadcast_to(target[..., None], (*target.shape, 2)), axis=1)
        poses = env.robot_poses()[:, members]
        still = xp.zeros(tuple(has.shape), dtype=poses.dtype, device=dev)
        look_around = xp.asarray([-0.5, 0.5], dtype=poses.dtype, device=dev)
        move = xp.where(has[..., None], steer(poses, goal, still, still), look_around)
        here = xp.take_along_axis(dist, target[..., None], axis=-1)[..., 0] <= env.task.spread_radius
        return move, xp.where(has & here, target + self._first_landmark_column(), 0)
