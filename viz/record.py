"""Record episodes of a policy to one rerun `.rrd`: ``python -m viz.record key=value ...``.

    python -m viz.record checkpoint=runs/arena_5v5/mappo/hgap/<run>/checkpoints/best.pt episodes=2 out=episode.rrd
    python -m viz.record policy=scripted task=arena_5v5_obstacles out=scripted.rrd
    python -m viz.record policy=hgap-untrained task=arena_3v3 task.sight_radius=2.5 out=untrained.rrd
    python -m viz.record --help          # every key with its default, and the task presets
    python -m viz.play episode.rrd

Every key is a field of `RecordCommandConfig`, composed by Hydra (schema ``record_config``,
``viz/conf/record.yaml``); ``task`` is
the group of typed preset nodes (``hgap_mj.config_nodes.task_node``, as for the trainers). A bad key or value, path, policy or checkpoint fails
before the simulation starts, and the file is written atomically: an error or Ctrl-C never leaves
a partial `.rrd`.
"""

from __future__ import annotations

import dataclasses
import functools
import sys
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any, Optional

import hydra
from hydra.core.config_store import ConfigStore
from omegaconf import DictConfig, OmegaConf

from viz.episode import Episode, EpisodeRecorder
from viz.policies import BUILTIN, Policy, from_checkpoint, untrained, untrained_names
from viz.scene import SceneInfo
from viz.writer import RecordingError, check_output_path, write_recording

CONF = Path(__file__).resolve().parent / "conf"
"""Hydra's config folder (``record.yaml``)."""


@dataclasses.dataclass
class RecordCommandConfig:
    """``python -m viz.record``: run a policy on arena 0 and write its episodes to one `.rrd`."""

    checkpoint: Optional[str] = None
    """A trained checkpoint (.pt) to run; its attention and critic value are recorded."""
    policy: Optional[str] = None
    """Without a checkpoint: scripted | random | static (built-in controllers), or <model>-untrained
    (e.g. hgap-untrained: a seeded, untrained net, so that attention exists). None: scripted."""
    task: Any = None
    """The task: config group ``task`` (``task=arena_3v3``, default arena_5v5) plus ``task.<key>=value``
    for any TaskSpec key. With a checkpoint and no ``task=``, the checkpoint's own task with those keys
    set. From `parse_args`: a full spec with ``name``, or, for the checkpoint's task, only the keys to set."""
    episodes: int = 1
    """Episodes to record (they follow one another on the `step` timeline)."""
    out: str = "episode.rrd"
    """The .rrd to write; its folder must exist."""
    seed: int = 0
    """Env seed (spawns, opponent noise) and net initialisation seed for <model>-untrained."""
    max_steps: Optional[int] = None
    """Stop after this many env steps in all (None: episodes × the task's episode_limit); a cut episode is kept."""
    deterministic: bool = True
    """Act with the policy's mode; false samples (seeded)."""
    trail_stride: int = 5
    """One trail point every this many steps (0: no trails)."""
    edge_min: float = 0.05
    """Draw attention-graph edges with weight >= this."""
    threads: int = 1
    """torch and MuJoCo threads (one arena is recorded; more threads only contend)."""

    def check(self) -> None:
        """Checks value ranges (types are checked by Hydra against this dataclass).

        Raises:
            ValueError: naming the key.
        """
        if self.episodes < 1:
            raise ValueError(f"episodes must be >= 1, got {self.episodes}")
        if self.max_steps is not None and self.max_steps < 1:
            raise ValueError(f"max_steps must be a positive integer or null, got {self.max_steps}")
        if self.trail_stride < 0:
            raise ValueError(f"trail_stride must be >= 0, got {self.trail_stride}")
        if self.threads < 1:
            raise ValueError(f"threads must be >= 1, got {self.threads}")


KEYS = [f.name for f in dataclasses.fields(RecordCommandConfig)]


@functools.cache
def register_configs() -> None:
    """Registers ``record_config`` and the ``task`` group (the typed preset nodes) in Hydra's ConfigStore."""
    from hgap_mj.config_nodes import task_node
    from hgap_mj.env import list_tasks

    cs = ConfigStore.instance()
    cs.store(name="record_config", node=RecordCommandConfig)
    for name in list_tasks():
        cs.store(group="task", name=name, node=task_node(name))


