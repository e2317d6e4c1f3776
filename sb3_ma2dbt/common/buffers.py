"""Rollout buffer for team policies whose joint decision is a sequence of tokens.

One row of the buffer is one *team-step*: the whole team's observation ``(n_agents, obs_dim)``, the
flat joint action, a value per agent, and a log-probability and an advantage per decision token.
Minibatches are drawn over team-steps, so every token of one team-step stays together (paper eq. 14
averages the per-token surrogate over T·n·d).
"""

from __future__ import annotations

from collections.abc import Generator
from typing import NamedTuple

import numpy as np
import torch as th
from gymnasium import spaces
from stable_baselines3.common.buffers import RolloutBuffer
from stable_baselines3.common.vec_env import VecNormalize

__all__ = ["TeamRolloutBuffer", "TeamRolloutBufferSamples"]


class TeamRolloutBufferSamples(NamedTuple):
    """One minibatch of team-steps."""

    observations: th.Tensor  # (B, n, obs_dim)
    actions: th.Tensor  # (B, n * d) flat joint action, agent-major (the env's layout)
    old_values: th.Tensor  # (B, n)
    old_log_prob: th.Tensor  # (B, L) per token, decision order
    advantages: th.Tensor  # (B, L) per token, decision order
    returns: th.Tensor  # (B, n)
    action_masks: th.Tensor  # (B, n * sum(nvec_agent)) bool, the env's layout
    states: th.Tensor  # (B, state_dim) the env's state() (or the flat joint observation)
    critic_targets: th.Tensor  # (B,) TD(λ) target of the taken joint action's Q (zeros without a critic)


