"""Record episodes of a policy to one rerun `.rrd`: ``python -m viz.record key=value ...``.

    python -m viz.record checkpoint=runs/arena_5v5/hgap/0-.../checkpoints/best.pt episodes=2 out=episode.rrd
    python -m viz.record policy=scripted task=arena_5v5_obstacles out=scripted.rrd
    python -m viz.record policy=hgap-untrained task=arena_3v3 task.sight_radius=2.5 out=untrained.rrd
    python -m viz.play episode.rrd

Arguments are Hydra-style ``key=value`` pairs (values parsed as YAML); ``task.<key>=value``
overrides a task key (see `hgap_mj.env.TaskSpec`). Everything is checked before the simulation
starts, and the file is written atomically: an error or Ctrl-C never leaves a partial `.rrd`.
"""

from __future__ import annotations

import dataclasses
import sys
import time
from pathlib import Path
from typing import Any

import yaml

from viz.episode import Episode, EpisodeRecorder
from viz.policies import BUILTIN, Policy, from_checkpoint, untrained, untrained_names
from viz.scene import SceneInfo
from viz.writer import RecordingError, check_output_path, write_recording


@dataclasses.dataclass
class RecordArgs:
    """Arguments of ``python -m viz.record`` (each is ``key=value``)."""

    checkpoint: str | None = None
    """A trained checkpoint (.pt) to run, deterministically; its attention and critic value are recorded."""
    policy: str | None = None
    """Without a checkpoint: scripted | random | static (built-in controllers), or <model>-untrained
    (e.g. hgap-untrained: a seeded, untrained net, so that attention exists). Default: scripted."""
    task: str | None = None
    """Task preset (tasks/*.yaml). Default: the checkpoint's task (with its overrides), else arena_5v5."""
    episodes: int = 1
    """Episodes to record (they follow one another on the `step` timeline)."""
    out: str = "episode.rrd"
    """The .rrd to write; its folder must exist."""
    seed: int = 0
    """Env seed (spawns, opponent noise) and net initialisation seed for <model>-untrained."""
    max_steps: int | None = None
    """Stop after this many env steps in all (default: episodes × the task's episode_limit); a cut episode is kept."""
    deterministic: bool = True
    """Act with the policy's mode; false samples (seeded)."""
    trail_stride: int = 5
    """One trail point every this many steps (0: no trails)."""
    edge_min: float = 0.05
    """Draw attention-graph edges with weight >= this."""
    threads: int = 1
    """torch and MuJoCo threads (one arena is recorded; more threads only contend)."""
    task_overrides: dict[str, Any] = dataclasses.field(default_factory=dict)
    """task.<key>=value pairs."""


FIELDS = [f.name for f in dataclasses.fields(RecordArgs) if f.name != "task_overrides"]


def _field_docs(cls: type) -> dict[str, str]:
    """The docstring under each field of a dataclass (read from its source)."""
    import ast
    import inspect

    body = ast.parse(inspect.getsource(cls)).body[0].body  # type: ignore[attr-defined]
    docs = {}
    for a, b in zip(body, body[1:]):
        if isinstance(a, ast.AnnAssign) and isinstance(b, ast.Expr) and isinstance(b.value, ast.Constant):
            docs[a.target.id] = " ".join(str(b.value.value).split())  # type: ignore[union-attr]
    return docs


def usage() -> str:
    lines = [__doc__.strip(), "", "Keys:"]
    docs = _field_docs(RecordArgs)
    for f in dataclasses.fields(RecordArgs):
        if f.name == "task_overrides":
            continue
        default = f.default if f.default is not dataclasses.MISSING else None
        lines.append(f"  {f.name}={default}")
        lines.append(f"      {docs.get(f.name, '')}")
    lines.append("  task.<key>=<value>   any TaskSpec key, e.g. task.sight_radius=2.5")
    lines += ["", "Policies: " + ", ".join([*BUILTIN, *untrained_names()]) + ", or checkpoint=<path>."]
    return "\n".join(lines)


def parse_args(argv: list[str]) -> RecordArgs:
    """``key=value`` strings to `RecordArgs`.

    Raises:
        ValueError: a malformed pair, an unknown key (listing the valid ones) or a badly typed value.
    """
    values: dict[str, Any] = {}
    overrides: dict[str, Any] = {}
    for arg in argv:
        key, sep, raw = arg.partition("=")
        key = key.lstrip("+")
        if not sep or not key:
            raise ValueError(f"expected key=value, got {arg!r}; see --help")
        try:
            value = yaml.safe_load(raw) if raw != "" else None
        except yaml.YAMLError:
            value = raw
        if key.startswith("task."):
            overrides[key[len("task."):]] = value
        elif key in FIELDS:
            values[key] = value
        else:
            raise ValueError(f"unknown key {key!r}; valid keys: {', '.join(FIELDS)}, task.<TaskSpec key>")
    for key in ("checkpoint", "policy", "task", "out"):
        if key in values and values[key] is not None:
            values[key] = str(values[key])
    args = RecordArgs(**values, task_overrides=overrides)
    for key, kind in (("episodes", int), ("seed", int), ("trail_stride", int), ("threads", int)):
        if not isinstance(getattr(args, key), kind) or isinstance(getattr(args, key), bool):
            raise ValueError(f"{key} must be an integer, got {getattr(args, key)!r}")
    if args.episodes < 1:
        raise ValueError(f"episodes must be >= 1, got {args.episodes}")
    if args.max_steps is not None and (not isinstance(args.max_steps, int) or args.max_steps < 1):
        raise ValueError(f"max_steps must be a positive integer, got {args.max_steps!r}")
    if args.trail_stride < 0 or args.threads < 1:
        raise ValueError("trail_stride must be >= 0 and threads >= 1")
    if not isinstance(args.edge_min, (int, float)) or isinstance(args.edge_min, bool):
        raise ValueError(f"edge_min must be a number, got {args.edge_min!r}")
    if not isinstance(args.deterministic, bool):
        raise ValueError(f"deterministic must be true or false, got {args.deterministic!r}")
    return args


