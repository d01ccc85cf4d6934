"""Hydra ConfigStore: the trainer schemas and the ``task``, ``model`` and ``critic`` config groups.

Every value Hydra composes is type-checked against a dataclass (BenchMARL style):

* ``<algo>_config``: each trainer's one config dataclass (``ALGORITHMS``; ``mappo_config`` is
  ``hgap_mj.algos.mappo_config.MAPPOConfig``: ``ExperimentConfig``'s shared fields and MAPPO's own).
* ``task/<name>``: one node per preset in ``tasks/*.yaml`` (``hgap_mj.list_tasks()``), typed by a
  schema generated from ``TaskSpec``'s fields and holding the preset's *full* resolved spec, so
  every TaskSpec key can be overridden (``task.opponent=static``) and an unknown key fails.
  Choices and cross-field rules are then checked by ``TaskSpec`` itself before any work starts.
* ``model/<name>``: one node per agent network (``hgap_mj.nets.AGENTS``), typed by the net's own
  config dataclass (minus ``feature_names``, which comes from the env), plus ``name``.
* ``critic/<name>``: likewise for the value critics (``hgap_mj.nets.CRITICS``).
* ``evaluate_config``: ``EvaluateConfig`` below.

The group nodes come from ``hgap_mj.config_nodes``, generated from the dataclasses the code uses, so a field
added there appears on the command line with its default and type, and there is no second copy of any default.
"""

from __future__ import annotations

import dataclasses
import functools
from typing import Any, Optional

from hydra.core.config_store import ConfigStore
from omegaconf import MISSING

from hgap_mj.algos.config import Algorithm, EvalConfig
from hgap_mj.algos.maddpg import MADDPG
from hgap_mj.algos.mappo import MAPPO
from hgap_mj.config_nodes import net_node, task_node
from hgap_mj.env import list_tasks
from hgap_mj.nets import AGENTS, CRITICS

GROUPS = ("task", "model", "critic")
ALGORITHMS: tuple[type[Algorithm], ...] = (MAPPO, MADDPG)
"""The trainers: each has a schema ``<name>_config``, a ``train/conf/<name>.yaml`` and ``python -m train.<name>``."""


@dataclasses.dataclass
class EvaluateConfig:
    """``python -m train.evaluate``: run a checkpoint's policy on a task."""

    checkpoint: str = MISSING
    """Path of the checkpoint (.pt) to evaluate."""
    task: dict[str, Any] = dataclasses.field(default_factory=dict)
    """Task preset and overrides (``task=arena_5v5 task.opponent=static``). Without a preset, the checkpoint's own
    task, with any ``+task.<key>=`` overrides applied to it (``+task.opponent_difficulty=hard``)."""
    eval: EvalConfig = dataclasses.field(default_factory=EvalConfig)
    """Episodes, arenas, determinism and seed (``every``, ``at_start`` and ``stop_at`` are unused here)."""
    seed: int = 0
    """Evaluation seed when ``eval.seed`` is null (episodes use ``seed + 1_000_000``, as in training)."""
    env_threads: int = 0
    """mujoco.batch threads (0: all cores)."""
    torch_threads: int = 0
    """torch threads (0: all cores)."""
    output: Optional[str] = None
    """If set, also write the result as JSON to this path."""


@functools.cache
def register_configs() -> None:
    """Registers every schema and group node in Hydra's ConfigStore (idempotent)."""
    cs = ConfigStore.instance()
    for algorithm in ALGORITHMS:
        cs.store(name=f"{algorithm.name}_config", node=algorithm.config_cls)
    cs.store(name="evaluate_config", node=EvaluateConfig)
    for name in list_tasks():
        cs.store(group="task", name=name, node=task_node(name))
    for name in AGENTS:
        cs.store(group="model", name=name, node=net_node("model", name))
    for name in CRITICS:
        cs.store(group="critic", name=name, node=net_node("critic", name))
