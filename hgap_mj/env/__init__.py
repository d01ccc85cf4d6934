"""Environment layer: task specs, sensing, engagement, opponents, VecEnv and the PettingZoo adapter."""

from hgap_mj.env.parallel_env import ArenaParallelEnv
from hgap_mj.env.task import TaskSpec, list_tasks, load_task
from hgap_mj.env.vec_env import VecEnv

__all__ = ["ArenaParallelEnv", "TaskSpec", "VecEnv", "list_tasks", "load_task"]