def record_episodes(env: Any, policy: Policy, episodes: int, seed: int, max_steps: int | None = None) -> list[Episode]:
    """Runs ``policy`` on arena 0 of ``env`` from ``env.reset(seed)`` and buffers ``episodes`` episodes."""
    limit = max_steps if max_steps is not None else episodes * (env.task.episode_limit + 1)
    with EpisodeRecorder(env, arena=0, episodes=episodes, actor=policy.actor, critic=policy.critic,
                         value_denorm=policy.value_denorm) as rec:
        obs, _ = env.reset(seed=seed)
        policy.reset(env, seed)
        rec.on_reset(obs, seed=seed)
        steps = 0
        while not rec.finished and steps < limit:
            move, engage = policy.act(env, obs)
            obs, reward, _, _, info = env.step(move, engage)
            rec.on_step(obs, reward, info, actor_out=policy.last_out)
            policy.episode_done(info["episode_done"], env.num_agents)
            steps += 1
    return rec.episodes


def build(args: RecordArgs) -> tuple[Any, Policy, str]:
    """The env and the policy the arguments describe, and a description; every check happens here.

    Raises:
        ValueError / CheckpointError: unknown task or key, missing or unusable checkpoint, incompatible task.
    """
    import torch

    import hgap_mj
    from hgap_mj.algos.checkpoint import load_checkpoint

    torch.set_num_threads(args.threads)
    ckpt = None
    if args.checkpoint is not None:
        if args.policy not in (None, "checkpoint"):
            raise ValueError(f"give either checkpoint=<path> or policy={args.policy}, not both")
        ckpt = load_checkpoint(args.checkpoint)
    elif args.policy is None:
        args.policy = "scripted"
    valid = [*BUILTIN, *untrained_names()]
    if ckpt is None and args.policy not in valid:
        raise ValueError(f"unknown policy {args.policy!r}; choose one of: {', '.join(valid)}, or pass checkpoint=<path>")

    overrides = dict(args.task_overrides)
    task = args.task
    if task is None and ckpt is not None:
        saved = dict(ckpt["task"])
        task = saved.pop("name")
        overrides = {**{k: v for k, v in saved.items()}, **overrides}
    task = task or "arena_5v5"
    env = hgap_mj.make_vec_env(task, 1, nthread=args.threads, seed=args.seed, **overrides)
    if ckpt is not None:
        policy = from_checkpoint(ckpt, args.checkpoint, env)
    elif args.policy in BUILTIN:
        policy = Policy(name=f"{args.policy} controller", controller=args.policy)
    else:
        policy = untrained(args.policy.removesuffix("-untrained"), env, args.seed)
    policy.deterministic = args.deterministic
    desc = (f"Policy: **{policy.name}**" + (f" (`{args.checkpoint}`)" if args.checkpoint else "")
            + f", {'deterministic' if args.deterministic else 'sampled'}; task `{task}`"
            + (f" with overrides `{args.task_overrides}`" if args.task_overrides else "")
            + f"; seed {args.seed}; opponents: {env.task.opponent} ({env.task.opponent_difficulty}).")
    return env, policy, desc


def run(args: RecordArgs) -> tuple[Path, list[Episode], dict[str, float]]:
    """Checks the arguments, records, writes. Returns the path, the episodes and timings (s)."""
    out = check_output_path(args.out)
    env, policy, desc = build(args)
    t0 = time.perf_counter()
    episodes = record_episodes(env, policy, args.episodes, args.seed, args.max_steps)
    t1 = time.perf_counter()
    title = f"{env.task.name}: {policy.name}"
    write_recording(out, SceneInfo.from_env(env), episodes, title=title, description=desc,
                    trail_stride=args.trail_stride, edge_min=args.edge_min)
    t2 = time.perf_counter()
    return out, episodes, {"simulate_s": t1 - t0, "write_s": t2 - t1}


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    if any(a in ("-h", "--help", "help") for a in argv):
        print(usage())
        return 0
    from hgap_mj.algos.checkpoint import CheckpointError

    try:
        args = parse_args(argv)
        out, episodes, times = run(args)
    except (ValueError, CheckpointError, RecordingError) as err:
        print(f"error: {err}", file=sys.stderr)
        return 2
    steps = sum(e.length for e in episodes)
    for e in episodes:
        print(f"episode {e.index}: {e.length} steps, {'won' if e.won else ('lost/draw' if e.done else 'cut')}, "
              f"return {e.episode_return:.2f}")
    size = out.stat().st_size
    print(f"wrote {out} ({size / 1024:.0f} KiB for {steps} steps; simulate {times['simulate_s']:.2f} s, "
          f"write {times['write_s']:.2f} s)")
    print(f"open it with: python -m viz.play {out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
