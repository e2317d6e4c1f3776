"""MADDPG for composite discrete actions, on SB3's off-policy machinery (OffPolicyAlgorithm, replay buffer, polyak_update)."""

from __future__ import annotations

from typing import Any, ClassVar, TypeVar

import gymnasium as gym
import numpy as np
import torch as th
import torch.nn.functional as F
from stable_baselines3.common.buffers import ReplayBuffer
from stable_baselines3.common.noise import ActionNoise
from stable_baselines3.common.off_policy_algorithm import OffPolicyAlgorithm
from stable_baselines3.common.policies import BasePolicy
from stable_baselines3.common.type_aliases import GymEnv, MaybeCallback, Schedule
from stable_baselines3.common.utils import polyak_update
from stable_baselines3.common.vec_env import VecEnv

from sb3_ma2dbt.maddpg.buffers import TeamReplayBuffer, TeamReplayBufferSamples
from sb3_ma2dbt.maddpg.policies import MADDPGPolicy
from sb3_ma2dbt.common.devices import check_device
from sb3_ma2dbt.common.team_policies import team_spaces
from sb3_ma2dbt.common.team_algorithm import TeamAlgorithm
from sb3_ma2dbt.maddpg.policies import MlpPolicy

__all__ = ["MADDPG"]

SelfMADDPG = TypeVar("SelfMADDPG", bound="MADDPG")


def _clip_each(parameters: Any, max_norm: float) -> None:
    """Clip every parameter's gradient to norm ``max_norm`` on its own (openai/maddpg's ``clip_by_norm``)."""
    grads = [p.grad for p in parameters if p.grad is not None]
    if not grads:
        return
    norms = th.stack([th.linalg.vector_norm(g) for g in grads])
    scales = th.clamp(max_norm / (norms + 1e-6), max=1.0)
    for grad, scale in zip(grads, scales):
        grad.mul_(scale)


