"""Training algorithms: MAPPO (``hgap_mj.algos.mappo``), with shared buffers, normalisers, checkpoints,
evaluation and run logging."""

from hgap_mj.algos.checkpoint import CheckpointError, load_checkpoint, save_checkpoint
from hgap_mj.algos.evaluation import EvalResult, evaluate_policy
from hgap_mj.algos.mappo import EvalConfig, MAPPOConfig, train

__all__ = ["CheckpointError", "EvalConfig", "EvalResult", "MAPPOConfig", "evaluate_policy", "load_checkpoint",
           "save_checkpoint", "train"]
