"""hgap-mj: a MuJoCo multi-robot testbed for MARL, with the HGAP policy network.

    import hgap_mj
    env = hgap_mj.make_env("arena_5v5")                 # PettingZoo ParallelEnv, one arena
    vec = hgap_mj.make_vec_env("arena_5v5", num_envs=64)  # batched arrays, the training path
"""

from __future__ import annotations

import os
from typing import Any

# No display is assumed; MuJoCo's GL backend is never used here (recordings go to rerun).
os.environ.setdefault("MUJOCO_GL", "disable")

from hgap_mj.kernels import pin_cpu_kernels  # noqa: E402

pin_cpu_kernels()  # before the first torch op anywhere: one set of kernels on every host (hgap_mj/kernels.py)

from hgap_mj.env import ArenaParallelEnv, TaskSpec, VecEnv, list_tasks, load_task  # noqa: E402


def make_env(task: str, **overrides: Any) -> ArenaParallelEnv:
    """One arena of `task` as a PettingZoo ParallelEnv. Overrides are task keys (see TaskSpec)."""
    return ArenaParallelEnv(load_task(task, **overrides))


def make_vec_env(task: str, num_envs: int, nthread: int = 0, seed: int | None = None, **overrides: Any) -> VecEnv:
    """`num_envs` arenas of `task`, stepped together in C threads (nthread 0: all cores)."""
    return VecEnv(load_task(task, **overrides), num_envs, nthread, seed)


__all__ = ["TaskSpec", "VecEnv", "list_tasks", "load_task", "make_env", "make_vec_env"]
