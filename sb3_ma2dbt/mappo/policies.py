"""The MAPPO actor-critic: a shared actor on (own observation, agent id) and a centralised critic.

Yu et al., "The Surprising Effectiveness of PPO in Cooperative Multi-Agent Games" (NeurIPS 2022
Datasets and Benchmarks), sections 3–4:

* **actor** — one network shared by every agent: input ``[oⁱ, onehot(i)]`` → MLP → one categorical head
  per sub-action (an agent's composite action is a product of independent categoricals; the env's
  action masks are applied to the logits);
* **critic** — one network shared by every agent, on an *agent-specific global state*:
  ``[s, oⁱ, onehot(i)]`` where ``s`` is the env's ``state()`` (``info["state"]``) when it has one, else
  the joint observation of the team (MAPPO's "EP" and "AS" inputs concatenated);
* **death masking** — for an agent that is not alive the global part ``s`` of its critic input is
  zeroed (its own observation is already zero in the team view), leaving ``[0, 0, onehot(i)]``;
* **value normalisation** — the critic predicts standardised values; :class:`~sb3_ma2dbt.common.value_norm.ValueNorm`
  (registered buffers, saved with the policy) maps them to return units.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import torch as th
from gymnasium import spaces
from sb3_contrib.common.maskable.distributions import MaskableMultiCategoricalDistribution
from stable_baselines3.common.type_aliases import PyTorchObs, Schedule
from torch import nn

from sb3_ma2dbt.common.team_policies import team_spaces
from sb3_ma2dbt.common.team_policies import TeamBasePolicy, mlp
from sb3_ma2dbt.common.value_norm import ValueNorm
from sb3_ma2dbt.common.optim import make_optimizer

__all__ = ["MAPPOPolicy", "MlpPolicy"]


class MAPPOPolicy(TeamBasePolicy):
    """Shared actor and centralised critic of MAPPO over a team view.

    :param observation_space: the team observation space ``Box(n_agents, obs_dim)``
    :param action_space: the flat joint ``MultiDiscrete`` action space (agent-major)
    :param lr_schedule: learning-rate schedule of the optimizer
    :param state_dim: width of the env's global state (``info["state"]``); 0 makes the critic use the
        flat joint observation instead
    :param net_arch: hidden widths, ``dict(pi=[...], vf=[...])`` or one list for both
    :param activation_fn: activation of the hidden layers
    :param feature_norm: LayerNorm on the actor's and the critic's inputs (MAPPO's default)
    :param ortho_init: orthogonal initialisation (gain √2 hidden, 0.01 actor head, 1 critic head)
    :param value_norm: standardise the critic's targets with running statistics
    :param optimizer_class: the optimizer (one over actor and critic)
    :param optimizer_kwargs: its keyword arguments
    """

    def __init__(
        self,
        observation_space: spaces.Box,
        action_space: spaces.MultiDiscrete,
        lr_schedule: Schedule,
        state_dim: int = 0,
        net_arch: dict[str, list[int]] | list[int] | None = None,
        activation_fn: type[nn.Module] = nn.ReLU,
        feature_norm: bool = True,
        ortho_init: bool = True,
        value_norm: bool = True,
        optimizer_class: type[th.optim.Optimizer] = th.optim.Adam,
        optimizer_kwargs: dict[str, Any] | None = None,
    ) -> None:
        super().__init__(observation_space, action_space, optimizer_class=optimizer_class, optimizer_kwargs=optimizer_kwargs)
        self.n_agents, self.obs_dim, self.nvec_agent = team_spaces(observation_space, action_space, algorithm="MAPPO")
        if state_dim < 0:
            raise ValueError(f"state_dim must be ≥ 0, got {state_dim}.")
        if net_arch is None:
            net_arch = {"pi": [64, 64], "vf": [64, 64]}
        if isinstance(net_arch, list):
            net_arch = {"pi": list(net_arch), "vf": list(net_arch)}
        self.state_dim = int(state_dim)
        self.net_arch = net_arch
        self.activation_fn = activation_fn
        self.feature_norm = feature_norm
        self.ortho_init = ortho_init
        self.use_value_norm = value_norm
        self.n_sub = len(self.nvec_agent)
        self.action_dims = [int(m) for m in self.nvec_agent]
        global_dim = self.state_dim if self.state_dim > 0 else self.n_agents * self.obs_dim
        self.register_buffer("agent_ids", th.eye(self.n_agents), persistent=False)
        self.actor = mlp(self.obs_dim + self.n_agents, net_arch["pi"], int(self.nvec_agent.sum()), activation_fn, feature_norm)
        self.critic = mlp(global_dim + self.obs_dim + self.n_agents, net_arch["vf"], 1, activation_fn, feature_norm)
        self.value_norm = ValueNorm()
        self.action_dist = MaskableMultiCategoricalDistribution(self.action_dims)
        if ortho_init:
            for net, head_gain in ((self.actor, 0.01), (self.critic, 1.0)):
                linears = [m for m in net if isinstance(m, nn.Linear)]
                for layer in linears:
                    nn.init.orthogonal_(layer.weight, gain=head_gain if layer is linears[-1] else np.sqrt(2))
                    nn.init.zeros_(layer.bias)
        self.optimizer = make_optimizer(self.optimizer_class, self.parameters(), lr_schedule(1), self.optimizer_kwargs)

    def _get_constructor_parameters(self) -> dict[str, Any]:
        data = super()._get_constructor_parameters()
        data.update(
            state_dim=self.state_dim,
            net_arch=self.net_arch,
            activation_fn=self.activation_fn,
            feature_norm=self.feature_norm,
            ortho_init=self.ortho_init,
            value_norm=self.use_value_norm,
            optimizer_class=self.optimizer_class,
            optimizer_kwargs=self.optimizer_kwargs,
        )
        return data

    # ------------------------------------------------------------------ pieces
    def _with_ids(self, obs: th.Tensor) -> th.Tensor:
        ids = self.agent_ids.unsqueeze(0).expand(obs.shape[0], -1, -1)  # (B, n, n)
        return th.cat([obs.float(), ids], dim=-1)  # (B, n, obs_dim + n)

    def distribution(self, obs: th.Tensor, action_masks: th.Tensor | None = None) -> MaskableMultiCategoricalDistribution:
        """The actor's distribution over every agent's sub-actions, rows ``B·n`` (agent-major).

        :param obs: ``(B, n, obs_dim)``
        :param action_masks: ``(B, n * sum(nvec_agent))`` flat env masks, or None
        :return: the masked distribution (log-probabilities and entropies per agent)
        """
        logits = self.actor(self._with_ids(obs))  # (B, n, sum nvec)
        dist = self.action_dist.proba_distribution(logits.reshape(-1, int(self.nvec_agent.sum())))
        if action_masks is not None:
            dist.apply_masking(action_masks.reshape(-1, int(self.nvec_agent.sum())))
        return dist

    def critic_input(self, obs: th.Tensor, state: th.Tensor | None, alive: th.Tensor | None) -> th.Tensor:
        """The agent-specific global state ``[s·aliveⁱ, oⁱ, onehot(i)]`` of every agent.

        :param obs: ``(B, n, obs_dim)``
        :param state: ``(B, state_dim)`` (ignored when ``state_dim`` is 0)
        :param alive: ``(B, n)`` alive flags, or None (all alive)
        :return: ``(B, n, global_dim + obs_dim + n)``
        """
        batch = obs.shape[0]
        if self.state_dim > 0:
            if state is None or state.shape[-1] != self.state_dim:
                got = None if state is None else tuple(state.shape)
                raise ValueError(f"The critic needs the env's state (width {self.state_dim}), got {got}.")
            glob = state.float().reshape(batch, self.state_dim)
        else:
            glob = obs.float().reshape(batch, -1)
        glob = glob.unsqueeze(1).expand(-1, self.n_agents, -1)  # (B, n, global_dim)
        if alive is not None:
            glob = glob * alive.float().unsqueeze(-1)  # death masking
        return th.cat([glob, self._with_ids(obs)], dim=-1)

    def normalized_values(self, obs: th.Tensor, state: th.Tensor | None, alive: th.Tensor | None) -> th.Tensor:
        """The critic's raw (standardised) output.

        :param obs: ``(B, n, obs_dim)``
        :param state: ``(B, state_dim)`` or None
        :param alive: ``(B, n)`` or None
        :return: ``(B, n)``
        """
        return self.critic(self.critic_input(obs, state, alive)).squeeze(-1)

    def to_return_units(self, normalized: th.Tensor) -> th.Tensor:
        """De-normalise critic outputs (identity without value normalisation).

        :param normalized: standardised values
        :return: values in return units
        """
        return self.value_norm.denormalize(normalized) if self.use_value_norm else normalized

    def predict_values(self, obs: th.Tensor, state: th.Tensor | None = None, alive: th.Tensor | None = None) -> th.Tensor:  # type: ignore[override]
        """Values in return units.

        :param obs: ``(B, n, obs_dim)``
        :param state: ``(B, state_dim)`` or None
        :param alive: ``(B, n)`` or None
        :return: ``(B, n)``
        """
        return self.to_return_units(self.normalized_values(obs, state, alive))

    def forward(  # type: ignore[override]
        self,
        obs: th.Tensor,
        state: th.Tensor | None = None,
        alive: th.Tensor | None = None,
        action_masks: th.Tensor | None = None,
        deterministic: bool = False,
    ) -> tuple[th.Tensor, th.Tensor, th.Tensor, th.Tensor]:
        """Sample a joint action and score it.

        :param obs: ``(B, n, obs_dim)``
        :param state: ``(B, state_dim)`` or None
        :param alive: ``(B, n)`` or None
        :param action_masks: ``(B, n * sum(nvec_agent))`` or None
        :param deterministic: most likely options instead of sampling
        :return: actions ``(B, n * d)``, values in return units ``(B, n)``, normalised values ``(B, n)``,
            log-probabilities ``(B, n)``
        """
        batch = obs.shape[0]
        dist = self.distribution(obs, action_masks)
        actions = dist.get_actions(deterministic=deterministic)  # (B·n, d)
        log_prob = dist.log_prob(actions).reshape(batch, self.n_agents)
        norm_values = self.normalized_values(obs, state, alive)
        return actions.reshape(batch, -1), self.to_return_units(norm_values), norm_values, log_prob

    def evaluate_actions(  # type: ignore[override]
        self,
        obs: th.Tensor,
        actions: th.Tensor,
        state: th.Tensor | None = None,
        alive: th.Tensor | None = None,
        action_masks: th.Tensor | None = None,
    ) -> tuple[th.Tensor, th.Tensor, th.Tensor]:
        """Score stored joint actions.

        :param obs: ``(B, n, obs_dim)``
        :param actions: ``(B, n * d)``
        :param state: ``(B, state_dim)`` or None
        :param alive: ``(B, n)`` or None
        :param action_masks: ``(B, n * sum(nvec_agent))`` or None
        :return: normalised values ``(B, n)``, log-probabilities ``(B, n)``, entropies ``(B, n)``
        """
        batch = obs.shape[0]
        dist = self.distribution(obs, action_masks)
        log_prob = dist.log_prob(actions.long().reshape(-1, self.n_sub)).reshape(batch, self.n_agents)
        entropy = dist.entropy().reshape(batch, self.n_agents)
        return self.normalized_values(obs, state, alive), log_prob, entropy

    # ------------------------------------------------------------------ acting
    def _predict(  # type: ignore[override]
        self, observation: PyTorchObs, deterministic: bool = False, action_masks: th.Tensor | None = None
    ) -> th.Tensor:
        obs = observation if observation.dim() == 3 else observation.unsqueeze(0)  # type: ignore[union-attr]
        dist = self.distribution(obs, action_masks)  # type: ignore[arg-type]
        return dist.get_actions(deterministic=deterministic).reshape(obs.shape[0], -1)  # type: ignore[union-attr]


#: The SB3 alias (``MAPPO("MlpPolicy", env)``).
MlpPolicy = MAPPOPolicy