def _override_error(err: Exception, overrides: Sequence[str]) -> str:
    """A one-line message for a command line Hydra could not compose, naming the key and the valid choices."""
    from hydra.errors import HydraException, MissingConfigException
    from omegaconf.errors import ConfigAttributeError, ConfigKeyError, ValidationError

    from hgap_mj.env import TaskSpec, list_tasks

    cause = err.__cause__
    key = str(getattr(cause, "full_key", "") or "")
    missing = str(getattr(err, "missing_cfg_file", "") or "")
    if isinstance(err, MissingConfigException) and missing.startswith("task/"):
        return f"unknown task {missing.removeprefix('task/')!r}; available tasks: {', '.join(list_tasks())}"
    if isinstance(cause, (ConfigAttributeError, ConfigKeyError)) and key.startswith("task."):
        valid = [f.name for f in dataclasses.fields(TaskSpec) if f.name != "name"]
        return f"unknown task key {key.removeprefix('task.')!r}; valid keys: {', '.join(valid)}"
    if isinstance(cause, (ConfigAttributeError, ConfigKeyError)):
        return f"unknown key {key!r}; valid keys: {', '.join(KEYS)}, task.<TaskSpec key> (see --help)"
    if isinstance(cause, ValidationError) and key:
        return f"bad value for {key}: {str(cause).splitlines()[0]}"
    lines = [line.strip() for line in str(err).splitlines() if line.strip()]
    if not isinstance(err, HydraException):  # e.g. a TypeError from a value of the wrong shape
        lines = [f"cannot compose {' '.join(overrides)}", *lines]
    return ": ".join(lines[:2]) + " (arguments are key=value; see --help)"


def compose_config(overrides: Sequence[str]) -> DictConfig:
    """``viz/conf/record.yaml`` composed with ``overrides`` (``key=value`` strings), as Hydra would.

    Raises:
        ValueError: an unknown key, task preset or task key (listing the valid ones), a badly typed
            value or a malformed override.
    """
    from hydra import compose, initialize_config_dir

    register_configs()
    with initialize_config_dir(version_base=None, config_dir=str(CONF), job_name="viz.record"):
        try:
            return compose("record", overrides=list(overrides))
        except Exception as err:  # Hydra/OmegaConf errors, and the odd TypeError on malformed values
            raise ValueError(_override_error(err, overrides)) from None


def to_config(cfg: DictConfig, overrides: Sequence[str]) -> RecordCommandConfig:
    """The composed ``cfg`` as a checked `RecordCommandConfig`; ``overrides`` (its command line) say whether
    ``task=`` was given, since with a checkpoint and no ``task=`` only the ``task.<key>`` values apply."""
    from hydra.core.override_parser.overrides_parser import OverridesParser

    plain: dict[str, Any] = OmegaConf.to_container(cfg, resolve=True)  # type: ignore[assignment]
    parsed = OverridesParser.create().parse_overrides(list(overrides))
    if plain["checkpoint"] is not None and not any(o.key_or_group == "task" for o in parsed):
        keys = {o.key_or_group.split(".")[1] for o in parsed if o.key_or_group.startswith("task.")}
        plain["task"] = {k: plain["task"][k] for k in sorted(keys)}
    unknown = sorted(set(plain) - set(KEYS))  # a forced +key=value passes Hydra's struct check
    if unknown:
        raise ValueError(f"unknown key(s) {unknown}; valid keys: {', '.join(KEYS)}, task.<TaskSpec key> (see --help)")
    config = RecordCommandConfig(**plain)
    config.check()
    return config


def parse_args(argv: Sequence[str]) -> RecordCommandConfig:
    """``key=value`` strings to a checked `RecordCommandConfig` (`compose_config`, then `to_config`).

    Raises:
        ValueError: a bad key or value, naming it.
    """
    return to_config(compose_config(argv), argv)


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


