"""Training algorithms (``hgap_mj.algos.mappo``, ``hgap_mj.algos.maddpg``) on one shared runner
(``hgap_mj.algos.experiment``), with shared acting, buffers, normalisers, checkpoints, evaluation and run logging."""

from hgap_mj.algos.checkpoint import CheckpointError, load_checkpoint, save_checkpoint
from hgap_mj.algos.evaluation import EvalResult, evaluate_policy
from hgap_mj.algos.config import EvalConfig
from hgap_mj.algos.experiment import train
from hgap_mj.algos.maddpg import MADDPG, MADDPGConfig
from hgap_mj.algos.mappo import MAPPO, MAPPOConfig

__all__ = ["MADDPG", "MADDPGConfig", "MAPPO", "CheckpointError", "EvalConfig", "EvalResult", "MAPPOConfig",
           "evaluate_policy", "load_checkpoint", "save_checkpoint", "train"]
