"""IPPO: SB3's PPO with one policy shared by every agent, over SuperSuit's standard recipe."""

from __future__ import annotations

from typing import Any, ClassVar, TypeVar

import numpy as np
import torch as th
from pettingzoo import ParallelEnv
from stable_baselines3 import PPO
from stable_baselines3.common.policies import ActorCriticPolicy, BasePolicy
from stable_baselines3.common.type_aliases import GymEnv, MaybeCallback, Schedule
from stable_baselines3.common.vec_env import VecEnv

from sb3_ma2dbt.common.devices import check_device
from sb3_ma2dbt.common.save_util import check_saved_algorithm, saved_value
from sb3_ma2dbt.common.supersuit_vec import make_supersuit_vec_env
from sb3_ma2dbt.ippo.policies import MlpPolicy

__all__ = ["IPPO"]

SelfIPPO = TypeVar("SelfIPPO", bound="IPPO")


def _is_env_spec(value: Any) -> bool:
    """Whether a value names or is a multi-agent env (an id string or a ParallelEnv)."""
    return isinstance(value, (str, ParallelEnv)) or hasattr(value, "possible_agents")


class IPPO(PPO):
    """Independent PPO (IPPO) with parameter sharing: every agent is one slot of SB3's ``PPO``.

    Paper: de Witt, Gupta, Makoviichuk, Makoviychuk, Torr, Sun & Whiteson, "Is Independent Learning All You
    Need in the StarCraft Multi-Agent Challenge?" (https://arxiv.org/abs/2011.09533); the recipe is
    SuperSuit's ``pettingzoo_env_to_vec_env_v1`` + ``concat_vec_envs_v1(base_class="stable_baselines3")``
    (Terry et al., "PettingZoo", NeurIPS 2021), with the traps of SuperSuit 3.11.0 fixed by
    :func:`~sb3_ma2dbt.common.supersuit_vec.make_supersuit_vec_env` (seeding, truncation flags, attributes,
    black death, seed collisions across processes). Each agent acts on its own observation with one
    shared actor-critic; the value is per agent on its own observation (no centralised critic). The
    timestep count is of agent-steps: one team-step of ``n_copies`` copies is ``n_copies · n_agents``.

    ``IPPO("FireFighter-v0")`` or ``IPPO(parallel_env)`` (alone) uses the default policy. Observations
    must be Box (black death zeroes them); actions may be anything SB3's PPO takes.

    :param policy: the policy (``"MlpPolicy"`` or a class), or the env when it is the only argument
    :param env: a PettingZoo ParallelEnv, a registered id of :mod:`envs`, or a VecEnv built by
        :func:`~sb3_ma2dbt.common.supersuit_vec.make_supersuit_vec_env`
    :param n_copies: copies of the env (SuperSuit's ``num_vec_envs``)
    :param num_cpus: SuperSuit processes (0: every copy in this process)
    :param env_kwargs: keyword arguments of ``parallel_env`` when ``env`` is an id
    :param learning_rate: learning rate (constant or schedule)
    :param n_steps: steps per slot in one rollout
    :param batch_size: agent-steps per minibatch
    :param n_epochs: passes over each rollout
    :param gamma: discount factor
    :param gae_lambda: GAE's λ
    :param clip_range: PPO's ε, constant or schedule
    :param clip_range_vf: clipping of the value update (None: none)
    :param normalize_advantage: standardise the advantages over each minibatch
    :param ent_coef: weight of the entropy bonus
    :param vf_coef: weight of the value loss
    :param max_grad_norm: gradient clipping norm
    :param target_kl: early-stop an update when the approximate KL exceeds 1.5 × this (None: never)
    :param stats_window_size: episodes averaged in the rollout logs (episodes of agents)
    :param tensorboard_log: tensorboard log folder (None: none)
    :param policy_kwargs: keyword arguments of SB3's ``ActorCriticPolicy``
    :param verbose: 0 none, 1 training information, 2 debug
    :param seed: seed of the pseudo-random generators and of the env copies (copy c gets ``seed + c``)
    :param device: torch device
    :param _init_setup_model: build the networks at construction
    """

    policy_aliases: ClassVar[dict[str, type[BasePolicy]]] = {"MlpPolicy": MlpPolicy}
    policy: ActorCriticPolicy

    def __init__(
        self,
        policy: str | type[ActorCriticPolicy] | ParallelEnv = "MlpPolicy",
        env: GymEnv | ParallelEnv | str | None = None,
        n_copies: int = 4,
        num_cpus: int = 0,
        env_kwargs: dict[str, Any] | None = None,
        learning_rate: float | Schedule = 3e-4,
        n_steps: int = 128,
        batch_size: int = 256,
        n_epochs: int = 10,
        gamma: float = 0.99,
        gae_lambda: float = 0.95,
        clip_range: float | Schedule = 0.2,
        clip_range_vf: float | Schedule | None = None,
        normalize_advantage: bool = True,
        ent_coef: float = 0.01,
        vf_coef: float = 0.5,
        max_grad_norm: float = 0.5,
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
        if env is None and _is_env_spec(policy) and not (isinstance(policy, str) and policy in self.policy_aliases):
            policy, env = "MlpPolicy", policy
        if env is None and _init_setup_model:
            raise ValueError("IPPO needs an env: IPPO('FireFighter-v0'), IPPO(parallel_env) or IPPO('MlpPolicy', env).")
        if env is not None and not isinstance(env, VecEnv):
            if not _is_env_spec(env):
                raise TypeError(
                    f"IPPO needs a PettingZoo ParallelEnv, one of this package's env ids, or a SuperSuit VecEnv; got "
                    f"{type(env).__name__}. For a team view use MAPPO, or pass its `.par_env`."
                )
            env = make_supersuit_vec_env(env, n_copies=n_copies, num_cpus=num_cpus, env_kwargs=env_kwargs)  # type: ignore[arg-type]
        super().__init__(
            policy,  # type: ignore[arg-type]
            env,  # type: ignore[arg-type]
            learning_rate=learning_rate,
            n_steps=n_steps,
            batch_size=batch_size,
            n_epochs=n_epochs,
            gamma=gamma,
            gae_lambda=gae_lambda,
            clip_range=clip_range,
            clip_range_vf=clip_range_vf,
            normalize_advantage=normalize_advantage,
            ent_coef=ent_coef,
            vf_coef=vf_coef,
            max_grad_norm=max_grad_norm,
            target_kl=target_kl,
            stats_window_size=stats_window_size,
            tensorboard_log=tensorboard_log,
            policy_kwargs=policy_kwargs,
            verbose=verbose,
            seed=seed,
            device=device,
            _init_setup_model=False,
        )
        self.n_copies = n_copies
        self.num_cpus = num_cpus
        self.env_kwargs = dict(env_kwargs or {})
        self.algorithm_class = f"{type(self).__module__}.{type(self).__qualname__}"
        if _init_setup_model:
            self._setup_model()

    def learn(  # type: ignore[override]
        self: SelfIPPO,
        total_timesteps: int,
        callback: MaybeCallback = None,
        log_interval: int = 1,
        tb_log_name: str = "IPPO",
        reset_num_timesteps: bool = True,
        progress_bar: bool = False,
    ) -> SelfIPPO:
        """Train.

        :param total_timesteps: agent-steps to train for, summed over every slot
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

    def predict(  # type: ignore[override]
        self,
        observation: np.ndarray | dict[str, np.ndarray],
        state: tuple[np.ndarray, ...] | None = None,
        episode_start: np.ndarray | None = None,
        deterministic: bool = False,
    ) -> tuple[np.ndarray, tuple[np.ndarray, ...] | None]:
        """Actions for agents' observations, or for team observations ``(B, n_agents, obs_dim)``.

        One agent's observation (or a batch of them) is SB3's ``predict``. A batch of team-view
        observations (what a VecEnv of :class:`~sb3_ma2dbt.TeamEnv` gives) is acted on agent by agent and
        returned as flat agent-major joint actions ``(B, n_agents · d)``, so ``evaluate_policy`` runs IPPO on
        the same team view as MAPPO and MA2DBT.

        :param observation: agent observation(s) or team observations
        :param state: unused (no recurrence)
        :param episode_start: unused
        :param deterministic: most likely actions instead of sampling
        :return: the actions and None
        """
        if isinstance(observation, np.ndarray) and observation.dtype.kind == "f" and not np.all(np.isfinite(observation)):
            raise ValueError("predict got NaN or infinite observations.")
        shape = self.observation_space.shape
        if isinstance(observation, np.ndarray) and shape is not None and observation.ndim == len(shape) + 2:
            if observation.shape[2:] == shape:
                batch, n_agents = observation.shape[:2]
                actions, _ = super().predict(observation.reshape(batch * n_agents, *shape), None, None, deterministic)
                return actions.reshape(batch, -1), None
        return super().predict(observation, state, episode_start, deterministic)

    @classmethod
    def load(  # type: ignore[override]
        cls: type[SelfIPPO],
        path: Any,
        env: GymEnv | ParallelEnv | str | None = None,
        device: th.device | str = "auto",
        custom_objects: dict[str, Any] | None = None,
        print_system_info: bool = False,
        force_reset: bool = True,
        n_copies: int | None = None,
        num_cpus: int | None = None,
        env_kwargs: dict[str, Any] | None = None,
        **kwargs: Any,
    ) -> SelfIPPO:
        """Load a zip saved by IPPO (another algorithm's zip is refused with a clear error).

        :param path: the zip (path or file-like)
        :param env: the env to attach: a ParallelEnv or id (built like the constructor does) or a VecEnv
        :param device: torch device
        :param custom_objects: objects replacing saved ones (SB3's ``load``)
        :param print_system_info: print the saving and loading systems' versions
        :param force_reset: reset the env before the next ``learn``
        :param n_copies: copies when ``env`` is a ParallelEnv or an id (None: as saved)
        :param num_cpus: SuperSuit processes when ``env`` is a ParallelEnv or an id (None: as saved)
        :param env_kwargs: keyword arguments of ``parallel_env`` when ``env`` is an id (None: as saved)
        :param kwargs: attributes to overwrite on the loaded model
        :return: the model
        """
        check_saved_algorithm(cls, path)
        if env is not None and not isinstance(env, VecEnv):
            if n_copies is None:
                n_copies = int(saved_value(path, "n_copies", 4))
            if num_cpus is None:
                num_cpus = int(saved_value(path, "num_cpus", 0))
            if env_kwargs is None and isinstance(env, str):
                env_kwargs = saved_value(path, "env_kwargs", None)
            env = make_supersuit_vec_env(env, n_copies=n_copies, num_cpus=num_cpus, env_kwargs=env_kwargs)  # type: ignore[arg-type]
        return super().load(  # type: ignore[return-value]
            path,
            env=env,  # type: ignore[arg-type]
            device=device,
            custom_objects=custom_objects,
            print_system_info=print_system_info,
            force_reset=force_reset,
            **kwargs,
        )
