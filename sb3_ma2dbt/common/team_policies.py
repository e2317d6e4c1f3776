"""What the team policies share: the team-view checks and SB3's ``predict`` with masks (all: :class:`TeamPredict`);
an MLP and a base policy (MAPPO, MADDPG)."""

from __future__ import annotations

import numpy as np
import torch as th
from gymnasium import spaces
from stable_baselines3.common.policies import BasePolicy
from torch import nn

__all__ = ["TeamBasePolicy", "TeamPredict", "mlp", "team_spaces"]


def team_spaces(
    observation_space: spaces.Space, action_space: spaces.Space, algorithm: str = "MA2DBT"
) -> tuple[int, int, np.ndarray]:
    """Check that the spaces are a team view and return (n_agents, obs_dim, per-agent sub-action sizes).

    :param observation_space: expected ``Box(n_agents, obs_dim)``
    :param action_space: expected ``MultiDiscrete`` of n equal agent blocks
    :param algorithm: the algorithm named in the error messages
    :return: ``(n_agents, obs_dim, nvec_agent)``
    """
    if isinstance(action_space, spaces.Box):
        raise TypeError(
            f"{algorithm} needs discrete sub-actions (a MultiDiscrete team action); got a Box action space. "
            "Discretise continuous controls, or use an algorithm for continuous actions."
        )
    if not isinstance(observation_space, spaces.Box) or len(observation_space.shape) != 2:
        raise TypeError(
            f"{algorithm} needs a team view: observation Box(n_agents, obs_dim), got {observation_space}. "
            "Wrap a PettingZoo ParallelEnv with sb3_ma2dbt.TeamEnv (registered env ids already are)."
        )
    if not isinstance(action_space, (spaces.MultiDiscrete, spaces.Discrete)):
        raise TypeError(f"{algorithm} needs a MultiDiscrete team action space, got {type(action_space).__name__}.")
    n_agents, obs_dim = (int(s) for s in observation_space.shape)
    nvec = np.array([action_space.n]) if isinstance(action_space, spaces.Discrete) else np.asarray(action_space.nvec)
    if nvec.ndim != 1 or len(nvec) % n_agents != 0:
        raise ValueError(
            f"The team action space {action_space} does not split into {n_agents} equal agent blocks "
            f"(observation {observation_space.shape}); is this a team view?"
        )
    nvec_agent = nvec.reshape(n_agents, -1)
    if not np.all(nvec_agent == nvec_agent[0]):
        raise ValueError(
            f"Agents have unequal sub-action spaces {nvec_agent.tolist()}; {algorithm} needs agents that share spaces."
        )
    return n_agents, obs_dim, nvec_agent[0].astype(np.int64)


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


class TeamPredict:
    """SB3's ``predict`` for a team policy (list it before the SB3 policy class): one team observation or a batch,
    with optional action masks. The one implementation of every team policy's ``predict`` (MA2DBT's transformer,
    MAPPO, MADDPG); the algorithms' ``predict`` (:class:`~sb3_ma2dbt.common.team_algorithm.TeamAlgorithm`) hands
    over to it.

    The policy sets ``n_agents`` and ``obs_dim`` (:func:`team_spaces`) and implements
    ``_predict(obs, deterministic=, action_masks=)``, returning flat joint actions for a batch of team observations.
    """

    n_agents: int
    obs_dim: int

    def predict(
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
        :param action_masks: the env's flat action masks ``(n * sum(nvec_agent),)``, one row per team observation
            (``(B, ...)``), or None
        :return: the flat joint action(s) and None
        :raises ValueError: for an observation of another shape, or one with NaN or infinite values
        """
        shape = (self.n_agents, self.obs_dim)
        self.set_training_mode(False)  # type: ignore[attr-defined]
        obs = np.asarray(observation, dtype=np.float32)
        if obs.shape[-2:] != shape or obs.ndim not in (2, 3):
            raise ValueError(
                f"The observation of shape {obs.shape} does not fit the team view {shape} (one observation) "
                "or (batch, *shape)."
            )
        if not np.all(np.isfinite(obs)):
            raise ValueError("The observation contains NaN or infinite values.")
        device = self.device  # type: ignore[attr-defined]
        obs_t = th.as_tensor(obs.reshape(-1, *shape), device=device)
        masks_t = None
        if action_masks is not None:
            masks_t = th.as_tensor(np.asarray(action_masks, dtype=bool).reshape(obs_t.shape[0], -1), device=device)
        with th.no_grad():
            actions = self._predict(obs_t, deterministic=deterministic, action_masks=masks_t)  # type: ignore[attr-defined]
        actions = actions.cpu().numpy()
        return (actions[0] if obs.ndim == 2 else actions), None


class TeamBasePolicy(TeamPredict, BasePolicy):
    """A policy over a team view whose ``predict`` takes one team observation or a batch, and action masks
    (:class:`TeamPredict`).

    Subclasses set ``n_agents`` and ``obs_dim`` and implement ``_predict(obs, deterministic, action_masks)``.
    """