class TeamRolloutBuffer(RolloutBuffer):
    """Rollout buffer of team-steps with per-agent values and per-token log-probabilities.

    Returns and advantages come from GAE(γ, λ) per agent (each agent's value V(oⁱ) estimates the team
    return); :meth:`compute_returns_and_advantage` then spreads each agent's advantage over its tokens
    (MAT's choice, the ``"gae"`` baseline). Other baselines overwrite :attr:`token_advantages`.

    :param buffer_size: steps per env in one rollout
    :param observation_space: the team observation space ``Box(n_agents, obs_dim)``
    :param action_space: the flat joint ``MultiDiscrete`` action space
    :param token_agent: for each decision token, the index of its agent (length L)
    :param mask_size: length of the flat action mask of one team-step
    :param state_dim: length of the global state vector stored per team-step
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
        token_agent: np.ndarray,
        mask_size: int,
        state_dim: int,
        device: th.device | str = "auto",
        gae_lambda: float = 1.0,
        gamma: float = 0.99,
        n_envs: int = 1,
    ) -> None:
        self.n_agents = int(observation_space.shape[0])
        self.token_agent = np.asarray(token_agent, dtype=np.int64)
        self.n_tokens = len(self.token_agent)
        self.mask_size = int(mask_size)
        self.state_dim = int(state_dim)
        super().__init__(
            buffer_size, observation_space, action_space, device, gae_lambda=gae_lambda, gamma=gamma, n_envs=n_envs
        )

    def reset(self) -> None:
        """Allocate empty arrays for one rollout."""
        t, e, n = self.buffer_size, self.n_envs, self.n_agents
        self.observations = np.zeros((t, e, *self.obs_shape), dtype=np.float32)
        self.actions = np.zeros((t, e, self.action_dim), dtype=np.int64)
        self.rewards = np.zeros((t, e, n), dtype=np.float32)
        self.returns = np.zeros((t, e, n), dtype=np.float32)
        self.episode_starts = np.zeros((t, e), dtype=np.float32)
        self.values = np.zeros((t, e, n), dtype=np.float32)
        self.advantages = np.zeros((t, e, n), dtype=np.float32)
        self.log_probs = np.zeros((t, e, self.n_tokens), dtype=np.float32)
        self.token_advantages = np.zeros((t, e, self.n_tokens), dtype=np.float32)
        self.action_masks = np.ones((t, e, self.mask_size), dtype=bool)
        self.states = np.zeros((t, e, self.state_dim), dtype=np.float32)
        self.critic_targets = np.zeros((t, e), dtype=np.float32)
        self.generator_ready = False
        self.pos = 0
        self.full = False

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
    ) -> None:
        """Store one team-step of every env.

        :param obs: ``(n_envs, n_agents, obs_dim)``
        :param action: ``(n_envs, n * d)``
        :param reward: ``(n_envs, n_agents)`` per-agent rewards (team reward, plus timeout bootstraps)
        :param episode_start: ``(n_envs,)``
        :param value: ``(n_envs, n_agents)``
        :param log_prob: ``(n_envs, L)``
        :param action_masks: ``(n_envs, mask_size)`` or None (all valid)
        :param states: ``(n_envs, state_dim)`` or None
        """
        self.observations[self.pos] = np.asarray(obs)
        self.actions[self.pos] = np.asarray(action).reshape(self.n_envs, self.action_dim)
        self.rewards[self.pos] = np.asarray(reward).reshape(self.n_envs, self.n_agents)
        self.episode_starts[self.pos] = np.asarray(episode_start)
        self.values[self.pos] = value.detach().cpu().numpy().reshape(self.n_envs, self.n_agents)
        self.log_probs[self.pos] = log_prob.detach().cpu().numpy().reshape(self.n_envs, self.n_tokens)
        if action_masks is not None:
            self.action_masks[self.pos] = np.asarray(action_masks).reshape(self.n_envs, self.mask_size)
        if states is not None:
            self.states[self.pos] = np.asarray(states).reshape(self.n_envs, self.state_dim)
        self.pos += 1
        if self.pos == self.buffer_size:
            self.full = True

    def compute_returns_and_advantage(self, last_values: th.Tensor, dones: np.ndarray) -> None:  # type: ignore[override]
        """GAE per agent (Schulman et al. 2016, eq. 16), then each agent's advantage on each of its tokens.

        :param last_values: ``(n_envs, n_agents)`` values of the observation after the last step
        :param dones: ``(n_envs,)`` whether the last step ended an episode
        """
        last = last_values.detach().cpu().numpy().reshape(self.n_envs, self.n_agents)
        last_gae = np.zeros((self.n_envs, self.n_agents), dtype=np.float32)
        for step in reversed(range(self.buffer_size)):
            if step == self.buffer_size - 1:
                next_non_terminal = 1.0 - np.asarray(dones, dtype=np.float32)
                next_values = last
            else:
                next_non_terminal = 1.0 - self.episode_starts[step + 1]
                next_values = self.values[step + 1]
            nnt = next_non_terminal[:, None]
            delta = self.rewards[step] + self.gamma * next_values * nnt - self.values[step]
            last_gae = delta + self.gamma * self.gae_lambda * nnt * last_gae
            self.advantages[step] = last_gae
        self.returns = self.advantages + self.values
        self.token_advantages = self.advantages[:, :, self.token_agent]

    def get(self, batch_size: int | None = None) -> Generator[TeamRolloutBufferSamples, None, None]:  # type: ignore[override]
        """Minibatches of whole team-steps in random order (``numpy``'s global generator, seeded by SB3).

        :param batch_size: team-steps per minibatch (None: the whole rollout)
        :return: a generator of :class:`TeamRolloutBufferSamples`
        """
        assert self.full, "The rollout is not complete."
        total = self.buffer_size * self.n_envs
        indices = np.random.permutation(total)
        if not self.generator_ready:
            for name in (
                "observations",
                "actions",
                "values",
                "log_probs",
                "token_advantages",
                "returns",
                "action_masks",
                "states",
                "critic_targets",
            ):
                self.__dict__[name] = self.swap_and_flatten(self.__dict__[name])
            self.generator_ready = True
        if batch_size is None:
            batch_size = total
        start = 0
        while start < total:
            yield self._get_samples(indices[start : start + batch_size])
            start += batch_size

    def _get_samples(self, batch_inds: np.ndarray, env: VecNormalize | None = None) -> TeamRolloutBufferSamples:  # type: ignore[override]
        return TeamRolloutBufferSamples(
            observations=self.to_torch(self.observations[batch_inds]),
            actions=th.as_tensor(self.actions[batch_inds], device=self.device),
            old_values=self.to_torch(self.values[batch_inds]),
            old_log_prob=self.to_torch(self.log_probs[batch_inds]),
            advantages=self.to_torch(self.token_advantages[batch_inds]),
            returns=self.to_torch(self.returns[batch_inds]),
            action_masks=th.as_tensor(self.action_masks[batch_inds], device=self.device),
            states=self.to_torch(self.states[batch_inds]),
            critic_targets=self.to_torch(self.critic_targets[batch_inds].reshape(-1)),
        )
