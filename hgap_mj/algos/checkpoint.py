"""Checkpoints: atomic writes, safe loads, and compatibility checks with clear messages.

A checkpoint is a plain dict of tensors and plain metadata (str, int, float, bool, None, lists,
dicts), saved with ``torch.save`` and loaded with ``torch.load(..., weights_only=True)``: a shared
checkpoint is untrusted input, and loading it executes no code (DESIGN §2). Keys:

* ``format`` (``"hgap_mj.checkpoint"``), ``version``, ``algo`` (``"mappo"``);
* ``model``: ``{"name", "config"}`` of the agent network (config without feature names);
* ``critic``: ``{"name", "config"}`` of the critic;
* ``feature_names``: ``{"own": [...], "entities": [...]}`` of the task it was trained on;
* ``obs_dims``: ``{"own_dim", "entity_dim", "num_entities", "num_agents"}``;
* ``task``: the full task spec; ``config``: the full trainer config;
* ``progress``: iteration, env steps, best evaluation so far;
* ``actor``, ``critic_state``, ``actor_optim``, ``critic_optim``, ``value_norm``: state dicts;
* ``rng``: torch's global RNG state (the trainer re-derives its other streams from the seed).
"""

from __future__ import annotations

import os
import tempfile
from pathlib import Path
from typing import Any

import torch

FORMAT = "hgap_mj.checkpoint"
VERSION = 1
REQUIRED_KEYS = ("format", "version", "algo", "model", "critic", "feature_names", "obs_dims", "task", "config",
                 "progress", "actor")
ENTITY_SET_MODELS = ("hgap", "hpn", "updet", "deepset")
"""Nets whose parameters do not depend on the entity count M: one checkpoint runs on any team size."""


class CheckpointError(ValueError):
    """A checkpoint that cannot be used here; the message names the problem and the fix."""


def save_checkpoint(path: str | Path, payload: dict[str, Any]) -> None:
    """Writes ``payload`` atomically: to a temporary file in the same folder, fsync, then ``os.replace``.

    A crash or Ctrl-C during the write leaves the previous file intact.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        with os.fdopen(fd, "wb") as f:
            torch.save(payload, f)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def load_checkpoint(path: str | Path) -> dict[str, Any]:
    """Loads a checkpoint without executing code (``weights_only=True``) and checks its layout.

    Raises:
        CheckpointError: Missing file, truncated or corrupt file, a file with pickled objects, or a
            dict that is not an hgap_mj checkpoint.
    """
    path = Path(path)
    if not path.is_file():
        raise CheckpointError(f"checkpoint {str(path)!r} does not exist; pass the path of a .pt file "
                              "(e.g. runs/<task>/<model>/<run>/checkpoints/best.pt)")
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
    missing = [k for k in REQUIRED_KEYS if k not in ckpt]
    if missing:
        raise CheckpointError(f"checkpoint {str(path)!r} lacks {missing}; it is incomplete")
    return ckpt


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


def load_weights(module: torch.nn.Module, state: dict[str, Any], path: str | Path, what: str) -> None:
    """``module.load_state_dict(state)``, turning a mismatch into a ``CheckpointError``."""
    try:
        module.load_state_dict(state)
    except RuntimeError as err:
        raise CheckpointError(f"the {what} weights in {str(path)!r} do not fit this network: "
                              f"{str(err).splitlines()[0]}") from None


def observation_space(own_dim: int, num_entities: int, entity_dim: int) -> Any:
    """The per-agent observation space (DESIGN §2) for the given sizes, as a ``gymnasium.spaces.Dict``."""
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
