"""Ray rollout workers (``distributed=ray``): K Ray actors step a shard of the arenas each, one learner updates.

An algorithm that supports it (MAPPO) defines the worker class; this module starts K of them on Ray (a local
instance, or the cluster at ``ray.address``), splits the ``num_envs`` arenas between them and seeds them:
worker 0 exactly as the plain run's env and sampling, so that one worker reproduces the plain run, and each
further worker from its own stream. Each worker takes one CPU, with one mujoco and one torch thread.
"""

from __future__ import annotations

import os
from typing import Any

import numpy as np

READY_TIMEOUT_S = 300.0
"""How long the workers may take to start (import torch and mujoco, build their env) before the run gives up."""


def import_ray() -> Any:
    """The ``ray`` module, or an ImportError that says how to install it."""
    try:
        import ray
    except ImportError:
        raise ImportError('distributed=ray needs Ray: pip install -e ".[ray]" (or pip install ray==2.61.0)') from None
    return ray


def shard_sizes(num_envs: int, num_workers: int) -> list[int]:
    """Near-equal arena counts of the workers, in order (the first ones take the remainder)."""
    return [len(s) for s in np.array_split(np.arange(num_envs), num_workers)]


def worker_seed(seed: int, worker: int) -> int:
    """Worker 0 takes the run's seed (its arenas and sampling are the plain run's); worker k > 0 an independent
    stream derived from ``(seed, k)``."""
    if worker == 0:
        return seed
    return int(np.random.SeedSequence([seed, 3, worker]).generate_state(1, np.uint32)[0])


def ensure_ray(address: str | None, cpus: int) -> Any:
    """The ``ray`` module, connected: to the running instance if there is one, else to the cluster at ``address``,
    else to a new local instance with at least ``cpus`` CPUs (one per worker, more than the cores if asked)."""
    ray = import_ray()
    if not ray.is_initialized():
        if address is None:  # workers at Ray's default niceness (15) starve beside any other job; here they are
            # the critical path (the learner waits on them), so they run at the driver's priority
            ray.init(num_cpus=max(os.cpu_count() or 1, cpus), include_dashboard=False, log_to_driver=True,
                     _system_config={"worker_niceness": 0})
        else:
            ray.init(address=address, include_dashboard=False, log_to_driver=True)
    return ray


def start_workers(worker_cls: type, address: str | None, shards: list[int], *args: Any) -> list[Any]:
    """Starts one Ray actor of ``worker_cls(num_envs, worker, *args)`` per shard (``ensure_ray``) and waits until
    they are up.

    Raises:
        ImportError: Ray is not installed.
        RuntimeError: The workers did not start within ``READY_TIMEOUT_S`` (not enough free CPUs in the cluster, or
            a worker that failed to build its env), naming the cause.
    """
    ray = ensure_ray(address, len(shards))
    remote = ray.remote(num_cpus=1)(worker_cls)
    workers = [remote.remote(n, k, *args) for k, n in enumerate(shards)]
    try:
        ray.get([w.ready.remote() for w in workers], timeout=READY_TIMEOUT_S)
    except ray.exceptions.GetTimeoutError:
        cpus = ray.cluster_resources().get("CPU", 0)
        raise RuntimeError(f"distributed=ray: {len(shards)} rollout workers (one CPU each) did not start within "
                           f"{READY_TIMEOUT_S:.0f} s; the Ray cluster has {cpus:g} CPUs. Use fewer num_workers or "
                           "a larger cluster (ray.address)") from None
    return workers
