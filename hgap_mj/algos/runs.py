"""Run directories, resume and transfer, in one place.

A new run gets ``runs/<task>/<algo>/<model>/<seed>-<time>`` (never a non-empty one); ``resume=true`` continues the
same algorithm with the same config up to ``RESUME_MAY_CHANGE`` (bit-exact at the same thread counts), and
``init_from`` transfers any algorithm's actor (and what its own algorithm's checkpoint holds besides). Checkpoints
are assembled here (actor + the algorithm's ``state_dict()`` + torch's RNG), all on the CPU.
"""

from __future__ import annotations

import copy
import dataclasses
import datetime as _dt
from pathlib import Path
from typing import Any

import torch

from hgap_mj.algos.checkpoint import (
    FORMAT,
    VERSION,
    CheckpointError,
    check_compatible,
    check_layout,
    check_model_config,
    load_checkpoint,
    load_weights,
)
from hgap_mj.algos.config import Algorithm, ExperimentConfig, to_plain
from hgap_mj.env import TaskSpec, VecEnv
from hgap_mj.provenance import KEYS as PROVENANCE_KEYS
from hgap_mj.provenance import provenance
from hgap_mj.nets import AgentNet
from hgap_mj.nets.critics import Critic

RESUME_MAY_CHANGE = ("resume", "run_dir", "init_from", "total_steps", "eval", "record", "checkpoint_every",
                     "env_threads", "progress", "tensorboard", "ray", *PROVENANCE_KEYS)
"""Config keys a resumed run may change; any other difference is an error (it would not be the same run).
``total_steps`` may grow to extend a run (an LR schedule then differs from the original one). The physics
does not depend on ``env_threads``; torch's reductions do depend on ``torch_threads`` and ``device``, which must
stay. ``ray`` says where the workers run (a run may move to another cluster); ``num_workers`` must stay. The
provenance keys (``hgap_mj.provenance``) say which code ran the run's last part."""


def resolved_config(cfg: ExperimentConfig, task: TaskSpec, actor: AgentNet, critic: Critic) -> dict[str, Any]:
    """The full config as plain data: every task, model and critic key spelled out, and the code's provenance
    (``commit``, ``dirty``, ``versions``)."""
    d = to_plain(dataclasses.asdict(cfg))
    d["task"] = to_plain(dataclasses.asdict(task))
    d["model"] = {"name": actor.name, **{k: v for k, v in actor.config.items() if k != "feature_names"}}
    d["critic"] = {"name": critic.name, **{k: v for k, v in critic.config.items() if k != "feature_names"}}
    return {**d, **provenance()}


