"""Rollout buffer of MAPPO: team-steps with a value, a log-probability and an alive flag per agent.

It is :class:`~sb3_ma2dbt.common.buffers.TeamRolloutBuffer` with one "token" per agent (an agent's
composite action is scored as the sum of its sub-actions' log-probabilities, MAPPO's per-agent ratio),
plus the agents' alive flags of each step (MAPPO's *active masks*: a dead agent's policy and entropy
losses are masked out) and the critic's normalised outputs of the rollout (the anchor of the clipped
value loss, in the normaliser's units of the rollout).
"""

from __future__ import annotations

from collections.abc import Generator
from typing import NamedTuple

import numpy as np
import torch as th
from gymnasium import spaces
from stable_baselines3.common.vec_env import VecNormalize

from sb3_ma2dbt.common.buffers import TeamRolloutBuffer

__all__ = ["MAPPORolloutBuffer", "MAPPORolloutBufferSamples"]


class MAPPORolloutBufferSamples(NamedTuple):
    """One minibatch of team-steps."""

    observations: th.Tensor  # (B, n, obs_dim)
    actions: th.Tensor  # (B, n * d) flat joint action, agent-major
    old_values: th.Tensor  # (B, n) the critic's normalised outputs at rollout time
    old_log_prob: th.Tensor  # (B, n) per agent
    advantages: th.Tensor  # (B, n) per agent
    returns: th.Tensor  # (B, n) value targets in return units
    action_masks: th.Tensor  # (B, n * sum(nvec_agent)) bool
    states: th.Tensor  # (B, state_dim) the env's state() (empty when the critic uses the joint observation)
    alive: th.Tensor  # (B, n) 1.0 for agents alive at this step


class MAPPORolloutBuffer(TeamRolloutBuffer):
    """Team rollout buffer with per-agent log-probabilities, alive flags and normalised old values.

    :param buffer_size: steps per env in one rollout
    :param observation_space: the team observation space ``Box(n_agents, obs_dim)``
    :param action_space: the flat joint ``MultiDiscrete`` action space
    :param mask_size: length of the flat action mask of one team-step
    :param state_dim: length of the global state stored per team-step (0: none)
    :param device: torch device of the sampled tensors
    :param gae_lambda: GAE's λ
    :param gamma: the discount
    :param n_envs: number of parallel envs
    """

    def __init__(
        self,
        buffer_size: int,
        observation_space: spaces.Box,
        action_space: spaces.MultiDiscrete,
        mask_size: int,
        state_dim: int,
        device: th.device | str = "auto",
        gae_lambda: float = 1.0,
        gamma: float = 0.99,
        n_envs: int = 1,
    ) -> None:
        n_agents = int(observation_space.shape[0])
        super().__init__(
            buffer_size,
            observation_space,
            action_space,
            token_agent=np.arange(n_agents),
            mask_size=mask_size,
            state_dim=state_dim,
            device=device,
            gae_lambda=gae_lambda,
            gamma=gamma,
            n_envs=n_envs,
        )

    def reset(self) -> None:
        """Allocate empty arrays for one rollout."""
        super().reset()
        self.alive = np.ones((self.buffer_size, self.n_envs, self.n_agents), dtype=np.float32)
        self.norm_values = np.zeros((self.buffer_size, self.n_envs, self.n_agents), dtype=np.float32)

    def add(  # type: ignore[override]
        self,
        obs: np.ndarray,
        action: np.ndarray,
        reward: np.ndarray,
        episode_start: np.ndarray,
        value: th.Tensor,
        log_prob: th.Tensor,
        action_masks: np.ndarray | None = None,
        states: np.ndarray | None = None,
        alive: np.ndarray | None = None,
        norm_value: th.Tensor | None = None,
    ) -> None:
        """Store one team-step of every env.

        :param obs: ``(n_envs, n_agents, obs_dim)``
        :param action: ``(n_envs, n * d)``
        :param reward: ``(n_envs, n_agents)`` per-agent value-target rewards (team reward plus bootstraps)
        :param episode_start: ``(n_envs,)``
        :param value: ``(n_envs, n_agents)`` values in return units
        :param log_prob: ``(n_envs, n_agents)``
        :param action_masks: ``(n_envs, mask_size)`` or None (all valid)
        :param states: ``(n_envs, state_dim)`` or None
        :param alive: ``(n_envs, n_agents)`` or None (all alive)
        :param norm_value: ``(n_envs, n_agents)`` the critic's normalised outputs, or None (= ``value``)
        """
        pos = self.pos
        super().add(obs, action, reward, episode_start, value, log_prob, action_masks=action_masks, states=states)
        if alive is not None:
            self.alive[pos] = np.asarray(alive, dtype=np.float32).reshape(self.n_envs, self.n_agents)
        source = value if norm_value is None else norm_value
        self.norm_values[pos] = source.detach().cpu().numpy().reshape(self.n_envs, self.n_agents)

    def get(self, batch_size: int | None = None) -> Generator[MAPPORolloutBufferSamples, None, None]:  # type: ignore[override]
        """Minibatches of whole team-steps in random order (``numpy``'s global generator, seeded by SB3).

        :param batch_size: team-steps per minibatch (None: the whole rollout)
        :return: a generator of :class:`MAPPORolloutBufferSamples`
        """
        assert self.full, "The rollout is not complete."
        if not self.generator_ready:
            self.alive = self.swap_and_flatten(self.alive)
            self.norm_values = self.swap_and_flatten(self.norm_values)
        yield from super().get(batch_size)  # type: ignore[misc]

    def _get_samples(self, batch_inds: np.ndarray, env: VecNormalize | None = None) -> MAPPORolloutBufferSamples:  # type: ignore[override]
        return MAPPORolloutBufferSamples(
            observations=self.to_torch(self.observations[batch_inds]),
            actions=th.as_tensor(self.actions[batch_inds], device=self.device),
            old_values=self.to_torch(self.norm_values[batch_inds]),
            old_log_prob=self.to_torch(self.log_probs[batch_inds]),
            advantages=self.to_torch(self.token_advantages[batch_inds]),
            returns=self.to_torch(self.returns[batch_inds]),
            action_masks=th.as_tensor(self.action_masks[batch_inds], device=self.device),
            states=self.to_torch(self.states[batch_inds]),
            alive=self.to_torch(self.alive[batch_inds]),
        )
