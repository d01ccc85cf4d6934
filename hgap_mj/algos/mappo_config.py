"""MAPPO's hyperparameters: the keys of ``python -m train.mappo`` beyond the shared ``ExperimentConfig``, with
the checks of their ranges."""

from __future__ import annotations

from dataclasses import dataclass

import torch

from hgap_mj.algos.config import ExperimentConfig


@dataclass
class MAPPOConfig(ExperimentConfig):
    """MAPPO's hyperparameters, after the fields every trainer shares (``ExperimentConfig``). The Hydra CLI
    sets the same names (``python -m train.mappo lr_actor=3e-4``)."""

    total_steps: int = 1_024_000
    """Training budget in env steps (40 iterations of 64 arenas × 400 steps), the main command's; the stop rule
    (``eval.stop_at``) can end the run earlier. On arena_5v5 a seed has reached 95% by 384k and another stayed at
    81-84% from 512k on (docs/training_defaults.md). Larger tasks need more."""
    rollout_length: int = 400
    """T, control steps per arena per iteration (a multiple of chunk_length); episodes carry over between
    iterations. 400 (25,600 env steps per iteration at 64 arenas) learned faster per env step on arena_5v5
    than 200 or 50 (docs/training_defaults.md)."""

    gamma: float = 0.99
    """Discount."""
    gae_lambda: float = 0.95
    """GAE λ."""
    epochs: int = 5
    """PPO epochs over each rollout."""
    minibatch_size: int = 4096
    """Agent steps per minibatch, rounded to whole (chunk, arena) units (31 minibatches of a default rollout:
    twice the updates of 8192 per sample, and 4096 learned faster; docs/training_defaults.md)."""
    chunk_length: int = 10
    """L, length of the recurrent training sequences (must divide T)."""
    clip_coef: float = 0.2
    """PPO ratio clip ε."""
    value_clip_coef: float = 0.0
    """Clip of the value change per update, in normalised units (0 disables value clipping: with 0.2 most
    targets lay out of reach of one update and the critic lagged)."""
    huber_delta: float = 10.0
    """Huber loss threshold of the value loss."""
    value_loss_coef: float = 1.0
    """Weight of the value loss (the critic has its own optimiser, so this scales its step)."""
    ent_coef_move: float = 0.0
    """Entropy bonus of the Gaussian move part."""
    ent_coef_engage: float = 0.01
    """Entropy bonus of the masked categorical engage part."""
    move_std_cap: float | None = 1.0
    """Upper bound on the move's pre-squash std at the run's start, lowered log-linearly to ``move_std_cap_end`` by
    its end (None: the std is the policy's own). Without it the std stays near its start, the sampled moves keep
    scattering, and the deterministic policy, which training never executes, loses episodes the sampled one wins
    and falls back after its peak (docs/reproducibility.md, docs/training_defaults.md); with it the two converge."""
    move_std_cap_end: float = 0.1
    """The bound at the end of the run (with ``move_std_cap``)."""
    lr_actor: float = 5e-4
    """Actor Adam learning rate."""
    lr_critic: float = 5e-4
    """Critic Adam learning rate."""
    adam_eps: float = 1e-5
    """Adam ε of both optimisers."""
    weight_decay: float = 0.0
    """Adam weight decay of both optimisers."""
    anneal_lr: bool = True
    """Decay both learning rates linearly to 0 over the run."""
    max_grad_norm: float = 10.0
    """Gradient-norm clip of actor and critic (each separately)."""
    norm_advantages: bool = True
    """Normalise advantages over the alive agents of the rollout."""
    value_norm: bool = True
    """Running value normalisation (the critic predicts normalised values)."""
    target_kl: float | None = None
    """Stop the epochs of an iteration early once the approximate KL exceeds this (None: never)."""
    learn_processes: int = 0
    """Processes that share each minibatch's gradient (actor and critic) on the CPU (``algos.data_parallel``):
    P - 1 spawned helpers take near-equal slices of its sequences, each process with 1/P of the torch threads. 1: this process
    alone; 0: 2 on the CPU when torch has at least 2 threads, else 1. Two processes of one thread learn faster than
    one of two threads, whose small many-op graphs scale poorly (docs/training_defaults.md). Results depend on it, so a
    resume must keep it. A script that trains must guard its top level with ``if __name__ == "__main__":``,
    as spawned processes import it."""

    def validate(self) -> None:
        """Checks value ranges (types are checked by OmegaConf).

        Raises:
            ValueError: Naming the field, its value and what is allowed.
        """
        super().validate()
        need = self.require
        for name in ("epochs", "minibatch_size", "chunk_length"):
            need(getattr(self, name) >= 1, f"{name} must be >= 1, got {getattr(self, name)}")
        need(self.rollout_length >= 1, f"rollout_length must be >= 1, got {self.rollout_length}")
        need(self.rollout_length % self.chunk_length == 0,
             f"rollout_length ({self.rollout_length}) must be a multiple of chunk_length ({self.chunk_length})")
        need(0.0 < self.gamma <= 1.0, f"gamma must be in (0, 1], got {self.gamma}")
        need(0.0 <= self.gae_lambda <= 1.0, f"gae_lambda must be in [0, 1], got {self.gae_lambda}")
        for name in ("clip_coef", "lr_actor", "lr_critic", "adam_eps", "huber_delta", "max_grad_norm"):
            need(getattr(self, name) > 0, f"{name} must be > 0, got {getattr(self, name)}")
        for name in ("value_clip_coef", "value_loss_coef", "ent_coef_move", "ent_coef_engage", "weight_decay"):
            need(getattr(self, name) >= 0, f"{name} must be >= 0, got {getattr(self, name)}")
        need(self.target_kl is None or self.target_kl > 0, f"target_kl must be > 0 or null, got {self.target_kl}")
        need(self.move_std_cap_end > 0, f"move_std_cap_end must be > 0, got {self.move_std_cap_end}")
        need(self.move_std_cap is None or self.move_std_cap >= self.move_std_cap_end,
             f"move_std_cap must be null or >= move_std_cap_end ({self.move_std_cap_end}), got {self.move_std_cap}")
        need(self.learn_processes >= 0, f"learn_processes must be >= 0, got {self.learn_processes}")
        need(self.learn_processes <= 1 or torch.device(self.device).type == "cpu",
             f"learn_processes={self.learn_processes} splits minibatches between CPU processes; with "
             f"device={self.device} use learn_processes=1 (or 0)")
