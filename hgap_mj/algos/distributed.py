"""Ray rollout workers (``distributed=ray``): K Ray actors step a shard of the arenas each, one learner updates.

Every algorithm runs on them: it supplies a ``Collection`` (how one worker collects its arenas with the shared
collector, and what it sends back); this module starts K generic ``RolloutWorker``s on Ray (a local instance, or
the cluster at ``ray.address``), splits the ``num_envs`` arenas between them and seeds them: worker 0 exactly as
the plain run's env and sampling, so that one worker reproduces the plain run, and each further worker from its
own stream. Each worker takes one CPU, with one mujoco and one torch thread. ``RayRollouts`` is the learner's
side: it sends the actor's weights, and fills the learner's sample store with the shards side by side.
"""

from __future__ import annotations

import os
import warnings
from typing import Any, Protocol

import numpy as np
import torch

from hgap_mj.algos.acting import RolloutStats
from hgap_mj.algos.checkpoint import CheckpointError
from hgap_mj.env import TaskSpec, VecEnv
from hgap_mj.nets import AgentNet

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


class Collection(Protocol):
    """One algorithm's rollouts of a worker's arenas, built on the worker (``cls(cfg, env, seed)``): its actor
    (whose weights come from the learner before every rollout), its ``Runner`` and whatever else its exploration
    keeps between rollouts."""

    arena_axis: int
    """The arena axis of every field ``collect`` returns (and of the learner's sample store)."""
    actor: AgentNet

    def collect(self, **params: Any) -> tuple[dict[str, np.ndarray], RolloutStats]:
        """One rollout (``params``: the learner's per-iteration settings): the sample store's fields and statistics."""
        ...

    def state_dict(self) -> dict[str, Any]:
        """What a checkpoint needs to continue this worker's rollouts exactly."""
        ...

    def load_state_dict(self, state: dict[str, Any]) -> None: ...


class RolloutWorker:
    """A rollout worker (a Ray actor on one CPU): a ``VecEnv`` of ``num_envs`` arenas seeded by ``worker_seed``, and
    the algorithm's ``Collection`` of them."""

    def __init__(self, num_envs: int, worker: int, collection: type[Collection], cfg: Any) -> None:
        torch.set_num_threads(1)  # one CPU per worker
        seed = worker_seed(cfg.seed, worker)
        env = VecEnv(TaskSpec.from_config(cfg.task), num_envs, 1, seed=seed)
        self.collection = collection(cfg, env, seed)

    def ready(self) -> bool:
        return True

    def collect(self, weights: dict[str, torch.Tensor], params: dict[str, Any]
                ) -> tuple[dict[str, np.ndarray], RolloutStats]:
        """One rollout of this worker's arenas with the learner's ``weights``."""
        actor = self.collection.actor
        actor.load_state_dict(weights)
        actor.eval()
        return self.collection.collect(**params)

    def state_dict(self) -> dict[str, Any]:
        return self.collection.state_dict()

    def load_state_dict(self, state: dict[str, Any]) -> None:
        self.collection.load_state_dict(state)


class RayRollouts:
    """The learner's side of ``distributed=ray``: ``cfg.num_workers`` ``RolloutWorker``s, each stepping a shard of
    the ``num_envs`` arenas, whose rollouts fill the learner's sample store side by side (worker k's arenas from
    ``offsets[k]`` on, along the collection's ``arena_axis``)."""

    def __init__(self, collection: type[Collection], cfg: Any, num_envs: int) -> None:
        shards = shard_sizes(num_envs, cfg.num_workers)
        self.offsets = np.cumsum([0, *shards])[:-1].tolist()
        self.axis = collection.arena_axis
        self.workers = start_workers(RolloutWorker, cfg.ray.address, shards, collection, cfg)

    def collect(self, actor: AgentNet, store: Any, **params: Any) -> RolloutStats:
        """Sends ``actor``'s weights (and ``params``) to every worker, runs their rollouts in parallel and fills the
        fields of ``store`` they return."""
        ray = import_ray()
        weights = ray.put({k: v.detach().cpu() for k, v in actor.state_dict().items()})
        results = ray.get([w.collect.remote(weights, params) for w in self.workers])
        with warnings.catch_warnings():  # Ray's arrays are read-only shared memory; they are only copied from
            warnings.filterwarnings("ignore", "The given NumPy array is not writable")
            for (fields, _), b0 in zip(results, self.offsets, strict=True):
                for k, v in fields.items():
                    getattr(store, k).narrow(self.axis, b0, v.shape[self.axis]).copy_(torch.from_numpy(v))
        return RolloutStats.joined([stats for _, stats in results], self.offsets)

    def state_dict(self) -> dict[str, Any]:
        return {"workers": import_ray().get([w.state_dict.remote() for w in self.workers])}

    def load_state_dict(self, state: dict[str, Any]) -> None:
        if len(state["workers"]) != len(self.workers):
            raise CheckpointError(f"the checkpoint holds {len(state['workers'])} rollout workers' state, this run "
                                  f"has {len(self.workers)}; resume with num_workers={len(state['workers'])}")
        import_ray().get([w.load_state_dict.remote(s) for w, s in zip(self.workers, state["workers"], strict=True)])
