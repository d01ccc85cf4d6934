"""Deterministic evaluation of a recurrent policy over many episodes, with 95% confidence intervals.

* Win rate: Wilson score interval (binomial; well-behaved at 0% and 100%, unlike the normal
  approximation, which collapses to a zero-width interval there).
* Mean return: Student-t interval ``mean ± t_{0.975, n-1} · s / sqrt(n)``.

Episodes are spread evenly over the arenas: each of ``min(num_envs, episodes)`` arenas plays
``ceil(episodes / arenas)`` episodes and only those count, so short episodes are not
over-represented, and the first ``episodes`` of them (in round order) are reported.

An ``EvalObserver`` (a recording) is called after the reset and after every step, and changes nothing.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field
from typing import Any, Protocol

import numpy as np
import torch

from hgap_mj.env import VecEnv
from hgap_mj.arrays import host
from hgap_mj.algos.acting import act, acting_threads, net_device, obs_tensors, reset_hidden
from hgap_mj.nets import AgentNet, AgentOut

# two-sided 95% quantiles of Student's t for 1..4 degrees of freedom (the expansion below is used beyond)
_T975_SMALL = {1: 12.7062047, 2: 4.30265273, 3: 3.18244631, 4: 2.77644511}
Z975 = 1.959963984540054


def t_quantile_975(dof: int) -> float:
    """``t_{0.975}`` with ``dof`` degrees of freedom (exact table below 5, Cornish–Fisher above: error < 1e-4)."""
    if dof < 1:
        return math.nan
    if dof in _T975_SMALL:
        return _T975_SMALL[dof]
    z, v = Z975, float(dof)
    return (z + (z**3 + z) / (4 * v) + (5 * z**5 + 16 * z**3 + 3 * z) / (96 * v**2)
            + (3 * z**7 + 19 * z**5 + 17 * z**3 - 15 * z) / (384 * v**3)
            + (79 * z**9 + 776 * z**7 + 1482 * z**5 - 1920 * z**3 - 945 * z) / (92160 * v**4))


def wilson_interval(wins: int, n: int, z: float = Z975) -> tuple[float, float]:
    """Wilson score interval of a binomial proportion ``wins / n`` (``(nan, nan)`` if ``n == 0``)."""
    if n == 0:
        return math.nan, math.nan
    p = wins / n
    denom = 1.0 + z * z / n
    centre = (p + z * z / (2 * n)) / denom
    half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / denom
    lo = 0.0 if wins == 0 else min(p, centre - half)  # exact ends: no rounding past the point estimate
    hi = 1.0 if wins == n else max(p, centre + half)
    return lo, hi


def t_interval(x: np.ndarray) -> tuple[float, float]:
    """95% Student-t interval of the mean of ``x`` (the point itself for one sample, nan for none)."""
    x = np.asarray(x, dtype=float)
    if x.size == 0:
        return math.nan, math.nan
    m = float(x.mean())
    if x.size == 1:
        return m, m
    half = t_quantile_975(x.size - 1) * float(x.std(ddof=1)) / math.sqrt(x.size)
    return m - half, m + half


@dataclass
class EvalResult:
    """Evaluation summary.

    Attributes:
        episodes: number of episodes.
        win_rate: fraction won.
        win_ci_low / win_ci_high: 95% Wilson interval of the win rate.
        mean_return: mean episode return.
        return_ci_low / return_ci_high: 95% t-interval of the mean return.
        mean_length: mean episode length (control steps).
        scenario_info: mean of each of the scenario's ``episode_info`` numbers at the episodes' last step
            (spread: ``coverage``, the fraction of landmarks covered); empty for battles.
    """

    episodes: int
    win_rate: float
    win_ci_low: float
    win_ci_high: float
    mean_return: float
    return_ci_low: float
    return_ci_high: float
    mean_length: float
    scenario_info: dict[str, float] = field(default_factory=dict)

    @classmethod
    def from_episodes(cls, wins: np.ndarray, returns: np.ndarray, lengths: np.ndarray,
                      scenario_info: dict[str, np.ndarray] | None = None) -> EvalResult:
        n = int(len(wins))
        lo, hi = wilson_interval(int(np.sum(wins)), n)
        rlo, rhi = t_interval(returns)
        extra = {k: float(np.mean(v)) if n else math.nan for k, v in (scenario_info or {}).items()}
        return cls(n, float(np.mean(wins)) if n else math.nan, lo, hi, float(np.mean(returns)) if n else math.nan,
                   rlo, rhi, float(np.mean(lengths)) if n else math.nan, extra)

    def as_dict(self) -> dict[str, Any]:
        return asdict(self)

    def summary(self, wins: bool = True) -> str:
        """One line: win rate with CI (unless ``wins`` is false: a scenario without wins), return with CI, length,
        the scenario's numbers."""
        win = f"win rate {100 * self.win_rate:.1f}% (95% Wilson CI {100 * self.win_ci_low:.1f}–{100 * self.win_ci_high:.1f}%), "
        return ((win if wins else "") +
                f"return {self.mean_return:.2f} (95% t-CI {self.return_ci_low:.2f}–{self.return_ci_high:.2f}), "
                f"length {self.mean_length:.0f}, " + "".join(f"{k} {v:.3f}, " for k, v in self.scenario_info.items())
                + f"{self.episodes} episodes")


