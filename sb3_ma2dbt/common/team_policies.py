"""What the MLP team policies (MAPPO's, MADDPG's) share: an MLP builder and a base policy over the team view."""

from __future__ import annotations

import numpy as np
from stable_baselines3.common.policies import BasePolicy
from torch import nn

from sb3_ma2dbt.common.policies import predict_team

__all__ = ["TeamBasePolicy", "mlp"]


def mlp(
    in_dim: int, hidden: list[int], out_dim: int, activation_fn: type[nn.Module], layer_norm: bool = False
) -> nn.Sequential:
    """A multi-layer perceptron ``in_dim → hidden… → out_dim`` (no activation after the last layer).

    :param in_dim: input width
    :param hidden: hidden widths
    :param out_dim: output width
    :param activation_fn: activation class
    :param layer_norm: a LayerNorm on the input (MAPPO's feature normalisation)
    :return: the network
    """
    layers: list[nn.Module] = [nn.LayerNorm(in_dim)] if layer_norm else []
    last = in_dim
    for width in hidden:
        layers += [nn.Linear(last, width), activation_fn()]
        last = width
    layers.append(nn.Linear(last, out_dim))
    return nn.Sequential(*layers)


class TeamBasePolicy(BasePolicy):
    """A policy over a team view whose ``predict`` takes one team observation or a batch, and action masks.

    Subclasses set ``n_agents`` and ``obs_dim`` and implement ``_predict(obs, deterministic, action_masks)``.
    """

    n_agents: int
    obs_dim: int

    def predict(  # type: ignore[override]
        self,
        observation: np.ndarray,
        state: tuple[np.ndarray, ...] | None = None,
        episode_start: np.ndarray | None = None,
        deterministic: bool = False,
        action_masks: np.ndarray | None = None,
    ) -> tuple[np.ndarray, tuple[np.ndarray, ...] | None]:
        """Actions for one team observation ``(n, obs_dim)`` or a batch ``(B, n, obs_dim)`` (the actor only).

        :param observation: the team observation(s)
        :param state: unused (no recurrence)
        :param episode_start: unused
        :param deterministic: most likely options instead of sampling
        :param action_masks: the env's flat action masks, or None
        :return: the flat joint action(s) and None
        """
        return predict_team(self, observation, deterministic, action_masks, (self.n_agents, self.obs_dim))
