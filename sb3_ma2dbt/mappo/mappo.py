"""MAPPO: multi-agent PPO with a shared actor and a centralised critic, on SB3's on-policy machinery."""

from __future__ import annotations

from typing import Any, ClassVar, TypeVar

import gymnasium as gym
import numpy as np
import torch as th
import torch.nn.functional as F
from gymnasium import spaces
from stable_baselines3.common.buffers import RolloutBuffer
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.on_policy_algorithm import OnPolicyAlgorithm
from stable_baselines3.common.policies import BasePolicy
from stable_baselines3.common.type_aliases import GymEnv, MaybeCallback, Schedule
from stable_baselines3.common.utils import FloatSchedule, explained_variance, obs_as_tensor
from stable_baselines3.common.vec_env import VecEnv, VecEnvWrapper

from sb3_ma2dbt.mappo.buffers import MAPPORolloutBuffer
from sb3_ma2dbt.mappo.policies import MAPPOPolicy
from sb3_ma2dbt.common.devices import check_device
from sb3_ma2dbt.common.team_policies import team_spaces
from sb3_ma2dbt.common.team_algorithm import TeamAlgorithm
from sb3_ma2dbt.mappo.policies import MlpPolicy

__all__ = ["MAPPO", "base_vec_env"]

SelfMAPPO = TypeVar("SelfMAPPO", bound="MAPPO")

_VALUE_LOSSES = ("huber", "mse")


def base_vec_env(env: VecEnv) -> VecEnv:
    """The innermost VecEnv under any ``VecEnvWrapper`` (whose ``reset_infos`` are the real ones).

    :param env: a VecEnv, possibly wrapped
    :return: the VecEnv that steps the envs
    """
    while isinstance(env, VecEnvWrapper):
        env = env.venv
    return env


def _masked_mean(x: th.Tensor, mask: th.Tensor) -> th.Tensor:
    return (x * mask).sum() / mask.sum().clamp(min=1.0)


