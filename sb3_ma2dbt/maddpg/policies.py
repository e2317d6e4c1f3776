"""MADDPG's networks for composite discrete actions: one actor and one centralised critic per agent.

Lowe, Wu, Tamar, Harb, Abbeel & Mordatch, "Multi-Agent Actor-Critic for Mixed Cooperative-Competitive
Environments" (NIPS 2017), section 4 and Algorithm 1, with the discrete-action treatment of its reference
code (openai/maddpg):

* **actor i** — MLP on agent i's own observation → logits of each of its sub-actions (the env's action
  masks applied). In training the action is a *straight-through Gumbel-softmax* sample per sub-action
  (Jang et al. 2017; Maddison et al. 2017): the forward value is the one-hot of
  ``argmax(logits + g)``, the gradient that of ``softmax(logits + g)``; acting samples the same way
  (``deterministic=True`` takes ``argmax(logits)``).
* **critic i** — MLP on every agent's observation and every agent's one-hot sub-actions → Q_i.
  One critic per agent (the paper's form; with a team reward all critics learn the same Q, from
  different parameters).
* **targets** — a target copy of every actor and critic, updated by Polyak averaging.
"""

from __future__ import annotations

import copy
from typing import Any

import numpy as np
import torch as th
import torch.nn.functional as F
from gymnasium import spaces
from stable_baselines3.common.type_aliases import PyTorchObs, Schedule
from torch import nn

from sb3_ma2dbt.common.team_policies import TeamBasePolicy, mlp
from sb3_ma2dbt.common.team_policies import team_spaces
from sb3_ma2dbt.common.optim import make_optimizer

__all__ = ["MADDPGPolicy", "MlpPolicy", "straight_through_gumbel"]

_MASKED_LOGIT = -1e8


def straight_through_gumbel(logits: th.Tensor, sizes: list[int], tau: float = 1.0) -> th.Tensor:
    """One straight-through Gumbel-softmax sample per sub-action.

    :param logits: ``(..., sum(sizes))`` logits, sub-action j in its own block of ``sizes[j]`` columns
    :param sizes: the sub-action sizes
    :param tau: Gumbel-softmax temperature
    :return: ``(..., sum(sizes))`` one-hot per block in the forward pass, softmax gradient in the backward pass
    """
    return th.cat([F.gumbel_softmax(block, tau=tau, hard=True) for block in th.split(logits, sizes, dim=-1)], dim=-1)


