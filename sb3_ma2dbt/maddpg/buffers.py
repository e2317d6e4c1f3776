"""Replay buffer of MADDPG: SB3's ``ReplayBuffer`` plus the action masks of each observation and next observation.

The team view's masks (``TeamEnv.action_masks()``; dead agents may only take option 0) restrict the
options every actor may choose: the current masks constrain the actor being trained, the next masks
constrain the target actors that form the TD target.
"""

from __future__ import annotations

from typing import Any, NamedTuple

import numpy as np
import torch as th
from gymnasium import spaces
from stable_baselines3.common.buffers import ReplayBuffer
from stable_baselines3.common.vec_env import VecNormalize

__all__ = ["TeamReplayBuffer", "TeamReplayBufferSamples"]


class TeamReplayBufferSamples(NamedTuple):
    """One sampled batch of team transitions."""

    observations: th.Tensor  # (B, n, obs_dim)
    actions: th.Tensor  # (B, n * d) flat joint action, agent-major
    next_observations: th.Tensor  # (B, n, obs_dim)
    dones: th.Tensor  # (B, 1) true ends only (time limits are not ends)
    rewards: th.Tensor  # (B, 1) team reward
    action_masks: th.Tensor | None  # (B, mask_size) bool, None when the env supplies no masks
    next_action_masks: th.Tensor | None  # (B, mask_size) bool


class TeamReplayBuffer(ReplayBuffer):
    """Replay buffer of team transitions with action masks.

    :param buffer_size: transitions kept (per env, as in SB3)
    :param observation_space: the team observation space
    :param action_space: the flat joint ``MultiDiscrete`` action space
    :param mask_size: length of the flat action mask of one team-step
    :param device: torch device of the sampled tensors
    :param n_envs: number of parallel envs
    :param optimize_memory_usage: must be False (next observations are stored)
    :param handle_timeout_termination: do not treat time limits as ends (SB3's ``TimeLimit.truncated``)
    """

    def __init__(
        self,
        buffer_size: int,
        observation_space: spaces.Space,
        action_space: spaces.Space,
        mask_size: int,
        device: th.device | str = "auto",
        n_envs: int = 1,
        optimize_memory_usage: bool = False,
        handle_timeout_termination: bool = True,
    ) -> None:
        if optimize_memory_usage:
            raise ValueError("TeamReplayBuffer stores next observations; optimize_memory_usage is not supported.")
        super().__init__(
            buffer_size,
            observation_space,
            action_space,
            device=device,
            n_envs=n_envs,
            optimize_memory_usage=False,
            handle_timeout_termination=handle_timeout_termination,
        )
        self.mask_size = int(mask_size)
        self.action_masks = np.ones((self.buffer_size, self.n_envs, self.mask_size), dtype=bool)
        self.next_action_masks = np.ones((self.buffer_size, self.n_envs, self.mask_size), dtype=bool)
        self.masks_seen = False
        self._current_masks: np.ndarray | None = None

    def set_current_masks(self, masks: np.ndarray | None) -> None:
        """The masks of the observations of the next :meth:`add` (the ones the actions were chosen under).

        :param masks: ``(n_envs, mask_size)`` or None (all valid)
        """
        self._current_masks = None if masks is None else np.asarray(masks, dtype=bool).reshape(self.n_envs, self.mask_size)

    def add(  # type: ignore[override]
        self,
        obs: np.ndarray,
        next_obs: np.ndarray,
        action: np.ndarray,
        reward: np.ndarray,
        done: np.ndarray,
        infos: list[dict[str, Any]],
    ) -> None:
        """Store one transition of every env (the next masks come from ``info["action_masks"]``).

        :param obs: ``(n_envs, n, obs_dim)``
        :param next_obs: ``(n_envs, n, obs_dim)`` (the terminal observation where an episode ended)
        :param action: ``(n_envs, n * d)``
        :param reward: ``(n_envs,)``
        :param done: ``(n_envs,)``
        :param infos: the step's infos
        """
        pos = self.pos
        if self._current_masks is not None:
            self.action_masks[pos] = self._current_masks
            self.masks_seen = True
        else:
            self.action_masks[pos] = True
        for env_idx, info in enumerate(infos):
            mask = info.get("action_masks")
            self.next_action_masks[pos, env_idx] = True if mask is None else np.asarray(mask, dtype=bool).reshape(-1)
            self.masks_seen = self.masks_seen or mask is not None
        self._current_masks = None
        super().add(obs, next_obs, action, reward, done, infos)

    def _get_samples(self, batch_inds: np.ndarray, env: VecNormalize | None = None) -> TeamReplayBufferSamples:  # type: ignore[override]
        env_indices = np.random.randint(0, high=self.n_envs, size=(len(batch_inds),))
        masks = next_masks = None
        if self.masks_seen:
            masks = th.as_tensor(self.action_masks[batch_inds, env_indices], device=self.device)
            next_masks = th.as_tensor(self.next_action_masks[batch_inds, env_indices], device=self.device)
        dones = self.dones[batch_inds, env_indices] * (1 - self.timeouts[batch_inds, env_indices])
        return TeamReplayBufferSamples(
            observations=self.to_torch(self._normalize_obs(self.observations[batch_inds, env_indices, :], env)),  # type: ignore[arg-type]
            actions=th.as_tensor(self.actions[batch_inds, env_indices, :], device=self.device).long(),
            next_observations=self.to_torch(self._normalize_obs(self.next_observations[batch_inds, env_indices, :], env)),  # type: ignore[arg-type]
            dones=self.to_torch(dones.reshape(-1, 1)),
            rewards=self.to_torch(self._normalize_reward(self.rewards[batch_inds, env_indices].reshape(-1, 1), env)),
            action_masks=masks,
            next_action_masks=next_masks,
        )
