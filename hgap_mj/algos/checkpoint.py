"""Checkpoints: atomic writes, safe loads, and compatibility checks with clear messages.

A checkpoint is a plain dict of tensors and plain metadata (str, int, float, bool, None, lists,
dicts), saved with ``torch.save`` and loaded with ``torch.load(..., weights_only=True)``: a shared
checkpoint is untrusted input, and loading it executes no code. Keys:

* ``format`` (``"hgap_mj.checkpoint"``), ``version``, ``algo`` (``"mappo"``, the algorithm that wrote it);
* ``model``: ``{"name", "config"}`` of the agent network (config without feature names);
* ``critic``: ``{"name", "config"}`` of the critic;
* ``feature_names``: ``{"own": [...], "entities": [...]}`` of the task it was trained on;
* ``obs_dims``: ``{"own_dim", "entity_dim", "num_entities", "num_agents"}``;
* ``task``: the full task spec; ``config``: the full trainer config;
* ``progress``: iteration, env steps, best evaluation so far;
* ``actor``: its state dict (all that evaluation and recording need, whatever the algorithm);
* ``rng``: torch's global RNG state (the trainer re-derives its other streams from the seed);
* the algorithm's state (``Algorithm.state_keys``; for MAPPO ``critic_state``, ``actor_optim``,
  ``critic_optim``, ``value_norm`` and ``runner``: the env state, hidden states and action RNG of the
  running rollout, for exact resume; for MADDPG ``critic_state``, ``target_actor``, ``target_critic``, both
  optimisers, ``runner`` and ``pending``, the sequences being collected, but not the replay buffer);
* ``sha256``: ``content_digest`` of everything else. A file whose content no longer matches (a bad copy,
  flipped bits) is refused on load instead of failing later with NaN actions.

Loading checks the digest, then the type of every key the code reads (``check_layout``) and bounds the
architecture sizes (``MAX_ARCH_SIZE``) before any network is built from them.
"""

from __future__ import annotations

import contextlib
import dataclasses
import hashlib
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import torch

from hgap_mj.atomic import atomic_path

FORMAT = "hgap_mj.checkpoint"
VERSION = 2
REQUIRED_KEYS = ("format", "version", "algo", "model", "critic", "feature_names", "obs_dims", "task", "config",
                 "progress", "actor")
"""What every checkpoint holds, whatever the algorithm (evaluation needs only these); resuming also needs the
algorithm's ``state_keys`` and ``rng``."""
MAX_ARCH_SIZE = 4096
"""Upper bound on every architecture size read from a checkpoint (widths, ranks, layer and head counts,
observation sizes): a crafted ``hidden_dim=2**22`` would otherwise try to allocate terabytes."""
ENTITY_SET_MODELS = ("hgap", "hpn", "updet", "deepset")
"""Nets whose parameters do not depend on the entity count M: one checkpoint runs on any team size."""


class CheckpointError(ValueError):
    """A checkpoint that cannot be used here; the message names the problem and the fix."""


