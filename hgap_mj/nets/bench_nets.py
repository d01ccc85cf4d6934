"""Forward and forward+backward timings and parameter counts of the agent networks and critics.

Run ``python -m hgap_mj.nets.bench_nets [--json PATH]``. Inputs are synthetic, in the env's
observation layout: ``B`` = 64 arenas × 5 agents, ``M`` entity rows of which a fraction
``--sensed`` is sensed (unsensed rows zero, as the env gives them). Times are per call, the best of
five blocks of ``--reps / 5`` calls after warm-up, on ``--threads`` torch threads.
"""

from __future__ import annotations

import argparse
import json
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass

import gymnasium as gym
import numpy as np
import torch
from torch import Tensor, nn

from hgap_mj.nets.factory import AGENTS, CRITICS, build_agent, build_critic

OWN_DIM = 24
"""Synthetic ``d_own`` (the env's is 12–40)."""
ENTITY_COLUMNS = (
    "rel_x rel_y dist rel_vx rel_vy rel_sin_heading rel_cos_heading health cooldown "
    "team_ally team_enemy team_landmark unit_trooper unit_scout unit_tank unit_sniper unit_medic alive"
).split()
"""The env's entity columns (``env.feature_names()["entities"]``)."""


@dataclass
class BenchRow:
    """One table row: a net at one entity count."""

    net: str
    entities: int
    params: int
    forward_ms: float
    forward_backward_ms: float


def synthetic_space(num_entities: int) -> gym.spaces.Dict:
    """Observation space with ``own (OWN_DIM,)`` and ``entities (M, 18)``."""
    return gym.spaces.Dict(
        {
            "own": gym.spaces.Box(-1.0, 1.0, (OWN_DIM,), np.float32),
            "entities": gym.spaces.Box(-1.0, 1.0, (num_entities, len(ENTITY_COLUMNS)), np.float32),
            "entity_mask": gym.spaces.MultiBinary(num_entities),
            "engage_mask": gym.spaces.MultiBinary(num_entities + 1),
        }
    )


def synthetic_inputs(batch: int, num_entities: int, sensed: float, seed: int = 0) -> tuple[Tensor, Tensor, Tensor]:
    """``own (B, d_own)``, ``entities (B, M, 18)`` with one-hot team/unit columns, ``mask (B, M)``."""
    gen = torch.Generator().manual_seed(seed)
    own = torch.rand(batch, OWN_DIM, generator=gen) * 2 - 1
    entities = torch.rand(batch, num_entities, len(ENTITY_COLUMNS), generator=gen) * 2 - 1
    team = ENTITY_COLUMNS.index("team_ally")
    unit = ENTITY_COLUMNS.index("unit_trooper")
    entities[..., team : team + 3] = nn.functional.one_hot(torch.randint(3, (batch, num_entities), generator=gen), 3)
    entities[..., unit : unit + 5] = nn.functional.one_hot(torch.randint(5, (batch, num_entities), generator=gen), 5)
    mask = torch.rand(batch, num_entities, generator=gen) < sensed
    return own, entities * mask.unsqueeze(-1), mask


def best_ms(fn: Callable[[], object], reps: int, blocks: int = 5, warmup: int = 5) -> float:
    """Wall time of one ``fn()`` call in milliseconds: the best of ``blocks`` block means.

    The best block (as ``timeit`` recommends) rather than a median, because other processes on
    a shared 2-core machine inflate whole stretches of calls, not single ones.
    """
    for _ in range(warmup):
        fn()
    per_block = max(1, reps // blocks)
    means = []
    for _ in range(blocks):
        start = time.perf_counter()
        for _ in range(per_block):
            fn()
        means.append((time.perf_counter() - start) * 1e3 / per_block)
    return min(means)


def bench_net(label: str, net: nn.Module, step: Callable[[], Tensor], num_entities: int, reps: int) -> BenchRow:
    """Times ``step()`` (returns a scalar loss) without grad, and with backward."""

    def forward() -> None:
        with torch.no_grad():
            step()

    def forward_backward() -> None:
        net.zero_grad(set_to_none=True)
        step().backward()

    return BenchRow(
        net=label,
        entities=num_entities,
        params=sum(p.numel() for p in net.parameters()),
        forward_ms=best_ms(forward, reps),
        forward_backward_ms=best_ms(forward_backward, reps),
    )


def run(batch: int, entity_counts: list[int], sensed: float, reps: int) -> list[BenchRow]:
    """Benchmarks every agent network and value critic at each entity count."""
    feature_names = {"own": [f"own_{i}" for i in range(OWN_DIM)], "entities": list(ENTITY_COLUMNS)}
    rows = []
    for m in entity_counts:
        space = synthetic_space(m)
        own, entities, mask = synthetic_inputs(batch, m, sensed)
        for name in AGENTS:
            agent = build_agent(name, space, feature_names=feature_names)
            hidden = agent.initial_state(batch)

            def agent_step(agent: nn.Module = agent, hidden: Tensor = hidden) -> Tensor:
                out = agent(own, entities, mask, hidden)
                return out.move_mean.sum() + out.engage_logits.sum() + out.hidden.sum()

            rows.append(bench_net(name, agent, agent_step, m, reps))
        for name in CRITICS:
            critic = build_critic(name, space)

            def critic_step(critic: nn.Module = critic) -> Tensor:
                return critic(own, entities, mask).sum()

            rows.append(bench_net(f"critic:{name}", critic, critic_step, m, reps))
    return rows


def format_table(rows: list[BenchRow]) -> str:
    """A Markdown table, with each net's forward time relative to ``gru`` at the same ``M``."""
    gru = {r.entities: r.forward_ms for r in rows if r.net == "gru"}
    lines = [
        "| net | M | params | forward ms | fwd+bwd ms | forward / gru |",
        "|---|---|---|---|---|---|",
    ]
    for r in rows:
        lines.append(
            f"| {r.net} | {r.entities} | {r.params:,} | {r.forward_ms:.2f} | {r.forward_backward_ms:.2f} "
            f"| {r.forward_ms / gru[r.entities]:.1f}× |"
        )
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> None:
    """Command-line entry point."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--batch", type=int, default=320, help="agents per forward (64 arenas × 5 agents)")
    parser.add_argument("--entities", type=int, nargs="+", default=[9, 24], help="entity counts M")
    parser.add_argument("--sensed", type=float, default=0.7, help="fraction of sensed entity rows")
    parser.add_argument("--reps", type=int, default=30, help="timed repetitions per measurement")
    parser.add_argument("--threads", type=int, default=2, help="torch threads")
    parser.add_argument("--json", type=str, default=None, help="also write the rows as JSON to this path")
    args = parser.parse_args(argv)

    torch.set_num_threads(args.threads)
    torch.manual_seed(0)
    rows = run(args.batch, args.entities, args.sensed, args.reps)
    print(f"batch {args.batch}, sensed {args.sensed:.0%}, {args.threads} torch threads, torch {torch.__version__}")
    print(format_table(rows))
    if args.json:
        meta = {"batch": args.batch, "sensed": args.sensed, "threads": args.threads, "torch": torch.__version__}
        with open(args.json, "w") as f:
            json.dump({"meta": meta, "rows": [asdict(r) for r in rows]}, f, indent=2)


if __name__ == "__main__":
    main()