def host_copy(x: Any) -> Any:
    """A deep copy with every tensor on the CPU: checkpoints hold no device memory and load on any device."""
    if isinstance(x, dict):
        return {k: host_copy(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return type(x)(host_copy(v) for v in x)
    if isinstance(x, torch.Tensor):
        return x.detach().to("cpu", copy=True)
    return copy.deepcopy(x)


def make_checkpoint(resolved: dict[str, Any], env: VecEnv, algo: Algorithm, progress: dict[str, Any]) -> dict[str, Any]:
    """A self-contained checkpoint dict (tensors, all on the CPU, and plain metadata only)."""
    return host_copy({
        "format": FORMAT, "version": VERSION, "algo": algo.name,
        "model": {"name": resolved["model"]["name"], "config": {k: v for k, v in resolved["model"].items() if k != "name"}},
        "critic": {"name": resolved["critic"]["name"], "config": {k: v for k, v in resolved["critic"].items() if k != "name"}},
        "feature_names": env.feature_names(),
        "obs_dims": {"own_dim": env.own_dim, "entity_dim": env.entity_dim, "num_entities": env.num_entities,
                     "num_agents": env.num_agents},
        "task": resolved["task"], "config": resolved, "progress": dict(progress),
        "actor": algo.actor.state_dict(), **algo.state_dict(),
        "rng": {"torch": torch.get_rng_state()},
    })


def default_run_dir(task: str, algo: str, model: str, seed: int) -> Path:
    """``runs/<task>/<algo>/<model>/<seed>-<YYYYmmdd-HHMMSS>``, with a ``-k`` suffix if that exists already."""
    base = Path("runs") / task / algo / model / f"{seed}-{_dt.datetime.now():%Y%m%d-%H%M%S}"
    path, k = base, 1
    while path.exists():
        path, k = base.with_name(f"{base.name}-{k}"), k + 1
    return path


def find_run_to_resume(task: str, algo: str, model: str, seed: int) -> Path:
    """The latest ``runs/<task>/<algo>/<model>/<seed>-*`` with a checkpoints/last.pt: never another algorithm's.

    Raises:
        CheckpointError: If there is none.
    """
    parent = Path("runs") / task / algo / model
    runs = sorted((p for p in parent.glob(f"{seed}-*") if (p / "checkpoints" / "last.pt").is_file()),
                  key=lambda p: (p / "checkpoints" / "last.pt").stat().st_mtime)
    if not runs:
        raise CheckpointError(f"resume=true found no run with checkpoints/last.pt under {parent}/{seed}-*; "
                              "pass run_dir=<the run's directory>")
    return runs[-1]


TASK_DEFAULTS = to_plain(dataclasses.asdict(TaskSpec()))
"""Every task key's default: a key that TaskSpec gained after a run started (``task.sim``) is absent from the run's
config, and resuming it at its default continues the same run."""
NEWER_DEFAULTS = {"device": "cpu", "distributed": "none", "num_workers": 1, "learn_processes": 1}
"""Config keys added after runs were started, with the value those runs had: such a run resumes at that value."""


def canonical_task(task: dict[str, Any]) -> dict[str, Any]:
    """A run's task config as the full spec it resolves to, so that spellings of one task compare equal (flat
    scenario keys of earlier versions against ``rules``); as given if it no longer resolves."""
    try:
        return to_plain(dataclasses.asdict(TaskSpec.from_config(task)))
    except ValueError:
        return task


def check_resume(saved: dict[str, Any], now: dict[str, Any], path: Path) -> None:
    """Raises unless ``now`` equals the checkpoint's config up to ``RESUME_MAY_CHANGE`` keys, and keys newer than the
    run at their defaults (``TASK_DEFAULTS``, ``NEWER_DEFAULTS``).

    Differences inside a group (``task``, ``model``, ``critic``) are named key by key (``task.sight_radius``).
    """
    diff = []
    for k in sorted(set(saved) | set(now)):
        a, b = saved.get(k), now.get(k)
        if k == "task" and isinstance(a, dict) and isinstance(b, dict):
            a, b = canonical_task(a), canonical_task(b)
        if k in RESUME_MAY_CHANGE or a == b or (k not in saved and k in NEWER_DEFAULTS and b == NEWER_DEFAULTS[k]):
            continue
        if isinstance(a, dict) and isinstance(b, dict):
            diff += [f"{k}.{sub}: {a.get(sub)!r} (run) vs {b.get(sub)!r} (now)"
                     for sub in sorted(set(a) | set(b)) if a.get(sub) != b.get(sub)
                     and not (k == "task" and sub not in a and b.get(sub) == TASK_DEFAULTS.get(sub))]
        elif k not in saved and k in NEWER_DEFAULTS:
            diff.append(f"{k}: not in the run's config (it predates the key; the run had {NEWER_DEFAULTS[k]!r}) vs "
                        f"{b!r} (now): pass {k}={NEWER_DEFAULTS[k]}")
        else:
            diff.append(f"{k}: {a!r} (run) vs {b!r} (now)")
    if diff:
        raise CheckpointError(
            f"resume=true continues {str(path)!r} with the config it was started with, but these differ:\n  "
            + "\n  ".join(diff)
            + "\nDrop those overrides to resume, or start a new run (init_from=<checkpoint> starts from its weights)"
        )


def resume_run(run_dir: Path, algo: Algorithm, resolved: dict[str, Any]) -> dict[str, Any]:
    """Loads ``run_dir``'s last.pt into ``algo`` and torch's RNG, sets ``resolved``'s init_from to the run's own;
    returns the checkpoint's progress.

    Raises:
        CheckpointError: No last.pt, another algorithm's run, another config, or a state that does not fit.
    """
    last = run_dir / "checkpoints" / "last.pt"
    if not last.is_file():
        raise CheckpointError(f"resume=true: {str(run_dir)!r} holds no checkpoints/last.pt, so there is no run to "
                              "continue there; pass run_dir=<a run directory with checkpoints/last.pt>, or drop "
                              "resume=true to start a new run")
    ckpt = load_checkpoint(last)
    if ckpt["algo"] != algo.name:
        raise CheckpointError(
            f"resume=true: {str(last)!r} is a {ckpt['algo']} run, not {algo.name}; continue it with "
            f"python -m train.{ckpt['algo']} resume=true run_dir={run_dir}, or start a new {algo.name} run "
            "(init_from=<checkpoint> starts from its actor)")
    check_layout(ckpt, last, (*algo.state_keys, "rng"))
    check_resume(ckpt["config"], resolved, last)
    resolved["init_from"] = ckpt["config"].get("init_from")  # the weights the run began from, kept across resumes
    load_weights(algo.actor, ckpt["actor"], last, "actor")
    algo.load_state_dict(ckpt, last)
    torch.set_rng_state(ckpt["rng"]["torch"])
    return ckpt["progress"]


def transfer_weights(src: Path, env: VecEnv, algo: Algorithm) -> str:
    """``init_from``: loads a checkpoint's actor for ``env``, and what else the algorithm takes from its own.

    Entity-set nets (hgap, hpn, updet, deepset) load on any team size; gru only on the same M. Another
    algorithm's actor is loaded too (same policy interface), but nothing else of its. Optimiser state
    and progress are never taken over: the new run starts at iteration 0.

    Returns:
        A one-line description of what was loaded.

    Raises:
        CheckpointError: Wrong model, different architecture or features, gru across entity counts.
    """
    ckpt = load_checkpoint(src)
    check_compatible(ckpt, src, env.feature_names(), env.num_entities, env.task.name, model_name=algo.actor.name)
    check_model_config(ckpt, src, {k: v for k, v in algo.actor.config.items() if k != "feature_names"})
    load_weights(algo.actor, ckpt["actor"], src, "actor")
    trained = f"trained on {ckpt['task']['name']!r}"
    if ckpt["algo"] != algo.name:
        return (f"init_from {src}: actor loaded ({trained} by {ckpt['algo']}); everything else starts fresh "
                f"(a {ckpt['algo']} critic is not a {algo.name} one)")
    return f"init_from {src}: actor loaded ({trained}); {algo.transfer(ckpt, src)}"