class MADDPG(TeamAlgorithm, OffPolicyAlgorithm):
    """Multi-Agent Deep Deterministic Policy Gradient (MADDPG) with straight-through Gumbel-softmax actors.

    Paper: Lowe, Wu, Tamar, Harb, Abbeel & Mordatch, "Multi-Agent Actor-Critic for Mixed
    Cooperative-Competitive Environments", NIPS 2017 (https://arxiv.org/abs/1706.02275), Algorithm 1.
    SB3's DDPG/TD3 accept only Box actions; here every agent's composite discrete action (its
    sub-actions of the team view's ``MultiDiscrete``) is drawn by its own actor as one straight-through
    Gumbel-softmax sample per sub-action, and every agent has a centralised critic over all observations
    and all one-hot actions (:class:`~sb3_ma2dbt.maddpg.policies.MADDPGPolicy`). One update
    (every ``train_freq`` steps, ``gradient_steps`` times) samples one batch for all agents and:

    1. critics: y = r + γ (1 − done) Q'_i(o′, a′) with a′ sampled from the target actors on o′ (masked by
       the next masks); minimise (Q_i(o, a) − y)²;
    2. actors: maximise Q_i(o, a₁ … aᵢ … aₙ) with aᵢ the straight-through sample of actor i and the other
       agents' actions from the buffer, plus ``actor_reg`` · mean(logitsᵢ²) (openai/maddpg's regulariser);
    3. targets: Polyak averaging with τ.

    Gradients are clipped per tensor to ``max_grad_norm`` (openai/maddpg's ``clip_by_norm``). Defaults are
    openai/maddpg's: lr 1e-2, γ 0.95, batch 1024, τ 0.01, clip 0.5, an update every 100 steps, learning
    from 1024 · 25 transitions. ``MADDPG("GoTogether-v0")`` (an env id alone) uses the default policy.

    :param policy: the policy (``"MlpPolicy"`` or a class), or an env id when it is the only argument
    :param env: the env: a team-view ``gym.Env``, a ``VecEnv`` of them, or a registered env id
    :param learning_rate: learning rate of actors and critics (constant or schedule)
    :param buffer_size: replay buffer size
    :param learning_starts: uniformly random (valid) actions for this many steps before learning
    :param batch_size: transitions per update
    :param tau: Polyak coefficient of the target updates
    :param gamma: discount factor
    :param train_freq: update every ``train_freq`` steps (or ``(n, "episode")``)
    :param gradient_steps: updates per training round (-1: as many as steps collected)
    :param max_grad_norm: per-tensor gradient clipping norm
    :param actor_reg: weight of the squared-logits regulariser of the actors
    :param stats_window_size: episodes averaged in the rollout logs
    :param tensorboard_log: tensorboard log folder (None: none)
    :param policy_kwargs: keyword arguments of the policy (``net_arch``, ``activation_fn``, ``gumbel_tau``)
    :param verbose: 0 none, 1 training information, 2 debug
    :param seed: seed of the pseudo-random generators
    :param device: torch device
    :param _init_setup_model: build the networks at construction
    """

    policy_aliases: ClassVar[dict[str, type[BasePolicy]]] = {"MlpPolicy": MlpPolicy}
    policy: MADDPGPolicy
    replay_buffer: TeamReplayBuffer

    def __init__(
        self,
        policy: str | type[MADDPGPolicy] = "MlpPolicy",
        env: GymEnv | str | None = None,
        learning_rate: float | Schedule = 1e-2,
        buffer_size: int = 1_000_000,
        learning_starts: int = 1024 * 25,
        batch_size: int = 1024,
        tau: float = 0.01,
        gamma: float = 0.95,
        train_freq: int | tuple[int, str] = 100,
        gradient_steps: int = 1,
        max_grad_norm: float = 0.5,
        actor_reg: float = 1e-3,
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
            raise ValueError("MADDPG needs an env: MADDPG('GoTogether-v0') or MADDPG('MlpPolicy', env).")
        if batch_size < 1 or buffer_size < 1:
            raise ValueError(f"batch_size and buffer_size must be ≥ 1, got {batch_size} and {buffer_size}.")
        super().__init__(
            policy,
            env,  # type: ignore[arg-type]
            learning_rate,
            buffer_size=buffer_size,
            learning_starts=learning_starts,
            batch_size=batch_size,
            tau=tau,
            gamma=gamma,
            train_freq=train_freq,
            gradient_steps=gradient_steps,
            replay_buffer_class=TeamReplayBuffer,
            policy_kwargs=policy_kwargs,
            stats_window_size=stats_window_size,
            tensorboard_log=tensorboard_log,
            verbose=verbose,
            device=device,
            support_multi_env=True,
            seed=seed,
            sde_support=False,
            supported_action_spaces=None,  # checked below, with a clearer error than SB3's assertion
        )
        if self.env is not None:
            team_spaces(self.observation_space, self.action_space, algorithm="MADDPG")
        self.max_grad_norm = max_grad_norm
        self.actor_reg = actor_reg
        self.algorithm_class = f"{type(self).__module__}.{type(self).__qualname__}"
        if _init_setup_model:
            self._setup_model()

    def _setup_model(self) -> None:
        n_agents, _, nvec_agent = team_spaces(self.observation_space, self.action_space, algorithm="MADDPG")
        self.replay_buffer_kwargs = {**self.replay_buffer_kwargs, "mask_size": n_agents * int(nvec_agent.sum())}
        super()._setup_model()

    # ------------------------------------------------------------------ acting
    def _action_masks(self, env: VecEnv | None) -> np.ndarray | None:
        """The envs' current action masks, or None when no env supplies any."""
        if env is None:
            return None
        if not hasattr(self, "_masks_supported"):
            self._masks_supported = env.has_attr("action_masks") and any(env.get_attr("provides_action_masks"))
        if not self._masks_supported:
            return None
        return np.stack(env.env_method("action_masks")).reshape(env.num_envs, -1)

    def _sample_action(
        self, learning_starts: int, action_noise: ActionNoise | None = None, n_envs: int = 1
    ) -> tuple[np.ndarray, np.ndarray]:
        """Uniformly random valid actions before ``learning_starts``, then the actors' Gumbel-max samples.

        :param learning_starts: steps of random actions
        :param action_noise: must be None (exploration is the actors' sampling)
        :param n_envs: number of envs
        :return: the actions for the env and for the buffer (the same integers)
        """
        if action_noise is not None:
            raise ValueError("MADDPG explores by sampling its discrete actors; action_noise is not supported.")
        masks = self._action_masks(self.env)
        self._last_masks = masks
        masks_t = None if masks is None else th.as_tensor(masks, device=self.device)
        with th.no_grad():
            if self.num_timesteps < learning_starts:
                logits = th.zeros(n_envs, self.policy.n_agents, self.policy.option_dim, device=self.device)
                actions = self.policy.actions_from_logits(self.policy.masked(logits, masks_t), deterministic=False)
            else:
                obs = th.as_tensor(np.asarray(self._last_obs, dtype=np.float32), device=self.device)
                actions = self.policy._predict(obs, deterministic=False, action_masks=masks_t)
        actions_np = actions.cpu().numpy()
        return actions_np, actions_np

    def _store_transition(
        self,
        replay_buffer: ReplayBuffer,
        buffer_action: np.ndarray,
        new_obs: np.ndarray | dict[str, np.ndarray],
        reward: np.ndarray,
        dones: np.ndarray,
        infos: list[dict[str, Any]],
    ) -> None:
        if isinstance(replay_buffer, TeamReplayBuffer):
            replay_buffer.set_current_masks(getattr(self, "_last_masks", None))
        super()._store_transition(replay_buffer, buffer_action, new_obs, reward, dones, infos)

    # ------------------------------------------------------------------ update
    def train(self, gradient_steps: int, batch_size: int = 100) -> None:
        """Critic, actor and target updates (Algorithm 1 of the paper), ``gradient_steps`` times.

        :param gradient_steps: updates to do
        :param batch_size: transitions per update
        """
        self.policy.set_training_mode(True)
        self._update_learning_rate([self.policy.actor_optimizer, self.policy.critic_optimizer])
        policy = self.policy
        actor_losses, critic_losses = [], []
        for _ in range(gradient_steps):
            data: TeamReplayBufferSamples = self.replay_buffer.sample(batch_size, env=self._vec_normalize_env)  # type: ignore[assignment]
            joint = policy.one_hot(data.actions)  # (B, n, S)

            # 1. critics: y = r + γ (1 − done) Q'_i(o′, a′), a′ from the target actors
            with th.no_grad():
                next_logits = policy.masked(policy.logits(data.next_observations, target=True), data.next_action_masks)
                next_joint = policy.sample_one_hot(next_logits)
                target_q = policy.q_values(data.next_observations, next_joint, target=True)  # (B, n)
                y = data.rewards + (1 - data.dones) * self.gamma * target_q
            current_q = policy.q_values(data.observations, joint)
            critic_loss = F.mse_loss(current_q, y, reduction="none").mean(dim=0).sum()  # Σ_i of each agent's MSE
            policy.critic_optimizer.zero_grad()
            critic_loss.backward()
            _clip_each(policy.critics.parameters(), self.max_grad_norm)
            policy.critic_optimizer.step()

            # 2. actors: maximise Q_i with agent i's straight-through sample, the others' actions from the buffer
            logits = policy.logits(data.observations)
            own = policy.sample_one_hot(policy.masked(logits, data.action_masks))
            q_own = policy.q_of_own_action(data.observations, joint, own)  # (B, n)
            regulariser = (logits**2).mean(dim=(0, 2)).sum()
            actor_loss = -q_own.mean(dim=0).sum() + self.actor_reg * regulariser
            policy.actor_optimizer.zero_grad()
            actor_loss.backward()
            _clip_each(policy.actors.parameters(), self.max_grad_norm)
            policy.actor_optimizer.step()

            # 3. targets
            polyak_update(policy.actors.parameters(), policy.actors_target.parameters(), self.tau)
            polyak_update(policy.critics.parameters(), policy.critics_target.parameters(), self.tau)
            actor_losses.append(actor_loss.item())
            critic_losses.append(critic_loss.item())
        self._n_updates += gradient_steps
        self.logger.record("train/n_updates", self._n_updates, exclude="tensorboard")
        self.logger.record("train/actor_loss", np.mean(actor_losses))
        self.logger.record("train/critic_loss", np.mean(critic_losses))

    def learn(  # type: ignore[override]
        self: SelfMADDPG,
        total_timesteps: int,
        callback: MaybeCallback = None,
        log_interval: int = 4,
        tb_log_name: str = "MADDPG",
        reset_num_timesteps: bool = True,
        progress_bar: bool = False,
    ) -> SelfMADDPG:
        """Train.

        :param total_timesteps: team-steps to train for, summed over the envs
        :param callback: SB3 callback(s)
        :param log_interval: episodes between log dumps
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
        return [*super()._excluded_save_params(), "_masks_supported", "_last_masks"]

    def _get_torch_save_params(self) -> tuple[list[str], list[str]]:
        return ["policy", "policy.actor_optimizer", "policy.critic_optimizer"], []
