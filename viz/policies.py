"""The policies a recording can run: built-in controllers, an untrained net, or a trained checkpoint."""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

BUILTIN = ("scripted", "random", "static")
"""Built-in controllers of the learners' team (`VecEnv.team_actions`)."""


@dataclasses.dataclass
class Policy:
    """Acts for all learners of every arena of a VecEnv.

    Attributes:
        name: what it is, for titles and messages.
        controller: a built-in controller name, or None for a net.
        actor: the agent network (None for built-in controllers).
        critic: the value critic of a checkpoint, if it has one that fits the task.
        value_denorm: maps critic outputs to returns (the checkpoint's value normaliser).
        deterministic: act with the distribution's mode (Gaussian mean, most likely allowed target).
        last_out: the net's output of the last `act` (attention, hidden state), for the recorder; None for
            built-in controllers.
    """

    name: str
    controller: str | None = None
    actor: Any = None
    critic: Any = None
    value_denorm: Callable[[Any], Any] | None = None
    deterministic: bool = True
    last_out: Any = None
    _hidden: Any = None
    _gen: Any = None

    def reset(self, env: Any, seed: int = 0) -> None:
        """Zero the recurrent state for all ``B * N`` agents."""
        if self.actor is not None:
            import torch

            self.actor.eval()
            self._hidden = self.actor.initial_state(env.num_envs * env.num_agents)
            self.last_out = None
            self._gen = torch.Generator(next(self.actor.parameters()).device).manual_seed(seed)

    def act(self, env: Any, obs: dict[str, np.ndarray]) -> tuple[np.ndarray, np.ndarray]:
        """``move (B, N, 2)`` in [-1, 1] and ``engage (B, N)`` for the current observation."""
        if self.controller is not None:
            return env.team_actions(0, self.controller)
        import torch

        from hgap_mj.algos.acting import act, net_device, obs_tensors

        B, N = env.num_envs, env.num_agents
        with torch.inference_mode():
            obs_t = obs_tensors(obs, net_device(self.actor))
            step = act(self.actor, obs_t, self._hidden, self.deterministic, self._gen)
        self._hidden, self.last_out = step.out.hidden, step.out
        return step.action.move.view(B, N, 2).cpu().numpy(), step.action.engage.view(B, N).cpu().numpy()

    def episode_done(self, done: np.ndarray, num_agents: int) -> None:
        """Reset the recurrent state of arenas whose episode ended (``done (B,)``)."""
        if self.actor is not None and done.any():
            from hgap_mj.algos.acting import reset_hidden

            self._hidden = reset_hidden(self._hidden, done, num_agents)


def untrained(model: str, env: Any, seed: int) -> Policy:
    """A freshly initialised agent network (seeded): attention exists without a checkpoint."""
    import torch

    from hgap_mj.algos.checkpoint import observation_space
    from hgap_mj.nets import build_agent

    torch.manual_seed(seed)
    space = observation_space(env.own_dim, env.num_entities, env.entity_dim)
    actor = build_agent(model, space, feature_names=env.feature_names())
    return Policy(name=f"untrained {model}", actor=actor)


def from_checkpoint(ckpt: dict[str, Any], path: str | Path, env: Any) -> Policy:
    """The checkpoint's actor (and critic with its value normaliser, when they fit ``env``).

    Raises:
        CheckpointError: the task is incompatible with the checkpoint, or the weights do not fit.
    """
    from hgap_mj.algos.checkpoint import CheckpointError, load_weights, observation_space, policy_from_checkpoint
    from hgap_mj.algos.normalizers import ValueNorm
    from hgap_mj.nets import build_critic

    actor = policy_from_checkpoint(ckpt, path, env)
    critic, denorm = None, None
    if ckpt.get("critic_state") and ckpt.get("critic"):
        space = observation_space(env.own_dim, env.num_entities, env.entity_dim)
        try:
            critic = build_critic(ckpt["critic"]["name"], space, feature_names=env.feature_names(),
                                  **ckpt["critic"]["config"])
            load_weights(critic, ckpt["critic_state"], path, "critic")
            critic.eval()
        except (CheckpointError, ValueError) as err:  # e.g. an M-dependent mlp critic on another team size
            print(f"note: the checkpoint's critic does not fit task {env.task.name!r} ({err}); no value plot")
            critic = None
        if critic is not None and ckpt.get("value_norm"):
            norm = ValueNorm()
            norm.load_state_dict(ckpt["value_norm"])
            denorm = norm.denormalize
    model = ckpt["model"]["name"]
    it = ckpt.get("progress", {}).get("iteration")
    return Policy(name=f"{model} checkpoint {Path(path).name}" + (f" (iteration {it})" if it is not None else ""),
                  actor=actor, critic=critic, value_denorm=denorm)


def untrained_names() -> list[str]:
    from hgap_mj.nets import AGENTS

    return [f"{m}-untrained" for m in AGENTS]