class EvalObserver(Protocol):
    """Watches an evaluation step by step without changing it (``viz.episode.EpisodeRecorder`` is one).

    Both are needed: ``on_reset`` sees the env's state before the first step (a recording's first frame),
    ``on_step`` every step after it.
    """

    def on_reset(self, obs: dict[str, np.ndarray], seed: int | None = None) -> None:
        """Called after ``env.reset(seed)`` with its observation."""

    def on_step(self, obs: dict[str, np.ndarray], reward: np.ndarray, info: dict[str, Any],
                actor_out: AgentOut | None = None) -> None:
        """Called after every ``env.step`` with what it returned and the actor's output that chose its actions."""


@torch.inference_mode()
def evaluate_policy(actor: AgentNet, env: VecEnv, episodes: int, seed: int, deterministic: bool = True,
                    observer: EvalObserver | None = None) -> EvalResult:
    """Runs ``actor`` for ``episodes`` episodes on ``env`` and summarises them.

    Args:
        actor: The agent network (shared by all learners); it acts on its parameters' device.
        env: The evaluation VecEnv; it is reset with ``seed``, so the same seed replays the same
            spawns and opponent noise (common random numbers across evaluations).
        episodes: Number of episodes to report.
        seed: Env seed; also seeds the action sampling when ``deterministic`` is false.
        deterministic: Act with the distribution's mode (``HybridActionDist.mode``).
        observer: Called after the reset and after every env step (e.g. to record the episodes).
    """
    B, N = env.num_envs, env.num_agents
    per_env = math.ceil(episodes / B)
    device = net_device(actor)
    gen = torch.Generator(device).manual_seed(seed)
    obs, _ = env.reset(seed=seed)
    if observer is not None:
        observer.on_reset(obs, seed=seed)
    hidden = actor.initial_state(B * N)
    finished = np.zeros(B, dtype=np.int64)
    keys = env.scenario.episode_info
    results: list[list[tuple[Any, ...]]] = [[] for _ in range(B)]
    was_training = actor.training
    actor.eval()
    try:
        with acting_threads(device):
            while (finished < per_env).any():
                step = act(actor, obs_tensors(obs, device), hidden, deterministic, gen)
                action = step.action
                obs, reward, _, _, info = env.step(action.move.view(B, N, 2), action.engage.view(B, N))
                if observer is not None:
                    observer.on_step(obs, reward, info, actor_out=step.out)
                done = host(info["episode_done"])
                for b in np.flatnonzero(done):
                    if finished[b] < per_env:
                        results[b].append((bool(info["battle_won"][b]), float(info["episode_return"][b]),
                                           int(info["episode_length"][b]), *(float(info[k][b]) for k in keys)))
                    finished[b] += 1
                hidden = reset_hidden(step.out.hidden, done, N)
    finally:
        actor.train(was_training)
    ordered = [results[b][k] for k in range(per_env) for b in range(B)][:episodes]
    wins, rets, lens, *extra = (np.array(v) for v in zip(*ordered))
    return EvalResult.from_episodes(wins, rets, lens, dict(zip(keys, extra)))