def save_checkpoint(path: str | Path, payload: dict[str, Any]) -> None:
    """Writes ``payload`` atomically (``atomic.atomic_path``): a crash or Ctrl-C during the write leaves the
    previous file intact."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    payload = {k: v for k, v in payload.items() if k != "sha256"}
    payload["sha256"] = content_digest(payload)
    with atomic_path(path) as tmp:
        torch.save(payload, tmp)


def content_digest(payload: dict[str, Any]) -> str:
    """SHA-256 over a canonical walk of ``payload``: key paths, types, tensor dtypes, shapes and bytes."""
    h = hashlib.sha256()

    def walk(key: str, v: Any) -> None:
        if isinstance(v, dict):
            h.update(f"{key}{{{len(v)}".encode())
            for k in sorted(v, key=str):
                walk(f"{key}.{k}", v[k])
        elif isinstance(v, (list, tuple)):  # torch.load may return either
            h.update(f"{key}[{len(v)}".encode())
            for i, e in enumerate(v):
                walk(f"{key}[{i}]", e)
        elif isinstance(v, torch.Tensor):
            t = v.detach().cpu().contiguous()
            h.update(f"{key}:{t.dtype}:{tuple(t.shape)}".encode())
            h.update(t.reshape(-1).view(torch.uint8).numpy().tobytes())
        else:
            h.update(f"{key}={type(v).__name__}:{v!r}".encode())

    walk("", payload)
    return h.hexdigest()


def load_checkpoint(path: str | Path) -> dict[str, Any]:
    """Loads a checkpoint without executing code (``weights_only=True``) and checks its layout.

    Raises:
        CheckpointError: Missing file, truncated or corrupt file, a file with pickled objects, or a
            dict that is not an hgap_mj checkpoint.
    """
    path = Path(path)
    if path.is_dir():
        hint = next((c for c in (path / "checkpoints" / "best.pt", path / "best.pt", path / "checkpoints" / "last.pt",
                                 path / "last.pt") if c.is_file()), None)
        raise CheckpointError(f"checkpoint {str(path)!r} is a directory; pass the path of a .pt file"
                              + (f", e.g. {hint}" if hint else " (runs/<task>/<algo>/<model>/<run>/checkpoints/best.pt)"))
    if not path.is_file():
        raise CheckpointError(f"checkpoint {str(path)!r} does not exist; pass the path of a .pt file "
                              "(e.g. runs/<task>/<algo>/<model>/<run>/checkpoints/best.pt)")
    try:
        ckpt = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as err:  # noqa: BLE001 - torch raises RuntimeError, pickle/EOF/zip errors alike
        text = str(err)
        if "Weights only load failed" in text or "weights_only" in text:
            raise CheckpointError(
                f"checkpoint {str(path)!r} contains pickled Python objects, which are not loaded for safety "
                "(weights_only=True); only hgap_mj checkpoints of tensors and plain metadata are accepted"
            ) from None
        raise CheckpointError(
            f"checkpoint {str(path)!r} is truncated or corrupt ({type(err).__name__}: {text.splitlines()[0] if text else ''}); "
            f"it was probably copied or written partially ({path.stat().st_size} bytes). Use the run's "
            "checkpoints/last.pt or best.pt, or copy the file again"
        ) from None
    if not isinstance(ckpt, dict) or ckpt.get("format") != FORMAT:
        raise CheckpointError(f"{str(path)!r} is not an hgap_mj checkpoint (no format={FORMAT!r} entry)")
    if ckpt.get("version") != VERSION:
        raise CheckpointError(f"checkpoint {str(path)!r} has format version {ckpt.get('version')}, this code reads "
                              f"version {VERSION}")
    if ckpt.get("sha256") != content_digest({k: v for k, v in ckpt.items() if k != "sha256"}):
        raise CheckpointError(
            f"checkpoint {str(path)!r} is corrupt: its content does not match the SHA-256 stored when it was written "
            "(a bad copy or a disk error changed it). Use another checkpoint of the run (checkpoints/last.pt or "
            "best.pt), or copy the file again"
        )
    check_layout(ckpt, path, REQUIRED_KEYS)
    return ckpt


def check_layout(ckpt: dict[str, Any], path: str | Path, keys: tuple[str, ...]) -> None:
    """Checks that ``keys`` are present with the types the code reads, and bounds the architecture sizes.

    Raises:
        CheckpointError: Naming the first missing or mistyped key (``progress.iteration``, ...).
    """
    def fail(key: str, want: str, got: Any = None, missing: bool = False) -> None:
        what = "lacks" if missing else f"has {type(got).__name__} {got!r:.60} for"
        raise CheckpointError(f"checkpoint {str(path)!r} {what} {key!r} (expected {want}); it is incomplete or "
                              "was not written by hgap_mj. Use another checkpoint of the run")

    def need(key: str, value: Any, types: type | tuple[type, ...], want: str) -> None:
        if not isinstance(value, types) or isinstance(value, bool):  # bool is an int, but never a valid one here
            fail(key, want, value)

    for key in keys:
        if key not in ckpt:
            fail(key, "present", missing=True)
    layout: dict[str, tuple[type | tuple[type, ...], str]] = {
        "algo": (str, "a string"), "model": (dict, "a dict"), "critic": (dict, "a dict"),
        "feature_names": (dict, "a dict"), "obs_dims": (dict, "a dict"), "task": (dict, "a dict"),
        "config": (dict, "a dict"), "progress": (dict, "a dict"), "actor": (dict, "a state dict"),
        "critic_state": (dict, "a state dict"), "actor_optim": (dict, "an optimiser state dict"),
        "critic_optim": (dict, "an optimiser state dict"), "value_norm": (dict, "a dict"), "rng": (dict, "a dict"),
        "runner": (dict, "a dict"),
    }
    for key in keys:
        if key in layout:
            need(key, ckpt[key], *layout[key])
    for net in ("model", "critic"):
        for sub, types, want in (("name", str, "a string"), ("config", dict, "a dict")):
            if sub not in ckpt[net]:
                fail(f"{net}.{sub}", want, missing=True)
            need(f"{net}.{sub}", ckpt[net][sub], types, want)
        for k, v in ckpt[net]["config"].items():  # sizes are bounded before any network is built from them
            if isinstance(v, int) and not isinstance(v, bool) and (k.endswith(("_dim", "_rank")) or k.startswith("num_")):
                if not 1 <= v <= MAX_ARCH_SIZE:
                    raise CheckpointError(f"checkpoint {str(path)!r} has {net}.config.{k}={v}, outside 1..{MAX_ARCH_SIZE}; "
                                          "it was not written by hgap_mj training. Use another checkpoint")
    for k in ("own_dim", "entity_dim", "num_entities", "num_agents"):
        v = ckpt["obs_dims"].get(k)
        need(f"obs_dims.{k}", v, int, "an int")
        if not 1 <= v <= MAX_ARCH_SIZE:
            raise CheckpointError(f"checkpoint {str(path)!r} has obs_dims.{k}={v}, outside 1..{MAX_ARCH_SIZE}")
    for k in ("own", "entities"):
        names = ckpt["feature_names"].get(k)
        if not isinstance(names, (list, tuple)) or not all(isinstance(n, str) for n in names):
            fail(f"feature_names.{k}", "a list of strings", names)
    for k in ("iteration", "env_steps"):
        need(f"progress.{k}", ckpt["progress"].get(k), int, "an int")
    if "name" not in ckpt["task"] or not isinstance(ckpt["task"]["name"], str):
        fail("task.name", "a string", ckpt["task"].get("name"))
    for k, v in ckpt["actor"].items():
        if not isinstance(v, torch.Tensor):
            fail(f"actor.{k}", "a tensor", v)


def check_compatible(
    ckpt: dict[str, Any], path: str | Path, feature_names: dict[str, list[str]], num_entities: int, task_name: str,
    model_name: str | None = None,
) -> None:
    """Checks that the checkpoint's policy can run on a task with these features and entity count.

    Args:
        ckpt: A loaded checkpoint.
        path: Its path (for messages).
        feature_names: ``env.feature_names()`` of the target task.
        num_entities: ``M`` of the target task.
        task_name: Target task name (for messages).
        model_name: If given, the model the caller expects (``model=...``).

    Raises:
        CheckpointError: Wrong model, different feature layout, or a different M for a net whose
            parameters depend on M (gru).
    """
    path, have = str(path), ckpt["model"]["name"]
    if model_name is not None and model_name != have:
        raise CheckpointError(
            f"checkpoint {path!r} holds a {have!r} policy but model={model_name} was requested; "
            f"pass model={have} (the checkpoint fixes the architecture)"
        )
    for key in ("own", "entities"):
        want, got = list(ckpt["feature_names"][key]), list(feature_names[key])
        if want != got:
            only_ckpt = [n for n in want if n not in got]
            only_task = [n for n in got if n not in want]
            raise CheckpointError(
                f"task {task_name!r} is incompatible with checkpoint {path!r}: its {key!r} features differ "
                f"({len(got)} columns vs {len(want)} in the checkpoint; only in checkpoint: {only_ckpt or '-'}, "
                f"only in task: {only_task or '-'}{'; same names in another order' if sorted(want) == sorted(got) else ''}). "
                f"Use a task with the checkpoint's feature layout (it was trained on {ckpt['task'].get('name')!r}), "
                "e.g. the same lidar_rays"
            )
    trained_m = int(ckpt["obs_dims"]["num_entities"])
    if have not in ENTITY_SET_MODELS and trained_m != num_entities:
        raise CheckpointError(
            f"checkpoint {path!r} is a {have!r} policy built for M={trained_m} entity rows, but task {task_name!r} "
            f"has M={num_entities}: gru flattens the entity rows into a fixed-size input layer and has one "
            "engagement logit per row, so its parameter count depends on M and it cannot change team sizes. "
            f"Use a task with M={trained_m}, or train an entity-set net ({', '.join(ENTITY_SET_MODELS)}) for transfer"
        )


def policy_from_checkpoint(ckpt: dict[str, Any], path: str | Path, env: Any) -> Any:
    """Builds the checkpoint's agent network for ``env`` (a VecEnv) and loads its weights.

    Raises:
        CheckpointError: If the task is incompatible (see ``check_compatible``) or the weights do not fit.
    """
    from hgap_mj.nets import build_agent

    check_compatible(ckpt, path, env.feature_names(), env.num_entities, env.task.name)
    space = observation_space(env.own_dim, env.num_entities, env.entity_dim)
    actor = build_agent(ckpt["model"]["name"], space, feature_names=env.feature_names(), **ckpt["model"]["config"])
    load_weights(actor, ckpt["actor"], path, "actor")
    return actor


@contextlib.contextmanager
def restoring(path: str | Path, what: str) -> Iterator[None]:
    """Turns any mismatch while loading ``what`` (optimiser, normaliser, rollout state) into a ``CheckpointError``."""
    try:
        yield
    except (KeyError, ValueError, RuntimeError, TypeError) as err:
        raise CheckpointError(f"checkpoint {str(path)!r}: its {what} does not fit this run ({type(err).__name__}: "
                              f"{err}); it is damaged or from another version. Start a new run "
                              "(init_from=<checkpoint> keeps its weights)") from None


def load_weights(module: torch.nn.Module, state: dict[str, Any], path: str | Path, what: str) -> None:
    """``module.load_state_dict(state)``, turning a mismatch into a ``CheckpointError``."""
    try:
        module.load_state_dict(state)
    except RuntimeError as err:
        raise CheckpointError(f"the {what} weights in {str(path)!r} do not fit this network: "
                              f"{str(err).splitlines()[0]}") from None


def same_critic(ckpt: dict[str, Any], critic: torch.nn.Module) -> bool:
    """Whether the checkpoint's critic has ``critic``'s name and config (its feature names aside), so that
    ``init_from`` can load its weights. A key that an older checkpoint lacks has its default value."""
    mine = {k: v for k, v in critic.config.items() if k != "feature_names"}
    defaults = {f.name: f.default for f in dataclasses.fields(critic.config_cls) if f.name in mine}
    return (ckpt["critic"]["name"] == critic.name
            and {**defaults, **ckpt["critic"]["config"]} == mine)


def observation_space(own_dim: int, num_entities: int, entity_dim: int) -> Any:
    """The per-agent observation space for the given sizes, as a ``gymnasium.spaces.Dict``."""
    import numpy as np
    from gymnasium import spaces

    return spaces.Dict({
        "own": spaces.Box(-np.inf, np.inf, (own_dim,), np.float32),
        "entities": spaces.Box(-np.inf, np.inf, (num_entities, entity_dim), np.float32),
        "entity_mask": spaces.MultiBinary(num_entities),
        "engage_mask": spaces.MultiBinary(num_entities + 1),
    })


def check_model_config(ckpt: dict[str, Any], path: str | Path, model_cfg: dict[str, Any]) -> None:
    """Checks that ``model_cfg`` (the run's ``model.*`` keys) builds the checkpoint's architecture.

    Keys starting with ``init_`` (initialisation only) may differ.

    Raises:
        CheckpointError: Listing every differing key and the value to pass.
    """
    saved = ckpt["model"]["config"]
    # initialisation-only settings (init_*) do not matter: the weights come from the checkpoint
    diff = {k: (saved.get(k), v) for k, v in model_cfg.items()
            if k in saved and saved.get(k) != v and not k.startswith("init_")}
    if diff:
        fixes = " ".join(f"model.{k}={a}" for k, (a, _) in diff.items())
        raise CheckpointError(
            f"checkpoint {str(path)!r} has a different {ckpt['model']['name']!r} architecture: "
            + ", ".join(f"{k}={a} (this run: {b})" for k, (a, b) in diff.items())
            + f"; pass {fixes}"
        )
