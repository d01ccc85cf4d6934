"""MADDPG's hyperparameters: the keys of ``python -m train.maddpg`` beyond the shared ``ExperimentConfig``, with
the checks of their ranges."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

from hgap_mj.algos.config import ExperimentConfig

TARGET_ENGAGE = ("sampled", "greedy")
"""``MADDPGConfig.target_engage`` choices."""


@dataclass
class MADDPGConfig(ExperimentConfig):
    """MADDPG's hyperparameters, after the fields every trainer shares (``ExperimentConfig``). The Hydra CLI
    sets the same names (``python -m train.maddpg tau=0.005``)."""

    critic: Any = field(default_factory=lambda: {"name": "hgap", "hyper_rank": 32})
    """Joint-action Q critic and its config: ``{"name": hgap, <HGAP critic key>: value}`` (the only one). Its
    ``H_tran`` is factorised (``hyper_rank=32``): the critic's rows carry the joint action, so the full form made
    each update about 1.8x dearer end to end on arena_5v5 (docs/maddpg.md); ``critic.hyper_rank=null`` restores it."""
    sequence_length: int = 20
    """L, env steps per arena per iteration, and the trained steps of every replayed sequence."""
    burn_in: int = 10
    """Steps before the trained ones in each sequence that only rebuild the actor's hidden state."""
    buffer_size: int = 4096
    """Replay capacity in sequences (B per iteration; the start-up line prints its memory)."""
    batch_size: int = 32
    """Sequences per update."""
    updates_per_iteration: int = 8
    """Gradient steps (critic, actor, targets) per iteration."""
    learning_starts: int = 64
    """Sequences in the buffer before updates start."""
    gamma: float = 0.99
    """Discount."""
    reward_scale: float = 1.0
    """Multiplies the team reward in the critic's targets (the replay buffer and every logged return stay in the
    task's units). MADDPG has no value normaliser, and its Huber threshold and learning rates suit returns of tens:
    spread's metres-per-step rewards (about -300 per 100-step spread_3 episode) want ~0.02."""
    n_step: int = 5
    """Rewards summed before the bootstrap (fewer at the end of a sequence or episode). One wheel command
    barely changes the next state at 20 Hz, so a one-step target hardly tells one action from another."""
    tau: float = 0.01
    """Polyak step of the target nets after every update: ``target += tau · (online − target)``."""
    lr_actor: float = 5e-4
    """Actor Adam learning rate."""
    lr_critic: float = 5e-4
    """Critic Adam learning rate."""
    adam_eps: float = 1e-5
    """Adam ε of both optimisers."""
    max_grad_norm: float = 10.0
    """Gradient-norm clip of the actor and of the critic (separately)."""
    huber_delta: float = 10.0
    """Huber threshold of the TD loss."""
    noise_start: float = 0.7
    """Std of the Gaussian exploration noise on the wheel commands at the start."""
    noise_end: float = 0.05
    """Its std after ``noise_decay_steps`` (linear decay, then constant)."""
    noise_decay_steps: int = 500_000
    """Env steps over which the noise decays."""
    noise_correlation: float = 0.99
    """θ of the AR(1) noise, ``n ← θ n + sqrt(1 − θ²) ε`` per control step (0: white noise)."""
    gumbel_tau: float = 1.0
    """Temperature of the straight-through Gumbel-softmax (the gradient's softmax)."""
    target_engage: str = "sampled"
    """The target actor's engagement in the TD target: ``sampled``, a Gumbel-softmax sample as in the actor's
    update, or ``greedy``, the one-hot of its deterministic choice (EPyMARL's MADDPG takes greedy one-hot targets)."""
    target_noise: float = 0.0
    """Std of TD3's target policy smoothing on the target actor's moves (0: none)."""
    target_noise_clip: float = 0.5
    """The smoothing noise is clipped to plus or minus this."""
    action_reg: float = 1e-3
    """Weight of ``mean(move_mean²)`` in the actor loss: keeps the pre-tanh move off tanh's flat tails."""

    def validate(self) -> None:
        """Checks value ranges (types are checked by OmegaConf).

        Raises:
            ValueError: Naming the field, its value and what is allowed.
        """
        super().validate()
        need = self.require
        for name in ("n_step", "sequence_length", "buffer_size", "batch_size", "updates_per_iteration",
                     "learning_starts", "noise_decay_steps"):
            need(getattr(self, name) >= 1, f"{name} must be >= 1, got {getattr(self, name)}")
        need(self.burn_in >= 0, f"burn_in must be >= 0, got {self.burn_in}")
        need(0.0 <= self.noise_correlation < 1.0, f"noise_correlation must be in [0, 1), got {self.noise_correlation}")
        need(self.batch_size <= self.buffer_size, f"batch_size ({self.batch_size}) must be <= buffer_size "
             f"({self.buffer_size})")
        need(0.0 < self.gamma <= 1.0, f"gamma must be in (0, 1], got {self.gamma}")
        need(0.0 < self.tau <= 1.0, f"tau must be in (0, 1], got {self.tau}")
        for name in ("lr_actor", "lr_critic", "adam_eps", "max_grad_norm", "huber_delta", "gumbel_tau", "reward_scale"):
            need(getattr(self, name) > 0, f"{name} must be > 0, got {getattr(self, name)}")
        need(self.target_engage in TARGET_ENGAGE,
             f"target_engage must be one of {TARGET_ENGAGE}, got {self.target_engage!r}")
        need(self.target_noise_clip > 0, f"target_noise_clip must be > 0, got {self.target_noise_clip}")
        for name in ("noise_start", "noise_end", "action_reg", "target_noise"):
            need(getattr(self, name) >= 0, f"{name} must be >= 0, got {getattr(self, name)}")
        need(self.critic["name"] == "hgap", f"critic must be hgap (the joint-action Q critic), got "
             f"{self.critic['name']!r}")