def build(cfg: RecordCommandConfig) -> tuple[Any, Policy, str]:
    """The env and the policy ``cfg`` describes, and a description; every check happens here.

    Raises:
        ValueError / CheckpointError: unknown policy or task key, missing or unusable checkpoint, incompatible task.
    """
    import torch

    import hgap_mj
    from hgap_mj.algos.checkpoint import load_checkpoint
    from hgap_mj.algos.config import to_plain

    torch.set_num_threads(cfg.threads)
    ckpt = None
    policy_name = cfg.policy
    if cfg.checkpoint is not None:
        if policy_name not in (None, "checkpoint"):
            raise ValueError(f"give either checkpoint=<path> or policy={policy_name}, not both")
        ckpt = load_checkpoint(cfg.checkpoint)
    elif policy_name is None:
        policy_name = "scripted"
    valid = [*BUILTIN, *untrained_names()]
    if ckpt is None and policy_name not in valid:
        raise ValueError(f"unknown policy {policy_name!r}; choose one of: {', '.join(valid)}, "
                         "or pass checkpoint=<path>")

    spec = dict(cfg.task or {})
    name = spec.pop("name", None)
    if name is None:  # the checkpoint's task, the given keys set on it
        if ckpt is None:
            raise ValueError("task has no 'name': give task=<preset> (tasks/*.yaml), or a checkpoint to take it from")
        changed = dict(spec)
        saved = dict(ckpt["task"])
        name = saved.pop("name")
        spec = {**saved, **spec}
    else:
        preset = to_plain(dataclasses.asdict(hgap_mj.load_task(name)))
        changed = {k: v for k, v in spec.items() if k in preset and preset[k] != to_plain(v)}
    env = hgap_mj.make_vec_env(name, 1, nthread=cfg.threads, seed=cfg.seed, **spec)
    if ckpt is not None:
        policy = from_checkpoint(ckpt, cfg.checkpoint, env)
    elif policy_name in BUILTIN:
        policy = Policy(name=f"{policy_name} controller", controller=policy_name)
    else:
        policy = untrained(policy_name.removesuffix("-untrained"), env, cfg.seed)
    policy.deterministic = cfg.deterministic
    desc = (f"Policy: **{policy.name}**" + (f" (`{cfg.checkpoint}`)" if cfg.checkpoint else "")
            + f", {'deterministic' if cfg.deterministic else 'sampled'}; task `{name}`"
            + (f" with overrides `{changed}`" if changed else "")
            + f"; seed {cfg.seed}; opponents: {env.task.opponent} ({env.task.opponent_difficulty}).")
    return env, policy, desc


def run(cfg: RecordCommandConfig) -> tuple[Path, list[Episode], dict[str, float]]:
    """Checks ``cfg``, prints it in full (task resolved), records, writes; returns path, episodes, timings (s)."""
    from hgap_mj.algos.config import to_plain

    cfg.check()
    out = check_output_path(cfg.out)
    env, policy, desc = build(cfg)
    shown = {**dataclasses.asdict(cfg), "task": to_plain(dataclasses.asdict(env.task))}
    print(f"--- config ---\n{OmegaConf.to_yaml(OmegaConf.create(shown))}--------------")
    t0 = time.perf_counter()
    episodes = record_episodes(env, policy, cfg.episodes, cfg.seed, cfg.max_steps)
    t1 = time.perf_counter()
    title = f"{env.task.name}: {policy.name}"
    write_recording(out, SceneInfo.from_env(env), episodes, title=title, description=desc,
                    trail_stride=cfg.trail_stride, edge_min=cfg.edge_min)
    t2 = time.perf_counter()
    return out, episodes, {"simulate_s": t1 - t0, "write_s": t2 - t1}


def _record(config: Callable[[], RecordCommandConfig]) -> int:
    """Runs `run` on ``config()`` and reports; a bad config, checkpoint or path is one ``error:`` line (exit 2)."""
    from hgap_mj.algos.checkpoint import CheckpointError

    try:
        out, episodes, times = run(config())
    except (ValueError, CheckpointError, RecordingError) as err:
        print(f"error: {err}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:  # the atomic write has removed its temporary file
        return 130
    steps = sum(e.length for e in episodes)
    for e in episodes:
        print(f"episode {e.index}: {e.length} steps, {'won' if e.won else ('lost/draw' if e.done else 'cut')}, "
              f"return {e.episode_return:.2f}")
    size = out.stat().st_size
    print(f"wrote {out} ({size / 1024:.0f} KiB for {steps} steps; simulate {times['simulate_s']:.2f} s, "
          f"write {times['write_s']:.2f} s)")
    print(f"open it with: python -m viz.play {out}")
    return 0


@hydra.main(version_base=None, config_path=str(CONF), config_name="record")
def _hydra_main(cfg: DictConfig) -> None:
    """The task function of Hydra's own command line (``-m``, ``--config-dir`` ...): the same recording."""
    from hydra.core.hydra_config import HydraConfig

    code = _record(lambda: to_config(cfg, HydraConfig.get().overrides.task))
    if code:
        sys.exit(code)


def main(argv: Sequence[str] | None = None) -> int:
    """``python -m viz.record key=value ...``; returns the exit status (0 written, 2 bad input).

    Plain ``key=value`` arguments are composed with `compose_config` so that a bad one gets a clear
    ``error:`` line; any ``-`` flag (``--help``, ``--cfg job``, ``--info``, ``-m`` ...) goes to Hydra.
    """
    args = list(sys.argv[1:] if argv is None else argv)
    if not any(a.startswith("-") for a in args):
        return _record(lambda: parse_args(args))
    register_configs()
    saved = sys.argv
    sys.argv = [saved[0] if saved else "viz.record", *args]
    try:
        _hydra_main()
    except SystemExit as exit_:
        return exit_.code if isinstance(exit_.code, int) else (0 if exit_.code is None else 1)
    finally:
        sys.argv = saved
    return 0


if __name__ == "__main__":
    sys.exit(main())
