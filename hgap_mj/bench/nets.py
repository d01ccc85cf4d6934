"""Forward and forward+backward timings and parameter counts of the agent networks and critics.

Run ``python -m hgap_mj.bench.nets [--json PATH]`` (``--batch 4100 --unroll 10``: as in one PPO minibatch;
``--nets hgap "hgap autograd-product"``: only those rows). Inputs are synthetic, in the env's observation layout: ``B`` = 64 arenas × 5 agents, ``M`` entity rows of which a fraction
``--sensed`` is sensed (unsensed rows zero, as the env gives them). Times are per call, on
``--threads`` torch threads: the best of ``--rounds`` interleaved blocks of ``--reps`` calls.
"""

from __future__ import annotations

import argparse
import json
import os
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass

import gymnasium as gym
import numpy as np
import torch
from torch import Tensor, nn

from hgap_mj.nets.base import unroll_steps
from hgap_mj.nets.factory import AGENTS, CRITICS, build_agent, build_critic
from hgap_mj.nets.layers import HyperLinear

OWN_DIM = 24
"""Synthetic ``d_own`` (the env's is 12–40)."""
ENTITY_COLUMNS = (
    "rel_x rel_y dist rel_vx rel_vy rel_sin_heading rel_cos_heading health cooldown "
    "team_ally team_enemy team_landmark unit_trooper unit_scout unit_tank unit_sniper unit_medic alive"
).split()
"""The env's entity columns (``env.feature_names()["entities"]``)."""
FEATURE_NAMES = {"own": [f"own_{i}" for i in range(OWN_DIM)], "entities": list(ENTITY_COLUMNS)}
"""``feature_names`` of the synthetic layout, as the env gives them to ``build_agent``."""


class AutogradProductHyperLinear(HyperLinear):
    """``HyperLinear`` whose product ``(x̂ ⊗ ĝ) table`` is differentiated by autograd instead of
    ``OuterProductLinear``'s padded backward: the same function, timed beside it to show what that backward gains."""

    def _product(self, x_hat: Tensor, g_hat: Tensor) -> Tensor:
        return (x_hat.unsqueeze(-1) * g_hat.unsqueeze(-2)).flatten(-2) @ self.table


def autograd_product(net: nn.Module) -> nn.Module:
    """``net`` with every ``HyperLinear`` turned into an ``AutogradProductHyperLinear`` (same parameters)."""
    for module in net.modules():
        if type(module) is HyperLinear:
            module.__class__ = AutogradProductHyperLinear
    return net


VARIANTS: tuple[tuple[str, str, dict[str, int], Callable[[nn.Module], nn.Module] | None], ...] = (
    ("hgap hyper_hidden_dim=64", "hgap", {"hyper_hidden_dim": 64}, None),
    ("hgap autograd-product", "hgap", {}, autograd_product),
)
"""Other forms of the agent nets also timed, to show what a knob or an implementation choice costs:
``(label, net, config, transform of the built net)``."""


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


def block_ms(fn: Callable[[], object], calls: int) -> float:
    """Mean wall time of ``calls`` back-to-back ``fn()`` calls, in milliseconds."""
    start = time.perf_counter()
    for _ in range(calls):
        fn()
    return (time.perf_counter() - start) * 1e3 / calls


@dataclass
class Case:
    """One net at one entity count, with its two timed closures."""

    net: str
    entities: int
    params: int
    forward: Callable[[], object]
    forward_backward: Callable[[], object]


def make_case(label: str, net: nn.Module, step: Callable[[], Tensor], num_entities: int) -> Case:
    """Wraps ``step()`` (returns a scalar loss) as a no-grad forward and a forward+backward."""

    def forward() -> None:
        with torch.no_grad():
            step()

    def forward_backward() -> None:
        net.zero_grad(set_to_none=True)
        step().backward()

    return Case(label, num_entities, sum(p.numel() for p in net.parameters()), forward, forward_backward)


