"""The one collector: every algorithm's rollouts, locally and on Ray workers.

``collect`` steps a `Runner`'s arenas and keeps the bookkeeping every algorithm needs in one place: timing, the done
and physics-fault flags, the final states of episodes truncated by the time limit, episode outcomes, hidden-state
resets. An algorithm supplies the two things that differ:

* an ``Explore``: how it acts on the actor's inputs (MAPPO samples its stochastic policy; MADDPG adds correlated
  noise to the deterministic move);
* a ``Sink``: where the samples go, step by step (``buffers.Rollout``, time-major, for MAPPO;
  ``buffers.Sequences``, arena-major with a burn-in, for MADDPG).
"""

from __future__ import annotations

import time
from collections.abc import Callable
from typing import Any, Protocol

import numpy as np
import torch
from torch import Tensor

from hgap_mj.algos.acting import Acted, RolloutStats, Runner, acting_threads, on_device, reset_hidden
from hgap_mj.arrays import host


class Explore(Protocol):
    """How an algorithm acts while collecting."""

    def __call__(self, inputs: dict[str, Tensor], hidden: Tensor, generator: torch.Generator
                 ) -> tuple[Acted, Tensor, Tensor]:
        """The acting step of the ``B·N`` agents (``inputs``: the actor's ``(B·N, ...)`` observation tensors), and
        the env's command: move ``(B, N, 2)`` in [-1, 1], engage ``(B, N)``."""
        ...


class Sink(Protocol):
    """Where an algorithm's samples go, one env step at a time. ``t`` is the sink's own step index."""

    @property
    def device(self) -> torch.device:
        """Where the samples are kept, and where the actor acts."""
        ...

    def observed(self, t: int, obs: dict[str, Any], state: dict[str, Any], hidden: Tensor,
                 starts: np.ndarray) -> dict[str, Tensor]:
        """Stores what step ``t`` starts from; returns the actor's ``(B·N, ...)`` inputs on `device`."""
        ...

    def acted(self, t: int, acted: Acted, move: Tensor, engage: Tensor) -> None:
        """Stores step ``t``'s action (``move (B, N, 2)`` and ``engage (B, N)``: what the env is given)."""
        ...

    def stepped(self, t: int, reward: Any, done: np.ndarray, terminated: np.ndarray, faulted: np.ndarray) -> None:
        """Stores step ``t``'s outcome: the env's reward, and ``(B,)`` host flags: the episode ended, it ended by
        termination, the step's physics faulted (its samples are then inactive)."""
        ...

    def ended(self, t: int, obs: dict[str, Any], state: dict[str, Any], hidden: Tensor, starts: np.ndarray) -> None:
        """Stores what follows the last step (index ``t``), for bootstraps and the next rollout."""
        ...


@torch.inference_mode()
def collect(runner: Runner, explore: Explore, sink: Sink, steps: range,
            on_step: Callable[[int], None] | None = None) -> RolloutStats:
    """Steps ``runner``'s arenas ``len(steps)`` times, continuing their episodes, into ``sink`` at indices ``steps``
    (and ``steps.stop`` for what follows). ``on_step(t)`` is called after every env step (the progress bar; tests
    inject faults with it)."""
    env, N = runner.env, runner.env.num_agents
    # the learner's device: the env's arrays cross to it once per step (not at all from a world on that device),
    # the actions back; the episode flags also come to the host, where the bookkeeping is
    dev = sink.device
    stats = RolloutStats.for_env(env)
    obs, hidden, starts = runner.obs, runner.hidden, runner.starts
    state = env.state()
    with acting_threads(dev):
        for t in steps:
            t0 = time.perf_counter()
            inputs = sink.observed(t, obs, state, hidden, starts)
            acted, move, engage = explore(inputs, hidden, runner.gen)
            sink.acted(t, acted, move, engage)
            t1 = time.perf_counter()
            obs, reward, terminated, _, info = env.step(move, engage)
            state = env.state()
            stats.env_s += time.perf_counter() - t1
            stats.inference_s += t1 - t0
            done, faulted, terminated = host(info["episode_done"]), host(info["physics_faults"]), host(terminated)
            sink.stepped(t, reward, done, terminated[:, 0] & done, faulted)
            if faulted.any():  # the step's outcome is not physics: no advantage, no loss, no statistics
                stats.faults.append((t, np.flatnonzero(faulted)))
            stats.invalid_engagements += int(info["invalid_engagements"].sum())
            stats.physics_faults += int(faulted.sum())
            if done.any():
                ids = np.flatnonzero(done)
                truncated = np.flatnonzero(done & ~terminated[:, 0] & ~faulted)
                if truncated.size:
                    final = info["final_state"]
                    stats.finals.append((t, truncated, on_device(final["own"][truncated], dev),
                                         on_device(final["entities"][truncated], dev)))
                stats.add_ended(info, ids)
            hidden = reset_hidden(acted.out.hidden, done, N)
            starts = done
            if on_step is not None:
                on_step(t)
    sink.ended(steps.stop, obs, state, hidden, starts)
    runner.obs, runner.hidden, runner.starts = obs, hidden, starts
    return stats
