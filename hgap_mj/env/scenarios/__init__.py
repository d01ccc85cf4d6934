"""Scenarios: the game a task plays in the shared world, picked by `TaskSpec.scenario`.

`VecEnv` owns the physics, sensing, observation layout, auto-reset and state; a scenario owns what the engage
action means, the reward, termination and its own per-arena state (dm_control's task/arena split, VMAS's
scenario methods). Each method's docstring gives its shapes; `env` is the calling `VecEnv`.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

import numpy as np

from hgap_mj.env.sensing import PairGeometry

if TYPE_CHECKING:
    from hgap_mj.env.vec_env import VecEnv


class Scenario:
    """The interface VecEnv calls, with defaults for a scenario without landmarks or state of its own.

    Attributes:
        num_landmarks: L, landmark entity rows after the robots' (their positions are `landmarks`).
        landmarks: (B, L, 2) world x, y of each arena's landmarks.
        state_keys: attribute names of the per-arena arrays that `VecEnv.get_state` saves (as `scenario/<name>`).
        episode_info: names of per-arena numbers that `info` carries each step, and the PettingZoo infos too.
        has_wins: whether an episode can be won (`battle_won`); summaries leave the win rate out if not.
    """

    num_landmarks: int = 0
    has_wins: bool = True
    state_keys: tuple[str, ...] = ()
    episode_info: tuple[str, ...] = ()

    def __init__(self, env: "VecEnv"):
        self.env = env
        self.landmarks = env.put(np.zeros((env.num_envs, self.num_landmarks, 2)))

    def reset(self, ids: np.ndarray, rng: np.random.Generator) -> None:
        """Draw the per-arena state of arenas `ids` (n,) for a new episode (after the robots are placed)."""

    def engage_mask(self, arenas: np.ndarray | slice, poses: np.ndarray, pairs: PairGeometry, alive: np.ndarray,
                    seen: np.ndarray, clear: np.ndarray, landmark_seen: np.ndarray) -> np.ndarray:
        """(n, R, M+1) bool engage mask of n arenas; column 0 ("none") is always allowed.

        Args:
            arenas: which arenas (an index array, or a slice for all): the others are given for them only.
            poses: (n, R, 3); pairs: robot-to-robot distances and bearings (`sensing.pair_geometry`).
            alive: (n, R) bool; seen, clear: (n, R, R) robot sensing and line of sight.
            landmark_seen: (n, N, L) bool, learner k senses landmark l.
        """
        raise NotImplementedError

    def act(self, engage: np.ndarray, mask: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Apply the engagements of every robot before physics: engage (B, R) columns of `mask` (B, R, M+1), the
        engage mask the robots decided on.

        Returns:
            fired (B, R) bool (valid non-zero engagements), invalid (B, R) bool (forbidden, ignored),
            target (B, R) robot index engaged, -1 for none.
        """
        raise NotImplementedError

    def outcome(self, alive_before: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, dict[str, Any]]:
        """Score the step after physics; alive_before (B, R) bool at the start of the step.

        Returns:
            reward (B,) team reward, terminated (B,) bool, won (B,) bool (the learners won), and extra info
            entries (numeric arrays with a leading B axis).
        """
        raise NotImplementedError

    def scripted(self, members: np.ndarray) -> tuple[np.ndarray, np.ndarray] | None:
        """A built-in controller's moves (B, K, 2) and engagements (B, K) for robots `members` (K,), or None to use
        the battle AI of `hgap_mj.env.opponents`."""
        return None


def make_scenario(env: "VecEnv") -> Scenario:
    """The scenario object of `env.task.scenario`."""
    from hgap_mj.env.scenarios.battle import Battle
    from hgap_mj.env.scenarios.spread import Spread

    return {"battle": Battle, "spread": Spread}[env.task.scenario](env)


__all__ = ["Scenario", "make_scenario"]