def build_cases(batch: int, entity_counts: list[int], sensed: float, unroll: int = 1,
                nets: list[str] | None = None) -> list[Case]:
    """Every agent network (plus ``VARIANTS``) and value critic at each entity count, or the ones labelled in
    ``nets``; with ``unroll`` L > 1 the agents run as PPO trains them, ``unroll_steps`` over ``batch // L``
    sequences of L steps.

    Raises:
        ValueError: A label in ``nets`` that is no case's, naming the labels there are.
    """
    agents: list[tuple[str, str, dict[str, int], Callable[[nn.Module], nn.Module] | None]] = [
        (name, name, {}, None) for name in AGENTS] + list(VARIANTS)
    labels = [a[0] for a in agents] + [f"critic:{name}" for name in CRITICS]
    unknown = sorted(set(nets or ()) - set(labels))
    if unknown:
        raise ValueError(f"--nets {' '.join(unknown)}: no such net; choose from {', '.join(map(repr, labels))}")
    wanted = set(nets or labels)
    cases = []
    for m in entity_counts:
        space = synthetic_space(m)
        inputs = synthetic_inputs(batch, m, sensed)
        for label, name, cfg, transform in agents:
            if label not in wanted:
                continue
            agent = build_agent(name, space, feature_names=FEATURE_NAMES, **cfg)
            if transform is not None:
                agent = transform(agent)
            hidden = agent.initial_state(batch)

            def agent_step(
                agent: nn.Module = agent, inputs: tuple[Tensor, ...] = inputs, hidden: Tensor = hidden
            ) -> Tensor:
                if unroll > 1:  # (U, L, 1, ...) sequences, no episode starts inside them
                    seqs = [x[: batch // unroll * unroll].view(batch // unroll, unroll, 1, *x.shape[1:]) for x in inputs]
                    starts = torch.zeros(batch // unroll, unroll, dtype=torch.bool)
                    mean, _, logits = unroll_steps(agent, *seqs, starts, hidden[: batch // unroll].unsqueeze(1))
                    return mean.sum() + logits.sum()
                out = agent(*inputs, hidden)
                return out.move_mean.sum() + out.engage_logits.sum() + out.hidden.sum()

            cases.append(make_case(label, agent, agent_step, m))
        for name in CRITICS:
            if f"critic:{name}" not in wanted:
                continue
            critic = build_critic(name, space)

            def critic_step(critic: nn.Module = critic, inputs: tuple[Tensor, ...] = inputs) -> Tensor:
                return critic(*inputs).sum()

            cases.append(make_case(f"critic:{name}", critic, critic_step, m))
    return cases


def run(batch: int, entity_counts: list[int], sensed: float, reps: int, rounds: int, unroll: int = 1,
        nets: list[str] | None = None) -> list[BenchRow]:
    """Times every case; each time is the best over ``rounds`` of a block of ``reps`` calls.

    Rounds interleave all cases, and the best round is kept (as ``timeit`` recommends): on a
    shared 2-core machine, other processes slow whole stretches of calls, and a descheduled
    OpenMP thread stalls its partner, so means and medians mostly measure the neighbours.
    """
    cases = build_cases(batch, entity_counts, sensed, unroll, nets)
    for case in cases:  # warm-up (allocator, oneDNN primitive caches)
        block_ms(case.forward, 3)
        block_ms(case.forward_backward, 3)
    best = {id(c): [float("inf"), float("inf")] for c in cases}
    for _ in range(rounds):
        for case in cases:
            times = best[id(case)]
            times[0] = min(times[0], block_ms(case.forward, reps))
            times[1] = min(times[1], block_ms(case.forward_backward, reps))
    return [BenchRow(c.net, c.entities, c.params, *best[id(c)]) for c in cases]


def format_table(rows: list[BenchRow]) -> str:
    """A Markdown table, with each net's forward time relative to ``gru`` at the same ``M`` (— without a gru row)."""
    gru = {r.entities: r.forward_ms for r in rows if r.net == "gru"}
    lines = [
        "| net | M | params | forward ms (no grad) | forward+backward ms | forward / gru |",
        "|---|---|---|---|---|---|",
    ]
    for r in rows:
        lines.append(
            f"| {r.net} | {r.entities} | {r.params:,} | {r.forward_ms:.2f} | {r.forward_backward_ms:.2f} "
            + (f"| {r.forward_ms / gru[r.entities]:.1f}× |" if r.entities in gru else "| — |")
        )
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> None:
    """Command-line entry point."""
    parser = argparse.ArgumentParser(prog="python -m hgap_mj.bench.nets", description=__doc__.splitlines()[0])
    parser.add_argument("--batch", type=int, default=320, help="agents per forward (64 arenas × 5 agents)")
    parser.add_argument("--entities", type=int, nargs="+", default=[9, 24], help="entity counts M")
    parser.add_argument("--sensed", type=float, default=0.7, help="fraction of sensed entity rows")
    parser.add_argument("--reps", type=int, default=5, help="calls per timed block")
    parser.add_argument("--rounds", type=int, default=6, help="interleaved rounds; the best block counts")
    parser.add_argument("--threads", type=int, default=2, help="torch threads")
    parser.add_argument("--unroll", type=int, default=1,
                        help="L > 1: agents run as in PPO's update, unroll_steps over batch/L sequences of L steps "
                             "(--batch 4100 --unroll 10: one default minibatch)")
    parser.add_argument("--nets", type=str, nargs="+", default=None,
                        help="time only these rows, by label (e.g. hgap 'hgap autograd-product' critic:mlp)")
    parser.add_argument("--json", type=str, default=None, help="also write the rows as JSON to this path")
    args = parser.parse_args(argv)

    torch.set_num_threads(args.threads)
    torch.manual_seed(0)
    load = os.getloadavg()[0]
    try:
        rows = run(args.batch, args.entities, args.sensed, args.reps, args.rounds, args.unroll, args.nets)
    except ValueError as err:
        parser.error(str(err))
    print(
        f"batch {args.batch}" + (f" as sequences of {args.unroll} steps" if args.unroll > 1 else "") + f", sensed {args.sensed:.0%}, {args.threads} torch threads, torch {torch.__version__}, "
        f"load average at start {load:.2f}" + (" (other processes running: expect noise)" if load > 0.5 else "")
    )
    print(format_table(rows))
    if args.json:
        meta = {
            "batch": args.batch,
            "sensed": args.sensed,
            "threads": args.threads,
            "unroll": args.unroll,
            "torch": torch.__version__,
            "load_average": load,
        }
        with open(args.json, "w") as f:
            json.dump({"meta": meta, "rows": [asdict(r) for r in rows]}, f, indent=2)


if __name__ == "__main__":
    main()