class MADDPGPolicy(TeamBasePolicy):
    """Actors, centralised critics and their targets for MADDPG over a team view.

    :param observation_space: the team observation space ``Box(n_agents, obs_dim)``
    :param action_space: the flat joint ``MultiDiscrete`` action space (agent-major)
    :param lr_schedule: learning-rate schedule of the actor and critic optimizers
    :param net_arch: hidden widths of every actor and critic (openai/maddpg: two layers of 64)
    :param activation_fn: activation of the hidden layers
    :param gumbel_tau: temperature of the straight-through Gumbel-softmax
    :param optimizer_class: the optimizer (one for the actors, one for the critics)
    :param optimizer_kwargs: its keyword arguments
    """

    def __init__(
        self,
        observation_space: spaces.Box,
        action_space: spaces.MultiDiscrete,
        lr_schedule: Schedule,
        net_arch: list[int] | None = None,
        activation_fn: type[nn.Module] = nn.ReLU,
        gumbel_tau: float = 1.0,
        optimizer_class: type[th.optim.Optimizer] = th.optim.Adam,
        optimizer_kwargs: dict[str, Any] | None = None,
    ) -> None:
        super().__init__(observation_space, action_space, optimizer_class=optimizer_class, optimizer_kwargs=optimizer_kwargs)
        self.n_agents, self.obs_dim, self.nvec_agent = team_spaces(observation_space, action_space, algorithm="MADDPG")
        if gumbel_tau <= 0:
            raise ValueError(f"gumbel_tau must be > 0, got {gumbel_tau}.")
        self.net_arch = [64, 64] if net_arch is None else list(net_arch)
        self.activation_fn = activation_fn
        self.gumbel_tau = gumbel_tau
        self.sizes = [int(m) for m in self.nvec_agent]
        self.n_sub = len(self.sizes)
        self.option_dim = int(self.nvec_agent.sum())
        n = self.n_agents
        self.register_buffer("sub_offset", th.as_tensor(np.concatenate([[0], np.cumsum(self.sizes)[:-1]])), persistent=False)
        self.actors = nn.ModuleList([mlp(self.obs_dim, self.net_arch, self.option_dim, activation_fn) for _ in range(n)])
        critic_in = n * self.obs_dim + n * self.option_dim
        self.critics = nn.ModuleList([mlp(critic_in, self.net_arch, 1, activation_fn) for _ in range(n)])
        self.actors_target = copy.deepcopy(self.actors)
        self.critics_target = copy.deepcopy(self.critics)
        self.actors_target.requires_grad_(False)
        self.critics_target.requires_grad_(False)
        self.actor_optimizer = make_optimizer(
            self.optimizer_class, self.actors.parameters(), lr_schedule(1), self.optimizer_kwargs
        )
        self.critic_optimizer = make_optimizer(
            self.optimizer_class, self.critics.parameters(), lr_schedule(1), self.optimizer_kwargs
        )

    def _get_constructor_parameters(self) -> dict[str, Any]:
        data = super()._get_constructor_parameters()
        data.update(
            net_arch=self.net_arch,
            activation_fn=self.activation_fn,
            gumbel_tau=self.gumbel_tau,
            optimizer_class=self.optimizer_class,
            optimizer_kwargs=self.optimizer_kwargs,
        )
        return data

    # ------------------------------------------------------------------ pieces
    def logits(self, obs: th.Tensor, target: bool = False) -> th.Tensor:
        """Every actor's logits on its agent's observation.

        :param obs: ``(B, n, obs_dim)``
        :param target: use the target actors
        :return: ``(B, n, sum(nvec_agent))`` (unmasked)
        """
        actors = self.actors_target if target else self.actors
        return th.stack([actor(obs[:, i].float()) for i, actor in enumerate(actors)], dim=1)

    def masked(self, logits: th.Tensor, action_masks: th.Tensor | None) -> th.Tensor:
        """Logits with the invalid options pushed to −1e8.

        :param logits: ``(B, n, sum(nvec_agent))``
        :param action_masks: ``(B, n * sum(nvec_agent))`` flat env masks, or None
        :return: the masked logits
        """
        if action_masks is None:
            return logits
        return th.where(action_masks.reshape(logits.shape).bool(), logits, th.full_like(logits, _MASKED_LOGIT))

    def one_hot(self, actions: th.Tensor) -> th.Tensor:
        """One-hot encoding of flat joint actions.

        :param actions: ``(B, n * d)`` integer actions, agent-major
        :return: ``(B, n, sum(nvec_agent))``
        """
        batch = actions.shape[0]
        index = actions.long().reshape(batch, self.n_agents, self.n_sub) + self.sub_offset  # (B, n, d)
        out = th.zeros(batch, self.n_agents, self.option_dim, device=actions.device)
        return out.scatter_(2, index, 1.0)

    def sample_one_hot(self, logits: th.Tensor) -> th.Tensor:
        """Straight-through Gumbel-softmax samples of every agent's sub-actions.

        :param logits: ``(B, n, sum(nvec_agent))`` (masked)
        :return: ``(B, n, sum(nvec_agent))`` one-hot per sub-action
        """
        return straight_through_gumbel(logits, self.sizes, self.gumbel_tau)

    def q_values(self, obs: th.Tensor, joint_one_hot: th.Tensor, target: bool = False) -> th.Tensor:
        """Every agent's centralised Q of one joint action.

        :param obs: ``(B, n, obs_dim)``
        :param joint_one_hot: ``(B, n, sum(nvec_agent))``
        :param target: use the target critics
        :return: ``(B, n)``
        """
        critics = self.critics_target if target else self.critics
        x = th.cat([obs.float().reshape(obs.shape[0], -1), joint_one_hot.reshape(obs.shape[0], -1)], dim=-1)
        return th.cat([critic(x) for critic in critics], dim=-1)

    def q_of_own_action(self, obs: th.Tensor, joint_one_hot: th.Tensor, own_one_hot: th.Tensor) -> th.Tensor:
        """Q_i with agent i's action replaced by ``own_one_hot[:, i]`` and the others' kept (the actor's objective).

        :param obs: ``(B, n, obs_dim)``
        :param joint_one_hot: ``(B, n, sum(nvec_agent))`` the others' actions (from the replay buffer)
        :param own_one_hot: ``(B, n, sum(nvec_agent))`` each agent's differentiable action
        :return: ``(B, n)``
        """
        flat_obs = obs.float().reshape(obs.shape[0], -1)
        eye = th.eye(self.n_agents, device=obs.device).unsqueeze(0).unsqueeze(-1)  # (1, n, n, 1)
        q = []
        for i, critic in enumerate(self.critics):
            joint = joint_one_hot * (1 - eye[:, i]) + own_one_hot * eye[:, i]  # agent i's block replaced
            q.append(critic(th.cat([flat_obs, joint.reshape(obs.shape[0], -1)], dim=-1)))
        return th.cat(q, dim=-1)

    def actions_from_logits(self, logits: th.Tensor, deterministic: bool) -> th.Tensor:
        """Integer actions: ``argmax(logits)`` or a Gumbel-max sample (= a categorical sample) per sub-action.

        :param logits: ``(B, n, sum(nvec_agent))`` (masked)
        :param deterministic: take the most likely options
        :return: ``(B, n * d)``
        """
        if not deterministic:
            gumbel = -th.empty_like(logits).exponential_().log()
            logits = logits + gumbel
        picks = [block.argmax(dim=-1) for block in th.split(logits, self.sizes, dim=-1)]  # d × (B, n)
        return th.stack(picks, dim=-1).reshape(logits.shape[0], -1)

    def _predict(  # type: ignore[override]
        self, observation: PyTorchObs, deterministic: bool = False, action_masks: th.Tensor | None = None
    ) -> th.Tensor:
        obs = observation if observation.dim() == 3 else observation.unsqueeze(0)  # type: ignore[union-attr]
        return self.actions_from_logits(self.masked(self.logits(obs), action_masks), deterministic)  # type: ignore[arg-type]

    def forward(self, obs: th.Tensor, deterministic: bool = False) -> th.Tensor:  # type: ignore[override]
        """Actions of every agent (no masks).

        :param obs: ``(B, n, obs_dim)``
        :param deterministic: take the most likely options
        :return: ``(B, n * d)``
        """
        return self._predict(obs, deterministic)

    def set_training_mode(self, mode: bool) -> None:
        """Training mode of the actors and critics (the targets stay in eval mode).

        :param mode: True for training
        """
        self.actors.train(mode)
        self.critics.train(mode)
        self.training = mode


#: The SB3 alias (``MADDPG("MlpPolicy", env)``).
MlpPolicy = MADDPGPolicy