class MAPPO(TeamAlgorithm, OnPolicyAlgorithm):
    """Multi-Agent PPO (MAPPO) with parameter sharing and a centralised value function.

    Paper: Yu, Velu, Vinitsky, Gao, Wang, Bayen & Wu, "The Surprising Effectiveness of PPO in Cooperative
    Multi-Agent Games", NeurIPS 2022 Datasets and Benchmarks (https://arxiv.org/abs/2103.01955). One actor
    shared by every agent acts on the agent's own observation and its id; one critic scores an
    agent-specific global state (the env's ``state()`` — ``info["state"]`` of the team view — or, without
    one, the joint observation — plus the agent's observation and id). The critic learns standardised
    returns (value normalisation, statistics saved as buffers); dead agents (``info["alive"] == 0``) get a
    death-masked critic input and are left out of the policy and entropy losses (MAPPO's policy active
    masks); the critic still learns their value — the team's return from there on, which GAE needs at the
    step an agent leaves. The PPO ratio is per agent (its sub-actions' log-probabilities summed); the env's
    action masks are honoured.

    The env must be a team view (:class:`sb3_ma2dbt.TeamEnv`, which every registered id returns).
    ``MAPPO("FireFighter-v0")`` (an env id alone) uses the default policy.

    :param policy: the policy (``"MlpPolicy"`` or a class), or an env id when it is the only argument
    :param env: the env: a team-view ``gym.Env``, a ``VecEnv`` of them, or a registered env id
    :param learning_rate: learning rate of actor and critic (constant or schedule)
    :param n_steps: steps per env in one rollout
    :param batch_size: team-steps per minibatch
    :param n_epochs: passes over each rollout (MAPPO: 5–15)
    :param gamma: discount factor
    :param gae_lambda: GAE's λ
    :param clip_range: PPO's ε (MAPPO recommends ≤ 0.2), constant or schedule
    :param clip_range_vf: clipping of the value update around the rollout's values, in normalised units
        (None: none)
    :param normalize_advantage: standardise the advantages of live agents over each minibatch
    :param ent_coef: weight of the entropy bonus
    :param vf_coef: weight of the value loss
    :param value_loss: ``"huber"`` (MAPPO's, with ``huber_delta``) or ``"mse"``
    :param huber_delta: δ of the Huber value loss
    :param max_grad_norm: gradient clipping norm
    :param target_kl: early-stop an update when the approximate KL exceeds 1.5 × this (None: never)
    :param stats_window_size: episodes averaged in the rollout logs
    :param tensorboard_log: tensorboard log folder (None: none)
    :param policy_kwargs: keyword arguments of the policy (``net_arch``, ``activation_fn``, ``value_norm``,
        ``state_dim``: by default the width of the env's ``state_space``, 0 when it has none)
    :param verbose: 0 none, 1 training information, 2 debug
    :param seed: seed of the pseudo-random generators
    :param device: torch device
    :param _init_setup_model: build the networks at construction
    """

    policy_aliases: ClassVar[dict[str, type[BasePolicy]]] = {"MlpPolicy": MlpPolicy}
    policy: MAPPOPolicy
    rollout_buffer: MAPPORolloutBuffer

    def __init__(
        self,
        policy: str | type[MAPPOPolicy] = "MlpPolicy",
        env: GymEnv | str | None = None,
        learning_rate: float | Schedule = 5e-4,
        n_steps: int = 256,
        batch_size: int = 256,
        n_epochs: int = 10,
        gamma: float = 0.99,
        gae_lambda: float = 0.95,
        clip_range: float | Schedule = 0.2,
        clip_range_vf: float | Schedule | None = 0.2,
        normalize_advantage: bool = True,
        ent_coef: float = 0.01,
        vf_coef: float = 1.0,
        value_loss: str = "huber",
        huber_delta: float = 10.0,
        max_grad_norm: float = 10.0,
        target_kl: float | None = None,
        stats_window_size: int = 100,
        tensorboard_log: str | None = None,
        policy_kwargs: dict[str, Any] | None = None,
        verbose: int = 0,
        seed: int | None = None,
        device: th.device | str = "auto",
        _init_setup_model: bool = True,
    ) -> None:
        check_device(device)
        if env is None and isinstance(policy, str) and policy not in self.policy_aliases:
            if policy not in gym.registry:
                raise ValueError(
                    f"{policy!r} is neither a policy ({list(self.policy_aliases)}) nor a registered env id. "
                    "Did you `import envs` (done by `import sb3_ma2dbt`) or misspell the id?"
                )
            policy, env = "MlpPolicy", policy
        if env is None and _init_setup_model:
            raise ValueError("MAPPO needs an env: MAPPO('FireFighter-v0') or MAPPO('MlpPolicy', env).")
        if value_loss not in _VALUE_LOSSES:
            raise ValueError(f"Unknown value_loss {value_loss!r}; choose one of {_VALUE_LOSSES}.")
        if batch_size < 1 or n_steps < 1 or n_epochs < 1:
            raise ValueError(f"batch_size, n_steps and n_epochs must be ≥ 1, got {batch_size}, {n_steps}, {n_epochs}.")
        super().__init__(
            policy,
            env,  # type: ignore[arg-type]
            learning_rate=learning_rate,
            n_steps=n_steps,
            gamma=gamma,
            gae_lambda=gae_lambda,
            ent_coef=ent_coef,
            vf_coef=vf_coef,
            max_grad_norm=max_grad_norm,
            use_sde=False,
            sde_sample_freq=-1,
            stats_window_size=stats_window_size,
            tensorboard_log=tensorboard_log,
            policy_kwargs=policy_kwargs,
            verbose=verbose,
            device=device,
            seed=seed,
            _init_setup_model=False,
        )
        if self.env is not None:
            team_spaces(self.observation_space, self.action_space, algorithm="MAPPO")
        self.batch_size = batch_size
        self.n_epochs = n_epochs
        self.clip_range = clip_range
        self.clip_range_vf = clip_range_vf
        self.normalize_advantage = normalize_advantage
        self.value_loss = value_loss
        self.huber_delta = huber_delta
        self.target_kl = target_kl
        self.algorithm_class = f"{type(self).__module__}.{type(self).__qualname__}"
        if _init_setup_model:
            self._setup_model()

    def _wants_env_state(self) -> bool:
        """The centralised critic reads the env's state unless ``state_dim`` is 0 (the joint observation)."""
        policy = getattr(self, "policy", None)
        return policy is not None and policy.state_dim > 0

    def _setup_model(self) -> None:
        self._setup_lr_schedule()
        self.set_random_seed(self.seed)
        if "state_dim" not in self.policy_kwargs:
            state_space = None
            if self.env is not None and self.env.has_attr("state_space"):
                state_space = self.env.get_attr("state_space", indices=[0])[0]
            state_dim = int(np.prod(state_space.shape)) if isinstance(state_space, spaces.Box) else 0
            self.policy_kwargs = {**self.policy_kwargs, "state_dim": state_dim}  # a copy: the caller's dict stays as it was
        self.policy = self.policy_class(  # type: ignore[assignment]
            self.observation_space, self.action_space, self.lr_schedule, **self.policy_kwargs
        )
        self.policy = self.policy.to(self.device)
        self._ask_env_for_state()  # EscortVecEnv builds info["state"] only when asked
        self.rollout_buffer = MAPPORolloutBuffer(
            self.n_steps,
            self.observation_space,  # type: ignore[arg-type]
            self.action_space,  # type: ignore[arg-type]
            mask_size=self.policy.n_agents * int(self.policy.nvec_agent.sum()),
            state_dim=self.policy.state_dim,
            device=self.device,
            gamma=self.gamma,
            gae_lambda=self.gae_lambda,
            n_envs=self.n_envs,
        )
        self.clip_range = FloatSchedule(self.clip_range)
        if self.clip_range_vf is not None:
            if isinstance(self.clip_range_vf, (float, int)):
                assert self.clip_range_vf > 0, "`clip_range_vf` must be positive; pass None to deactivate value clipping."
            self.clip_range_vf = FloatSchedule(self.clip_range_vf)

    # ------------------------------------------------------------------ rollout
    def _action_masks(self, env: VecEnv) -> np.ndarray | None:
        """The envs' current action masks, or None when no env supplies any."""
        if not self._masks_supported:
            return None
        return np.stack(env.env_method("action_masks")).reshape(env.num_envs, -1)

    def _extras(self, info: dict[str, Any]) -> tuple[np.ndarray, np.ndarray]:
        """The global state and alive flags of one env's info (the team view's ``state`` and ``alive``).

        :param info: the info of a reset or a step
        :return: ``(state_dim,)`` and ``(n_agents,)``
        """
        n = self.policy.n_agents
        alive = np.asarray(info.get("alive", np.ones(n)), dtype=np.float32).reshape(n)
        if self.policy.state_dim == 0:
            return np.zeros(0, dtype=np.float32), alive
        if "state" not in info:
            raise KeyError(
                f"The critic uses the env's state (width {self.policy.state_dim}) but the env's info has no 'state'; "
                "pass policy_kwargs=dict(state_dim=0) to use the joint observation instead."
            )
        return np.asarray(info["state"], dtype=np.float32).reshape(self.policy.state_dim), alive

    def _extras_tensors(self, states: np.ndarray, alive: np.ndarray) -> tuple[th.Tensor | None, th.Tensor]:
        state_t = th.as_tensor(states, device=self.device) if self.policy.state_dim > 0 else None
        return state_t, th.as_tensor(alive, device=self.device)

    def _terminal_values(self, info: dict[str, Any]) -> np.ndarray:
        """Every agent's value of the final observation of an episode cut by a time limit (all counted alive).

        :param info: the last step's info (with ``terminal_observation`` and the final ``state``)
        :return: ``(n_agents,)`` values in return units
        """
        obs = th.as_tensor(np.asarray(info["terminal_observation"], dtype=np.float32)[None], device=self.device)
        state, _ = self._extras(info)
        state_t, _ = self._extras_tensors(state[None], np.ones((1, self.policy.n_agents), dtype=np.float32))
        with th.no_grad():
            return self.policy.predict_values(obs, state_t, None)[0].cpu().numpy()

    def collect_rollouts(
        self,
        env: VecEnv,
        callback: BaseCallback,
        rollout_buffer: RolloutBuffer,
        n_rollout_steps: int,
    ) -> bool:
        """Fill the rollout buffer with team-steps of the current policy.

        :param env: the training VecEnv
        :param callback: called at every step
        :param rollout_buffer: the :class:`MAPPORolloutBuffer` to fill
        :param n_rollout_steps: steps per env
        :return: False when a callback stopped training
        """
        assert self._last_obs is not None, "No previous observation was provided"
        assert isinstance(rollout_buffer, MAPPORolloutBuffer)
        if not hasattr(self, "_masks_supported"):
            self._masks_supported = env.has_attr("action_masks") and any(env.get_attr("provides_action_masks"))
        if getattr(self, "_extras_of", None) is not self._last_obs:
            # The env was reset (SB3's _setup_learn): the state and alive flags come from the reset infos.
            pairs = [self._extras(info) for info in base_vec_env(env).reset_infos]
            self._last_states = np.stack([p[0] for p in pairs])
            self._last_alive = np.stack([p[1] for p in pairs])
        self.policy.set_training_mode(False)
        n_steps = 0
        rollout_buffer.reset()
        callback.on_rollout_start()
        action_masks = self._action_masks(env)
        dones = np.zeros(env.num_envs, dtype=bool)
        while n_steps < n_rollout_steps:
            with th.no_grad():
                obs_tensor = obs_as_tensor(self._last_obs, self.device)  # type: ignore[arg-type]
                state_t, alive_t = self._extras_tensors(self._last_states, self._last_alive)
                masks_tensor = None if action_masks is None else th.as_tensor(action_masks, device=self.device)
                actions, values, norm_values, log_probs = self.policy(obs_tensor, state_t, alive_t, masks_tensor)  # type: ignore[arg-type]
            actions_np = actions.cpu().numpy()
            new_obs, rewards, dones, infos = env.step(actions_np)
            self.num_timesteps += env.num_envs
            callback.update_locals(locals())
            if not callback.on_step():
                return False
            self._update_info_buffer(infos, dones)
            n_steps += 1

            # Every agent's value target starts from the team reward; a time-limit end bootstraps each
            # agent's value of the final state (SB3 issue #633), the truncated agents counted alive.
            agent_rewards = np.repeat(np.asarray(rewards, dtype=np.float32)[:, None], self.policy.n_agents, axis=1)
            reset_infos = base_vec_env(env).reset_infos
            next_states, next_alive = np.empty_like(self._last_states), np.empty_like(self._last_alive)
            for idx, done in enumerate(dones):
                next_states[idx], next_alive[idx] = self._extras(reset_infos[idx] if done else infos[idx])
                info = infos[idx]
                if done and info.get("terminal_observation") is not None and info.get("TimeLimit.truncated", False):
                    agent_rewards[idx] += self.gamma * self._terminal_values(info)
            rollout_buffer.add(
                self._last_obs,  # type: ignore[arg-type]
                actions_np,
                agent_rewards,
                self._last_episode_starts,  # type: ignore[arg-type]
                values,
                log_probs,
                action_masks=action_masks,
                states=self._last_states,
                alive=self._last_alive,
                norm_value=norm_values,
            )
            self._last_obs = new_obs  # type: ignore[assignment]
            self._extras_of = new_obs
            self._last_states, self._last_alive = next_states, next_alive
            self._last_episode_starts = dones
            action_masks = self._action_masks(env)

        with th.no_grad():
            state_t, alive_t = self._extras_tensors(self._last_states, self._last_alive)
            values = self.policy.predict_values(obs_as_tensor(new_obs, self.device), state_t, alive_t)  # type: ignore[arg-type]
        rollout_buffer.compute_returns_and_advantage(last_values=values, dones=dones)
        callback.update_locals(locals())
        callback.on_rollout_end()
        return True

    # ------------------------------------------------------------------ update
    def _value_loss(self, returns: th.Tensor, values_pred: th.Tensor) -> th.Tensor:
        """Element-wise value loss (Huber or squared error)."""
        if self.value_loss == "huber":
            return F.huber_loss(values_pred, returns, delta=self.huber_delta, reduction="none")
        return F.mse_loss(values_pred, returns, reduction="none")

    def train(self) -> None:
        """One PPO update: per-agent clipped surrogate and entropy over live agents, (clipped) value loss over all."""
        self.policy.set_training_mode(True)
        self._update_learning_rate(self.policy.optimizer)
        clip_range = self.clip_range(self._current_progress_remaining)  # type: ignore[operator]
        clip_range_vf = None if self.clip_range_vf is None else self.clip_range_vf(self._current_progress_remaining)  # type: ignore[operator]
        if self.policy.use_value_norm:
            # The normaliser's statistics include this rollout's targets before the critic learns them.
            self.policy.value_norm.update(self.rollout_buffer.returns)

        entropy_losses, pg_losses, value_losses, clip_fractions, approx_kl_divs = [], [], [], [], []
        continue_training = True
        loss = th.zeros(())
        for epoch in range(self.n_epochs):
            approx_kl_divs = []
            for data in self.rollout_buffer.get(self.batch_size):
                states = data.states if self.policy.state_dim > 0 else None
                values, log_prob, entropy = self.policy.evaluate_actions(
                    data.observations, data.actions, states, data.alive, data.action_masks
                )
                alive = data.alive
                advantages = data.advantages  # (B, n), detached
                if self.normalize_advantage and alive.sum() > 1:
                    mean = _masked_mean(advantages, alive)
                    std = th.sqrt(_masked_mean((advantages - mean) ** 2, alive))
                    advantages = (advantages - mean) / (std + 1e-8)

                # PPO's clipped surrogate, one ratio per agent
                ratio = th.exp(log_prob - data.old_log_prob)
                policy_loss_1 = advantages * ratio
                policy_loss_2 = advantages * th.clamp(ratio, 1 - clip_range, 1 + clip_range)
                policy_loss = -_masked_mean(th.min(policy_loss_1, policy_loss_2), alive)

                returns = self.policy.value_norm.normalize(data.returns) if self.policy.use_value_norm else data.returns
                value_error = self._value_loss(returns, values)
                if clip_range_vf is not None:
                    values_clipped = data.old_values + th.clamp(values - data.old_values, -clip_range_vf, clip_range_vf)
                    value_error = th.max(value_error, self._value_loss(returns, values_clipped))
                value_loss = value_error.mean()  # every agent, the dead ones included (see the class docstring)
                entropy_loss = -_masked_mean(entropy, alive)
                loss = policy_loss + self.ent_coef * entropy_loss + self.vf_coef * value_loss

                pg_losses.append(policy_loss.item())
                value_losses.append(value_loss.item())
                entropy_losses.append(entropy_loss.item())
                clip_fractions.append(_masked_mean((th.abs(ratio - 1) > clip_range).float(), alive).item())
                with th.no_grad():
                    log_ratio = log_prob - data.old_log_prob
                    approx_kl_div = _masked_mean((th.exp(log_ratio) - 1) - log_ratio, alive).cpu().numpy()
                    approx_kl_divs.append(approx_kl_div)
                if self.target_kl is not None and approx_kl_div > 1.5 * self.target_kl:
                    continue_training = False
                    if self.verbose >= 1:
                        print(f"Early stopping at step {epoch} due to reaching max kl: {approx_kl_div:.2f}")
                    break

                self.policy.optimizer.zero_grad()
                loss.backward()
                th.nn.utils.clip_grad_norm_(self.policy.parameters(), self.max_grad_norm)
                self.policy.optimizer.step()
            self._n_updates += 1
            if not continue_training:
                break

        explained_var = explained_variance(self.rollout_buffer.values.flatten(), self.rollout_buffer.returns.flatten())
        self.logger.record("train/entropy_loss", np.mean(entropy_losses))
        self.logger.record("train/policy_gradient_loss", np.mean(pg_losses))
        self.logger.record("train/value_loss", np.mean(value_losses))
        self.logger.record("train/approx_kl", np.mean(approx_kl_divs))
        self.logger.record("train/clip_fraction", np.mean(clip_fractions))
        self.logger.record("train/loss", loss.item())
        self.logger.record("train/explained_variance", explained_var)
        self.logger.record("train/n_updates", self._n_updates, exclude="tensorboard")
        self.logger.record("train/clip_range", clip_range)
        if clip_range_vf is not None:
            self.logger.record("train/clip_range_vf", clip_range_vf)
        if self.policy.use_value_norm:
            self.logger.record("train/value_norm_mean", float(self.policy.value_norm.running_mean))
            self.logger.record("train/value_norm_std", float(self.policy.value_norm.running_var.sqrt()))

    def learn(  # type: ignore[override]
        self: SelfMAPPO,
        total_timesteps: int,
        callback: MaybeCallback = None,
        log_interval: int = 1,
        tb_log_name: str = "MAPPO",
        reset_num_timesteps: bool = True,
        progress_bar: bool = False,
    ) -> SelfMAPPO:
        """Train.

        :param total_timesteps: team-steps to train for, summed over the envs
        :param callback: SB3 callback(s)
        :param log_interval: iterations between log dumps
        :param tb_log_name: tensorboard run name
        :param reset_num_timesteps: restart the timestep count (False to continue a loaded model)
        :param progress_bar: show a tqdm/rich progress bar
        :return: the trained model
        """
        return super().learn(
            total_timesteps=total_timesteps,
            callback=callback,
            log_interval=log_interval,
            tb_log_name=tb_log_name,
            reset_num_timesteps=reset_num_timesteps,
            progress_bar=progress_bar,
        )

    def _excluded_save_params(self) -> list[str]:
        return [*super()._excluded_save_params(), "_masks_supported", "_extras_of", "_last_states", "_last_alive"]
