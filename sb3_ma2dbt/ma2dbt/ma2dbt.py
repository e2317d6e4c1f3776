"""MA2DBT: Multi-Agent Multi-Action DeLighT Baseline Transformer, on SB3's on-policy machinery."""

from __future__ import annotations

from typing import Any, ClassVar, TypeVar

import gymnasium as gym
import numpy as np
import torch as th
import torch.nn.functional as F
from stable_baselines3.common.buffers import RolloutBuffer
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.on_policy_algorithm import OnPolicyAlgorithm
from stable_baselines3.common.policies import BasePolicy
from stable_baselines3.common.type_aliases import GymEnv, MaybeCallback, Schedule
from stable_baselines3.common.utils import FloatSchedule, explained_variance, obs_as_tensor, polyak_update
from stable_baselines3.common.vec_env import VecEnv, VecEnvWrapper, VecMonitor

from sb3_ma2dbt.ma2dbt.baselines import CriticOutputs, expected_bootstrap, get_baseline, td_lambda_targets
from sb3_ma2dbt.common.buffers import TeamRolloutBuffer
from sb3_ma2dbt.ma2dbt.critic import TokenQCritic
from sb3_ma2dbt.common.devices import check_device
from sb3_ma2dbt.common.team_policies import team_spaces
from sb3_ma2dbt.ma2dbt.policies import TeamTransformerPolicy
from sb3_ma2dbt.common.team_algorithm import TeamAlgorithm
from sb3_ma2dbt.common.value_norm import ValueNorm
from sb3_ma2dbt.common.optim import make_optimizer
from sb3_ma2dbt.ma2dbt.policies import MlpPolicy

__all__ = ["DEFAULT_TOTAL_TIMESTEPS", "MA2DBT"]

SelfMA2DBT = TypeVar("SelfMA2DBT", bound="MA2DBT")

#: The budget of ``learn()`` called without one.
DEFAULT_TOTAL_TIMESTEPS = 100_000

_VALUE_LOSSES = ("huber", "mse")
#: What the Q critic's TD(λ) targets bootstrap from (``critic_bootstrap``).
CRITIC_BOOTSTRAPS = ("taken", "expected")
#: ``normalize_advantage`` value -> how the advantages are scaled (see the class docstring).
_ADVANTAGE_SCALES: dict[bool | str, str] = {
    True: "minibatch",
    "minibatch": "minibatch",
    False: "none",
    "none": "none",
    "returns": "returns",
}


def approx_kl(log_ratio: th.Tensor) -> tuple[float, float]:
    """Schulman's k3 estimate of KL(π_old ‖ π), per token and for the team's joint action.

    With ``r = π(a|s) / π_old(a|s)`` for actions sampled from π_old, ``E[(r − 1) − log r]`` is the KL; the
    joint action's log-ratio is the sum of its tokens' (the decoder draws each token given the earlier ones).

    :param log_ratio: ``log π − log π_old`` of the taken tokens, shape ``(B, L)``
    :return: the estimate averaged over the ``B·L`` tokens, and over the ``B`` team-steps of the summed ratio
    """
    joint = log_ratio.sum(dim=-1)  # (B,)
    per_token = th.mean(th.expm1(log_ratio) - log_ratio)
    per_step = th.mean(th.expm1(joint) - joint)
    return float(per_token), float(per_step)


#: ``clip_over`` values: what one ratio of the clipped surrogate covers.
CLIP_OVER = ("token", "agent", "team")


def clipped_surrogate(
    log_ratio: th.Tensor, advantages: th.Tensor, clip_range: float, groups: th.Tensor | None, n_groups: int
) -> tuple[th.Tensor, th.Tensor]:
    """PPO's clipped surrogate loss with one ratio per token (eq. 14) or per group of tokens.

    Without groups, every token t of a team-step has its own ratio r_t = π(a_t | s, a_<t) / π_old(a_t | s, a_<t)
    and the loss is −mean over the B·L tokens of min(r_t Â_t, clip(r_t, 1 − ε, 1 + ε) Â_t) (eq. 14). With
    groups (``clip_over="agent"``: the tokens of one agent, its composite action; ``"team"``: all L tokens, the
    joint action), a group g's ratio is the product of its tokens' ratios, r_g = exp(Σ_{t∈g} log r_t) (the
    decoder draws each token given the earlier ones, so the product is the ratio of the group's joint
    probability), its advantage the mean of its tokens' Â_t, and the loss −(1 / (B·L)) Σ over the B·G groups of
    min(r_g Â_g, clip(r_g) Â_g): the clipping then bounds how far the group's whole choice moves, where per-token
    clipping bounds each factor only. The sum is divided by the B·L tokens, not by the B·G groups, so that
    where no ratio clips and every token of a group has the group's advantage, each token's log π gets eq. 14's
    gradient, −r Â / (B·L): the policy term keeps its weight against ``vf_coef`` and ``ent_coef`` (both
    averaged over tokens) whatever ``clip_over`` is. Averaged over the B·G groups instead, it would weigh
    L / G times more (36x for a team of 6 escort UAVs). The loss's value (logged as ``policy_gradient_loss``) is
    then G / L of eq. 14's at ratio 1: one term per group carries the gradient of its tokens' terms.

    :param log_ratio: ``log π − log π_old`` of the taken tokens, ``(B, L)``
    :param advantages: the tokens' advantages Â_t, ``(B, L)``
    :param clip_range: ε
    :param groups: ``(L,)`` group index of every token in ``[0, n_groups)``, or None (one ratio per token)
    :param n_groups: G (ignored without groups)
    :return: the loss (a scalar) and the ratios it clipped, ``(B, L)`` or ``(B, G)``
    """
    n_tokens = log_ratio.shape[1]
    if groups is not None:
        batch = log_ratio.shape[0]
        counts = th.zeros(n_groups, dtype=advantages.dtype, device=advantages.device).index_add_(
            0, groups, th.ones_like(groups, dtype=advantages.dtype)
        )
        log_ratio = log_ratio.new_zeros(batch, n_groups).index_add(1, groups, log_ratio)  # (B, G): Σ_{t∈g} log r_t
        advantages = advantages.new_zeros(batch, n_groups).index_add(1, groups, advantages) / counts  # (B, G)
    ratio = th.exp(log_ratio)
    surrogate = th.min(advantages * ratio, advantages * th.clamp(ratio, 1 - clip_range, 1 + clip_range))
    # Σ / (B·L): the mean over B·L tokens, or over B·G groups times G / L
    return -surrogate.sum() / (log_ratio.shape[0] * n_tokens), ratio


def _checked_rollout_device(rollout_device: th.device | str | None) -> str | None:
    """``rollout_device`` as a device name (None stays None), refused where it is ambiguous or absent.

    :param rollout_device: the constructor's argument
    :return: e.g. ``"cpu"`` or ``"cuda:0"``; None: decide on the policy's own device
    :raises ValueError: for ``"auto"`` or a CUDA device without CUDA
    """
    if rollout_device is None:
        return None
    if rollout_device == "auto":
        raise ValueError("rollout_device='auto' is ambiguous: pass None (decide on `device`) or a device, e.g. 'cpu'.")
    check_device(rollout_device)
    return str(th.device(rollout_device))


class MA2DBT(TeamAlgorithm, OnPolicyAlgorithm):
    """Multi-Agent Multi-Action DeLighT Baseline Transformer (MA2DBT).

    Paper: Gao et al., "A Sequential Decision Algorithm of Reinforcement Learning for Composite Action
    Space", IEEE Access, section III and Algorithm 1. Each team's
    joint composite action is one sequence of L = n·d single choices decided autoregressively by an
    encoder–decoder transformer (:class:`~sb3_ma2dbt.ma2dbt.policies.TeamTransformerPolicy`) and trained
    with PPO's clipped surrogate per token (eq. 14).

    The env must be a team view (:class:`sb3_ma2dbt.TeamEnv`, which every registered id returns):
    observation ``Box(n_agents, obs_dim)``, one ``MultiDiscrete`` action of every agent's sub-actions.
    ``MA2DBT("EscortEnv-v0")`` (an env id alone) uses the default policy.

    :param policy: the policy (``"MlpPolicy"`` or a class), or an env id when it is the only argument
    :param env: the env: a team-view ``gym.Env``, a ``VecEnv`` of them, or a registered env id
    :param learning_rate: actor learning rate (constant or schedule of the remaining progress)
    :param n_steps: steps per env in one rollout
    :param batch_size: team-steps per minibatch (every token of a team-step stays in one minibatch)
    :param n_epochs: passes over each rollout
    :param gamma: discount factor
    :param gae_lambda: GAE's λ
    :param clip_range: PPO's ε (eq. 14), constant or schedule
    :param clip_range_vf: clipping of the value update (None: none)
    :param normalize_advantage: how the per-token advantages are scaled before eq. 14: ``True`` (or
        ``"minibatch"``, SB3's and MAPPO's choice) standardises them over each minibatch, ``False`` (or ``"none"``)
        leaves them raw, ``"returns"`` divides them by the running standard deviation of the value targets
        (the returns) over every rollout so far, without centring. ``"returns"`` is for the Q baselines: their
        per-token advantages can be tens of times smaller than GAE's, and standardising them per minibatch
        multiplies the critic's noise by the same factor
        (``docs/results/escort_learning_recon_300k_counterfactual_warmup.md``); divided by the returns' scale
        they stay small where the critic sees little difference between options
    :param ent_coef: weight of the per-token entropy bonus
    :param vf_coef: weight of the value loss
    :param value_loss: ``"huber"`` (MAT's choice, with ``huber_delta``) or ``"mse"``
    :param huber_delta: δ of the Huber value loss
    :param max_grad_norm: gradient clipping norm
    :param target_kl: early-stop an update when the approximate KL exceeds 1.5 × this (None: never)
    :param kl_over: what ``target_kl`` bounds: ``"token"`` (SB3's estimator averaged over every token, the
        default) or ``"joint"`` (the KL of the team's whole composite action, i.e. the per-token log-ratios summed
        over the L tokens of a team-step before the estimator: per-token clipping (eq. 14) bounds each token's
        ratio, not their product)
    :param clip_over: what one ratio of the clipped surrogate covers (:func:`clipped_surrogate`): ``"token"``
        (eq. 14, the paper's and the default: every token its own ratio), ``"agent"`` (the product of an agent's
        tokens' ratios, its composite action, as MAT clips one ratio per agent) or ``"team"`` (the team's joint
        action); a group's advantage is the mean of its tokens'. Beyond the paper, and only with
        ``baseline="gae"``, whose advantage is the same on all of an agent's tokens (a critic baseline's
        per-token advantages would be averaged away)
    :param baseline: the per-token advantage X̂ (section III.C): ``"gae"`` (V only, the default),
        ``"q_minus_v"`` (eq. 18), ``"counterfactual"`` (eq. 19, the paper's form), ``"counterfactual_prefix"``
        (eq. 19 with Q conditioned on the earlier tokens: unbiased for an autoregressive policy) or
        ``"optimal"`` (eq. 21). The default is the one that measured best in this package's comparisons of the
        baselines at small budgets (``docs/results/baseline_choice.md`` on a toy env,
        ``docs/results/baseline_choice_escort.md`` on the escort mission, both written by
        ``python -m sb3_ma2dbt.benchmarks.baseline_choice``), far below the paper's budgets; the paper compares
        the baselines in its section IV.B.2 ("The influence of different baselines": Fig. 7 on the escort
        mission, where ``counterfactual`` did best and is the paper's choice, which ``zoo_configs/ma2dbt.yml``
        keeps to reproduce it; Fig. 8 on the toy envs).
    :param critic_learning_rate: learning rate of the Q critic's own Adam (the paper: 1e-4)
    :param critic_lambda: λ of the critic's TD(λ) targets (pymarl's COMA: 0.8)
    :param critic_tau: Polyak coefficient of the target critic, applied after **every critic optimizer
        step** (θ' ← τ θ + (1 − τ) θ'; 1.0 copies)
    :param critic_warmup: team-steps (of ``num_timesteps``, so a ``learn`` with ``reset_num_timesteps=True``
        warms up again) during which an update trains the Q critic and the value head only: the policy-gradient
        and entropy terms are off, so the actor stays near its initial policy while Q learns (0: none, the
        paper's schedule; only with a Q baseline)
    :param critic_epochs: passes of the Q critic over each rollout (one critic step per minibatch of
        ``batch_size``; None: one step beside every actor step, i.e. ``n_epochs`` passes, the paper's schedule).
        Passes beyond the actor's (more than ``n_epochs``, or those left after a ``target_kl`` stop) run after the
        actor's epochs, on the rollout's fixed TD(λ) targets; fewer stop the critic's steps after that many epochs
        (beyond the paper; only with a Q baseline)
    :param critic_value_norm: the Q critic predicts standardised values: its TD(λ) targets are standardised by
        running moments of every target so far (MAPPO's value normalisation applied to Q,
        :class:`~sb3_ma2dbt.common.value_norm.ValueNorm`, saved with the model as ``q_norm``), and its outputs are
        mapped back to return units wherever Q is used (the advantages, the bootstrap of the targets). On envs with
        large returns the raw targets make the critic's MSE and its clipped gradients large (beyond the paper;
        only with a Q baseline)
    :param critic_bootstrap: what the critic's TD(λ) targets bootstrap from: ``"taken"`` (COMA's form) the target
        network's Q̂(s', a') of the next *taken* joint action; ``"expected"`` (eq. 22's expected form) the next state's
        Q̂ averaged over π instead, token by token, Σ_i π_t(i) Q̂_t(s', a'₋ₜ, i) — for the ``"all"`` context the mean
        over the team-step's tokens of these expectations, for the ``"prefix"`` context (``counterfactual_prefix``)
        the first token's, which is V̂(s') itself. With ``critic_lambda=0`` the target is eq. 22's
        r + γ Σ_i ω_i Q̂_i with ω = π; the critic still regresses the taken joint action's Q (only with a Q baseline)
    :param critic_kwargs: ``d_model`` and ``n_layers`` of the critic, and ``agent_obs`` (True: each token also sees
        its own agent's observation, the agent's input of the paper's Fig. 3; default False: the state and the
        other tokens' actions only)
    :param stats_window_size: episodes averaged in the rollout logs
    :param tensorboard_log: tensorboard log folder (None: none)
    :param policy_kwargs: keyword arguments of the policy (``d_model``, ``n_blocks``, ``block``,
        ``decision_order``, ``split_actions``, ...)
    :param verbose: 0 none, 1 training information, 2 debug
    :param seed: seed of the pseudo-random generators
    :param device: torch device
    :param rollout_device: where the rollout decides (beyond the paper's code, a speed option): None, on the policy's
        own ``device``; a device such as ``"cpu"``, with a copy of the policy there whose weights are refreshed from
        the trained policy at the start of every rollout. With ``device="cuda"``, ``rollout_device="cpu"`` keeps the
        compiled CPU decision path (:mod:`~sb3_ma2dbt.common.fast_decode`: one team-step of a few teams is many small
        kernels on a GPU) while the update runs on the GPU. The maths is the same (the same weights decide); on the
        same device as ``device`` the copy changes nothing, not even the random numbers
    :param _init_setup_model: build the networks at construction
    """

    policy_aliases: ClassVar[dict[str, type[BasePolicy]]] = {"MlpPolicy": MlpPolicy}
    policy: TeamTransformerPolicy
    rollout_buffer: TeamRolloutBuffer

    def __init__(
        self,
        policy: str | type[TeamTransformerPolicy] = "MlpPolicy",
        env: GymEnv | str | None = None,
        learning_rate: float | Schedule = 5e-4,
        n_steps: int = 256,
        batch_size: int = 256,
        n_epochs: int = 10,
        gamma: float = 0.99,
        gae_lambda: float = 0.95,
        clip_range: float | Schedule = 0.2,
        clip_range_vf: float | Schedule | None = None,
        normalize_advantage: bool | str = True,
        ent_coef: float = 0.01,
        vf_coef: float = 1.0,
        value_loss: str = "huber",
        huber_delta: float = 10.0,
        max_grad_norm: float = 10.0,
        target_kl: float | None = None,
        kl_over: str = "token",
        clip_over: str = "token",
        baseline: str = "gae",
        critic_learning_rate: float = 1e-4,
        critic_lambda: float = 0.8,
        critic_tau: float = 0.01,
        critic_warmup: int = 0,
        critic_epochs: int | None = None,
        critic_value_norm: bool = False,
        critic_bootstrap: str = "taken",
        critic_kwargs: dict[str, Any] | None = None,
        stats_window_size: int = 100,
        tensorboard_log: str | None = None,
        policy_kwargs: dict[str, Any] | None = None,
        verbose: int = 0,
        seed: int | None = None,
        device: th.device | str = "auto",
        rollout_device: th.device | str | None = None,
        _init_setup_model: bool = True,
    ) -> None:
        check_device(device)
        rollout_device = _checked_rollout_device(rollout_device)
        if env is None and isinstance(policy, str) and policy not in self.policy_aliases:
            if policy not in gym.registry:
                raise ValueError(
                    f"{policy!r} is neither a policy ({list(self.policy_aliases)}) nor a registered env id. "
                    "Did you `import envs` (done by `import sb3_ma2dbt`) or misspell the id?"
                )
            policy, env = "MlpPolicy", policy
        if isinstance(env, str) and env == "EscortEnv-v0":
            # The batched escort VecEnv: the same trajectories as gym.make's team view, several times faster.
            from envs.escort import EscortVecEnv

            env = VecMonitor(EscortVecEnv(1))
        if env is None and _init_setup_model:
            name = type(self).__name__
            raise ValueError(f"{name} needs an env: {name}('EscortEnv-v0') or {name}('MlpPolicy', env).")
        if value_loss not in _VALUE_LOSSES:
            raise ValueError(f"Unknown value_loss {value_loss!r}; choose one of {_VALUE_LOSSES}.")
        get_baseline(baseline)  # a ValueError naming the registered baselines for an unknown one
        if not 0.0 < critic_tau <= 1.0:
            raise ValueError(f"critic_tau must be in (0, 1], got {critic_tau}.")
        if critic_warmup < 0:
            raise ValueError(f"critic_warmup must be ≥ 0 team-steps, got {critic_warmup}.")
        if critic_warmup > 0 and baseline == "gae":
            raise ValueError("critic_warmup warms up the Q critic, which baseline='gae' does not have; use a Q baseline.")
        if not isinstance(normalize_advantage, (bool, str)) or normalize_advantage not in _ADVANTAGE_SCALES:
            raise ValueError(
                f"normalize_advantage must be True, False, 'minibatch', 'none' or 'returns', got {normalize_advantage!r}."
            )
        if critic_epochs is not None and (critic_epochs < 1 or baseline == "gae"):
            raise ValueError(f"critic_epochs must be ≥ 1 and needs a Q baseline (baseline={baseline!r}), got {critic_epochs}.")
        if critic_bootstrap not in CRITIC_BOOTSTRAPS:
            raise ValueError(f"critic_bootstrap must be one of {list(CRITIC_BOOTSTRAPS)}, got {critic_bootstrap!r}.")
        if critic_bootstrap != "taken" and baseline == "gae":
            raise ValueError(
                f"critic_bootstrap={critic_bootstrap!r} shapes the Q critic's targets, which baseline='gae' does not have."
            )
        if critic_value_norm and baseline == "gae":
            raise ValueError("critic_value_norm normalises the Q critic's targets, which baseline='gae' does not have.")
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
            # A clear error naming the problem (not SB3's generic space assertion).
            team_spaces(self.observation_space, self.action_space, algorithm=type(self).__name__)
        self.batch_size = batch_size
        self.n_epochs = n_epochs
        self.clip_range = clip_range
        self.clip_range_vf = clip_range_vf
        self.normalize_advantage = normalize_advantage
        self.value_loss = value_loss
        self.huber_delta = huber_delta
        if kl_over not in ("token", "joint"):
            raise ValueError(f"kl_over must be 'token' or 'joint', got {kl_over!r}")
        if clip_over not in CLIP_OVER:
            raise ValueError(f"clip_over must be one of {list(CLIP_OVER)}, got {clip_over!r}")
        if clip_over != "token" and baseline != "gae":
            raise ValueError(
                f"clip_over={clip_over!r} averages the advantages of a group's tokens, which would average away the "
                f"per-token advantages of baseline={baseline!r}; use clip_over='token' with a critic baseline."
            )
        self.clip_over = clip_over
        self.target_kl = target_kl
        self.kl_over = kl_over
        self.baseline = baseline
        self.critic_learning_rate = critic_learning_rate
        self.critic_lambda = critic_lambda
        self.critic_tau = critic_tau
        self.critic_warmup = critic_warmup
        self.critic_epochs = critic_epochs
        self.critic_value_norm = critic_value_norm
        self.critic_bootstrap = critic_bootstrap
        self.critic_kwargs = dict(critic_kwargs or {})
        self.rollout_device = rollout_device
        self._rollout_policy: TeamTransformerPolicy | None = None
        self.state_dim: int | None = None
        self.state_source: str | None = None
        self.algorithm_class = f"{type(self).__module__}.{type(self).__qualname__}"
        if _init_setup_model:
            self._setup_model()

    def _setup_model(self) -> None:
        self._setup_lr_schedule()
        self.set_random_seed(self.seed)
        if self.policy_kwargs.get("state_value"):
            if self.uses_critic:
                raise ValueError(
                    f"policy_kwargs state_value=True replaces the encoder's values, which baseline={self.baseline!r} "
                    "also uses with its Q critic; state_value is for baseline='gae'."
                )
            if self.state_dim is None:  # a new model (a loaded one keeps its saved state_dim / state_source)
                self.state_source, self.state_dim = self._find_state(self.env)
            self.policy_kwargs = {**self.policy_kwargs, "state_dim": self.state_dim}  # a copy: the caller's stays
        self.policy = self.policy_class(  # type: ignore[assignment]
            self.observation_space, self.action_space, self.lr_schedule, **self.policy_kwargs
        )
        self.policy = self.policy.to(self.device)
        self._setup_critic()
        self._ask_env_for_state()  # EscortVecEnv builds info["state"] only when asked
        # normalize_advantage="returns": running moments of the value targets (saved with the model).
        self.return_stats = ValueNorm().to(self.device) if self._advantage_scale == "returns" else None
        self.rollout_buffer = TeamRolloutBuffer(
            self.n_steps,
            self.observation_space,  # type: ignore[arg-type]
            self.action_space,  # type: ignore[arg-type]
            token_agent=self.policy.tok_agent.cpu().numpy(),
            mask_size=self.policy.n_agents * int(self.policy.nvec_agent.sum()),
            state_dim=self.state_dim or 0,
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

    @property
    def _advantage_scale(self) -> str:
        """``normalize_advantage`` as one of ``"minibatch"``, ``"none"``, ``"returns"``."""
        return _ADVANTAGE_SCALES[self.normalize_advantage]

    @property
    def uses_critic(self) -> bool:
        """Whether the baseline needs the Q critic."""
        return get_baseline(self.baseline).needs_critic

    @property
    def _uses_states(self) -> bool:
        """Whether the rollouts keep the states: for the Q critic, or for the values of ``state_value``."""
        return self.uses_critic or self._state_value

    @property
    def _state_value(self) -> bool:
        return bool(getattr(getattr(self, "policy", None), "state_value", False))

    def _wants_env_state(self) -> bool:
        """The Q critic (or ``state_value``) reads the env's state (``info["state"]``) unless it fell back to the
        joint observation."""
        return self._uses_states and self.state_source != "obs"

    def _values(self, policy: TeamTransformerPolicy, obs: th.Tensor, states: np.ndarray | None) -> th.Tensor:
        """Per-agent values ``(B, n)`` in return units: the encoder's, or with ``state_value`` the state network's."""
        if not policy.state_value:
            return policy.predict_values(obs)  # type: ignore[arg-type]
        assert states is not None
        return policy.denormalize_values(policy.state_values(th.as_tensor(states, device=obs.device), obs))

    def _setup_critic(self) -> None:
        """Build the Q critic, its target and its optimizer (critic baselines only).

        The critic's input is the env's ``state()`` when every env exposes a ``state_space``; otherwise it
        falls back to the flat joint observation (``state_source == "obs"``, said once at ``verbose ≥ 1``).
        """
        self.critic: TokenQCritic | None = None
        self.q_norm: ValueNorm | None = None
        self.critic_target: TokenQCritic | None = None
        self.critic_optimizer: th.optim.Optimizer | None = None
        if not self.uses_critic:
            return
        if self.state_dim is None:  # a new model (a loaded one keeps its saved state_dim / state_source)
            self.state_source, self.state_dim = self._find_state(self.env)
            if self.state_source == "obs" and self.verbose >= 1:
                print(f"MA2DBT: the env gives no state(); the {self.baseline} critic sees the joint observation.")
        context = get_baseline(self.baseline).context
        policy = self.policy

        kwargs = dict(self.critic_kwargs)
        if kwargs.pop("agent_obs", False):  # each token also sees its agent's observation (Fig. 3)
            kwargs.update(obs_dim=int(self.observation_space.shape[-1]), tok_agent=policy.tok_agent)  # type: ignore[index]

        def make() -> TokenQCritic:
            return TokenQCritic(
                int(self.state_dim),  # type: ignore[arg-type]
                policy.tok_col_index,
                policy.tok_col_valid,
                policy.n_options,
                context=context,
                **kwargs,
            ).to(self.device)

        self.critic = make()
        self.critic_target = make()
        self.critic_target.load_state_dict(self.critic.state_dict())
        self.critic_target.requires_grad_(False)
        self.critic_optimizer = make_optimizer(th.optim.Adam, self.critic.parameters(), self.critic_learning_rate)
        self.q_norm = ValueNorm().to(self.device) if self.critic_value_norm else None

    def _find_state(self, env: VecEnv | None) -> tuple[str, int]:
        """Where the critic's state comes from: ``("state", dim)`` or the fallback ``("obs", n · obs_dim)``."""
        joint_obs = ("obs", int(np.prod(self.observation_space.shape)))  # type: ignore[union-attr]
        if env is None:
            return joint_obs
        try:
            state_spaces = env.get_attr("state_space")
        except AttributeError:
            return joint_obs
        if all(space is not None and len(space.shape) == 1 for space in state_spaces):
            dims = {int(space.shape[0]) for space in state_spaces}
            if len(dims) == 1:
                return "state", dims.pop()
        return joint_obs

    def _states_from_infos(self, obs: np.ndarray, infos: list[dict[str, Any]] | None) -> np.ndarray:
        """The critic's input for the current observations: the envs' ``info["state"]`` or the flat observation."""
        if self.state_source == "obs" or infos is None:
            return np.asarray(obs, dtype=np.float32).reshape(len(obs), -1)
        states = []
        for idx, info in enumerate(infos):
            if "state" not in info:
                raise ValueError(
                    f"Env {idx} gave no info['state'] although its state_space is set; the {self.baseline} critic needs it."
                )
            states.append(np.asarray(info["state"], dtype=np.float32).reshape(-1))
        return np.stack(states)

    @staticmethod
    def _reset_infos(env: VecEnv) -> list[dict[str, Any]] | None:
        """The infos of the envs' latest resets, from the innermost VecEnv (wrappers such as VecNormalize keep
        a ``reset_infos`` of their own that is never filled)."""
        while isinstance(env, VecEnvWrapper):
            env = env.venv
        return getattr(env, "reset_infos", None)

    def _current_infos(self, env: VecEnv, infos: list[dict[str, Any]], dones: np.ndarray) -> list[dict[str, Any]]:
        """The infos of the current observations: after an automatic reset they are the reset's infos."""
        reset_infos = self._reset_infos(env)
        return [
            reset_infos[i] if done and reset_infos is not None else info for i, (info, done) in enumerate(zip(infos, dones))
        ]

    def _setup_learn(self, *args: Any, **kwargs: Any) -> Any:
        before = self._last_obs
        result = super()._setup_learn(*args, **kwargs)
        if self._uses_states and (self._last_obs is not before or getattr(self, "_last_states", None) is None):
            reset_infos = self._reset_infos(self.env)  # type: ignore[arg-type]
            self._last_states = self._states_from_infos(self._last_obs, reset_infos)  # type: ignore[arg-type]
        return result

    # ------------------------------------------------------------------ rollout
    def _action_masks(self, env: VecEnv) -> np.ndarray | None:
        """The envs' current action masks, or None when no env supplies any."""
        if not self._masks_supported:
            return None
        return np.stack(env.env_method("action_masks")).reshape(env.num_envs, -1)

    def collect_rollouts(
        self,
        env: VecEnv,
        callback: BaseCallback,
        rollout_buffer: RolloutBuffer,
        n_rollout_steps: int,
    ) -> bool:
        """Fill the rollout buffer with team-steps of the current policy (autoregressive, cached decoding).

        :param env: the training VecEnv
        :param callback: called at every step
        :param rollout_buffer: the :class:`TeamRolloutBuffer` to fill
        :param n_rollout_steps: steps per env
        :return: False when a callback stopped training
        """
        assert self._last_obs is not None, "No previous observation was provided"
        assert isinstance(rollout_buffer, TeamRolloutBuffer)
        if not hasattr(self, "_masks_supported"):
            self._masks_supported = env.has_attr("action_masks") and any(env.get_attr("provides_action_masks"))
        self.policy.set_training_mode(False)
        actor = self._acting_policy()
        n_steps = 0
        rollout_buffer.reset()
        callback.on_rollout_start()
        action_masks = self._action_masks(env)
        dones = np.zeros(env.num_envs, dtype=bool)
        while n_steps < n_rollout_steps:
            with th.no_grad():
                obs_tensor = obs_as_tensor(self._last_obs, actor.device)  # type: ignore[arg-type]
                masks_tensor = None if action_masks is None else th.as_tensor(action_masks, device=actor.device)
                actions, values, log_probs = actor(obs_tensor, action_masks=masks_tensor)
                if actor.state_value:  # the values come from the states, not from the encoder
                    values = self._values(actor, obs_tensor, self._last_states)
            actions_np = actions.cpu().numpy()
            new_obs, rewards, dones, infos = env.step(actions_np)
            self.num_timesteps += env.num_envs
            callback.update_locals(locals())
            if not callback.on_step():
                return False
            self._update_info_buffer(infos, dones)
            n_steps += 1

            # Every agent's value target starts from the team reward; a time-limit end bootstraps each
            # agent's own value of the final observation (SB3 issue #633).
            agent_rewards = np.repeat(np.asarray(rewards, dtype=np.float32)[:, None], self.policy.n_agents, axis=1)
            for idx, done in enumerate(dones):
                if (
                    done
                    and infos[idx].get("terminal_observation") is not None
                    and infos[idx].get("TimeLimit.truncated", False)
                ):
                    terminal_obs = actor.obs_to_tensor(infos[idx]["terminal_observation"])[0]
                    terminal_state = None
                    if actor.state_value:  # the step's info is the terminal observation's (the reset's comes later)
                        terminal_state = self._states_from_infos(np.asarray(terminal_obs.cpu())[None], [infos[idx]])
                    with th.no_grad():
                        terminal_value = self._values(actor, terminal_obs, terminal_state)[0]  # type: ignore[arg-type]
                    agent_rewards[idx] += self.gamma * terminal_value.cpu().numpy()
            rollout_buffer.add(
                self._last_obs,  # type: ignore[arg-type]
                actions_np,
                agent_rewards,
                self._last_episode_starts,  # type: ignore[arg-type]
                values,
                log_probs,
                action_masks=action_masks,
                states=self._last_states if self._uses_states else None,
            )
            if self._uses_states:
                self._last_states = self._states_from_infos(new_obs, self._current_infos(env, infos, dones))
            self._last_obs = new_obs  # type: ignore[assignment]
            self._last_episode_starts = dones
            action_masks = self._action_masks(env)

        with th.no_grad():
            values = self._values(actor, obs_as_tensor(new_obs, actor.device), getattr(self, "_last_states", None))  # type: ignore[arg-type]
        rollout_buffer.compute_returns_and_advantage(last_values=values, dones=dones)
        if self.uses_critic:
            last_obs = obs_as_tensor(new_obs, self.device)  # type: ignore[arg-type]
            masks_tensor = None if action_masks is None else th.as_tensor(action_masks, device=self.device)
            with th.no_grad():
                next_actions = self.policy(last_obs, action_masks=masks_tensor)[0]  # a ~ π at the bootstrap state
            self._critic_advantages_and_targets(rollout_buffer, next_actions, dones, last_obs, masks_tensor)
        callback.update_locals(locals())
        callback.on_rollout_end()
        return True

    def _acting_policy(self) -> TeamTransformerPolicy:
        """The policy that decides in a rollout: the trained one, or its copy on ``rollout_device``, refreshed now.

        :return: a policy in evaluation mode with the trained policy's current weights
        """
        if self.rollout_device is None:
            return self.policy
        if self._rollout_policy is None:
            check_device(self.rollout_device)  # a loaded zip's rollout_device may name a GPU this machine lacks
            with th.random.fork_rng(devices=[]):  # building it initialises weights: leave the seeded stream as it was
                copy = self.policy_class(  # type: ignore[call-arg]
                    self.observation_space, self.action_space, self.lr_schedule, **self.policy_kwargs
                )
            self._rollout_policy = copy.to(self.rollout_device)  # type: ignore[assignment]
        assert self._rollout_policy is not None
        self._rollout_policy.load_state_dict(self.policy.state_dict())
        self._rollout_policy.set_training_mode(False)
        return self._rollout_policy

    @th.no_grad()
    def _critic_advantages_and_targets(
        self,
        buffer: TeamRolloutBuffer,
        next_actions: th.Tensor,
        last_dones: np.ndarray,
        last_obs: th.Tensor | None = None,
        last_masks: th.Tensor | None = None,
    ) -> None:
        """Per-token advantages of the critic baselines and the critic's TD(λ) targets for one rollout.

        π is the masked policy of the rollout itself (a teacher-forced pass with the rollout's weights), so
        the baseline averages over exactly the distribution whose log-probabilities the update differentiates.

        :param buffer: the filled rollout buffer (arrays still ``(T, E, ...)``)
        :param next_actions: ``(E, n · d)`` actions sampled at the observation after the last step
        :param last_dones: ``(E,)`` whether the last step ended an episode
        :param last_obs: ``(E, n, obs_dim)`` the observation after the last step (``critic_bootstrap="expected"``
            needs π there)
        :param last_masks: its action masks (None: none)
        """
        assert self.critic is not None and self.critic_target is not None
        steps, n_envs = buffer.buffer_size, buffer.n_envs

        def flat(array: np.ndarray) -> th.Tensor:
            return th.as_tensor(array.reshape(steps * n_envs, *array.shape[2:]), device=self.device)

        states, obs = flat(buffer.states), flat(buffer.observations)
        values, tokens, probs = self.policy.token_probs(obs, flat(buffer.actions), flat(buffer.action_masks))
        q = self._q_units(self.critic(states, tokens, obs))  # (T·E, L, m_max)

        # TD(λ) targets from the target network, bootstrapping from the next taken joint action (COMA) or from
        # eq. 22's expectation over π of the next step's Q̂.
        next_tokens = self.policy.actions_to_tokens(next_actions)
        last_states = th.as_tensor(self._last_states, device=self.device)
        if self.critic_bootstrap == "expected":
            assert last_obs is not None, "critic_bootstrap='expected' needs the observation after the rollout"
            _, _, last_probs = self.policy.token_probs(last_obs, next_actions, last_masks)
            context, target = self.critic_target.context, self.critic_target
            last_q = self._q_units(expected_bootstrap(target(last_states, next_tokens, last_obs), last_probs, context))
            q_target = self._q_units(expected_bootstrap(target(states, tokens, obs), probs, context))
        else:
            last_q = self._q_units(self.critic_target.joint_q(last_states, next_tokens, last_obs))  # (E,)
            q_target = self._q_units(self.critic_target.joint_q(states, tokens, obs))
        q_target = q_target.reshape(steps, n_envs)
        next_q = th.cat([q_target[1:], last_q.unsqueeze(0)], dim=0)  # (T, E): the bootstrap of s_{t+1}
        dones = np.concatenate([buffer.episode_starts[1:], np.asarray(last_dones, dtype=np.float32)[None]], axis=0)
        rewards = th.as_tensor(buffer.rewards.mean(-1), device=self.device)  # team reward (+ time-limit bootstrap)
        targets = td_lambda_targets(rewards, next_q, th.as_tensor(dones, device=self.device), self.gamma, self.critic_lambda)
        buffer.critic_targets = targets.cpu().numpy().astype(np.float32)

        q_joint = self._q_units(self.critic.joint_q(states, tokens, obs))  # (T·E,)
        outputs = CriticOutputs(
            q=q, q_joint=q_joint, probs=probs, tokens=tokens, values=values, token_agent=self.policy.tok_agent
        )
        advantages = get_baseline(self.baseline).advantage(outputs)  # type: ignore[misc]  # a critic baseline has one
        buffer.token_advantages = advantages.reshape(steps, n_envs, -1).cpu().numpy().astype(np.float32)
        self._q_explained_variance = explained_variance(q_joint.cpu().numpy(), targets.reshape(-1).cpu().numpy())

    def _q_units(self, q: th.Tensor) -> th.Tensor:
        """The critic's output in return units (``critic_value_norm``: de-standardised; otherwise as it is)."""
        return q if self.q_norm is None else self.q_norm.denormalize(q)

    # ------------------------------------------------------------------ update
    def _value_loss(self, returns: th.Tensor, values_pred: th.Tensor) -> th.Tensor:
        if self.value_loss == "huber":
            return F.huber_loss(values_pred, returns, delta=self.huber_delta)
        return F.mse_loss(values_pred, returns)

    def _update_statistics(self) -> float:
        """Fold this rollout's targets into the running statistics, before anything learns them (MAPPO's order).

        :return: the returns' running std (``normalize_advantage="returns"``; 1.0 otherwise)
        """
        if self.policy.use_value_norm:
            self.policy.value_norm.update(self.rollout_buffer.returns)
        if self.q_norm is not None:
            self.q_norm.update(self.rollout_buffer.critic_targets)
        if self.return_stats is None:
            return 1.0
        self.return_stats.update(self.rollout_buffer.returns)
        return float(self.return_stats.running_var.clamp_min(self.return_stats.epsilon).sqrt())

    def train(self) -> None:
        """One PPO update on the rollout: the per-token clipped surrogate of eq. 14, entropy, value loss."""
        self.policy.set_training_mode(True)
        self._update_learning_rate(self.policy.optimizer)
        clip_range = self.clip_range(self._current_progress_remaining)  # type: ignore[operator]
        clip_range_vf = None if self.clip_range_vf is None else self.clip_range_vf(self._current_progress_remaining)  # type: ignore[operator]

        entropy_losses, pg_losses, value_losses, clip_fractions, approx_kl_divs = [], [], [], [], []
        joint_kl_divs: list[float] = []
        critic_losses: list[float] = []
        advantages_all = self.rollout_buffer.token_advantages
        value_norm = self.policy.value_norm if self.policy.use_value_norm else None
        return_std = self._update_statistics()
        advantage_scale = self._advantage_scale
        continue_training = True
        loss = th.zeros(())
        # Critic warm-up: the rollouts up to critic_warmup team-steps train Q and V only (the actor's terms off).
        actor_on = self.critic is None or self.num_timesteps > self.critic_warmup
        critic_epochs = 0 if self.critic is None else (self.n_epochs if self.critic_epochs is None else self.critic_epochs)
        n_epochs_done = 0
        tok_agent = self.policy.tok_agent
        groups: tuple[th.Tensor | None, int] = {
            "token": (None, 0),
            "agent": (tok_agent, self.policy.n_agents),
            "team": (th.zeros_like(tok_agent), 1),
        }[self.clip_over]
        for epoch in range(self.n_epochs):
            approx_kl_divs, joint_kl_divs = [], []
            for data in self.rollout_buffer.get(self.batch_size):
                values, log_prob, entropy = self.policy.evaluate_actions(data.observations, data.actions, data.action_masks)
                if self.policy.state_value:  # standardised, as the value head's
                    values = self.policy.state_values(data.states, data.observations)
                advantages = data.advantages  # (B, L), detached: computed from the rollout
                if advantage_scale == "minibatch" and advantages.numel() > 1:
                    advantages = (advantages - advantages.mean()) / (advantages.std() + 1e-8)
                elif advantage_scale == "returns":
                    advantages = advantages / return_std

                # eq. 14: one ratio per token, the surrogate averaged over T·n·d tokens (or per group: clip_over)
                policy_loss, ratio = clipped_surrogate(log_prob - data.old_log_prob, advantages, clip_range, *groups)

                # With value normalisation the head predicts standardised values: targets and old values follow.
                returns = data.returns if value_norm is None else value_norm.normalize(data.returns)
                old_values = data.old_values if value_norm is None else value_norm.normalize(data.old_values)
                if clip_range_vf is None:
                    values_pred = values
                else:
                    values_pred = old_values + th.clamp(values - old_values, -clip_range_vf, clip_range_vf)
                value_loss = self._value_loss(returns, values_pred)
                entropy_loss = -th.mean(entropy)
                loss = self.vf_coef * value_loss
                if actor_on:
                    loss = loss + policy_loss + self.ent_coef * entropy_loss

                pg_losses.append(policy_loss.item())
                value_losses.append(value_loss.item())
                entropy_losses.append(entropy_loss.item())
                clip_fractions.append(th.mean((th.abs(ratio - 1) > clip_range).float()).item())
                with th.no_grad():
                    approx_kl_div, joint_kl_div = approx_kl(log_prob - data.old_log_prob)
                    approx_kl_divs.append(approx_kl_div)
                    joint_kl_divs.append(joint_kl_div)
                kl = joint_kl_div if self.kl_over == "joint" else approx_kl_div
                if self.target_kl is not None and kl > 1.5 * self.target_kl:
                    continue_training = False
                    if self.verbose >= 1:
                        print(f"Early stopping at step {epoch} due to reaching max kl ({self.kl_over}): {kl:.2f}")
                    break

                self.policy.optimizer.zero_grad()
                loss.backward()
                th.nn.utils.clip_grad_norm_(self.policy.parameters(), self.max_grad_norm)
                self.policy.optimizer.step()
                if self.critic is not None and epoch < critic_epochs:
                    critic_losses.append(self._critic_step(data))
            self._n_updates += 1
            n_epochs_done = epoch + 1
            if not continue_training:
                break
        # critic_epochs set: the critic's remaining passes (beyond n_epochs, or after a target_kl stop) on the same
        # fixed targets, the actor done. Unset, the critic stops with the actor (one step beside each actor step).
        for _ in range(n_epochs_done, self.critic_epochs or 0):  # set only with a Q baseline (checked at construction)
            for data in self.rollout_buffer.get(self.batch_size):
                critic_losses.append(self._critic_step(data))

        explained_var = explained_variance(self.rollout_buffer.values.flatten(), self.rollout_buffer.returns.flatten())
        self.logger.record("train/entropy_loss", np.mean(entropy_losses))
        self.logger.record("train/policy_gradient_loss", np.mean(pg_losses))
        self.logger.record("train/value_loss", np.mean(value_losses))
        self.logger.record("train/approx_kl", np.mean(approx_kl_divs))
        self.logger.record("train/approx_kl_joint", np.mean(joint_kl_divs))
        self.logger.record("train/n_epochs_done", epoch + 1 if continue_training else epoch)
        self.logger.record("train/clip_fraction", np.mean(clip_fractions))
        self.logger.record("train/loss", loss.item())
        self.logger.record("train/explained_variance", explained_var)
        self.logger.record("train/n_updates", self._n_updates, exclude="tensorboard")
        self.logger.record("train/clip_range", clip_range)
        if self.critic_warmup:
            self.logger.record("train/actor_on", float(actor_on))
        self.logger.record("train/advantage_mean", float(np.mean(advantages_all)))
        self.logger.record("train/advantage_std", float(np.std(advantages_all)))
        if self.return_stats is not None:
            self.logger.record("train/advantage_scale", return_std)
        if value_norm is not None:
            self.logger.record("train/value_norm_mean", float(value_norm.running_mean))
            self.logger.record("train/value_norm_std", float(value_norm.running_var.sqrt()))
        if critic_losses:
            self.logger.record("train/critic_loss", float(np.mean(critic_losses)))
            self.logger.record("train/q_explained_variance", float(self._q_explained_variance))
        if clip_range_vf is not None:
            self.logger.record("train/clip_range_vf", clip_range_vf)

    def _critic_step(self, data: Any) -> float:
        """One critic update on a minibatch: every token's Q of the taken action regresses on the TD(λ) target.

        :param data: the minibatch (:class:`~sb3_ma2dbt.common.buffers.TeamRolloutBufferSamples`)
        :return: the critic loss
        """
        assert self.critic is not None and self.critic_target is not None and self.critic_optimizer is not None
        q_taken = self.critic.taken(data.states, self.policy.actions_to_tokens(data.actions), data.observations)  # (B, L)
        targets = data.critic_targets if self.q_norm is None else self.q_norm.normalize(data.critic_targets)
        critic_loss = F.mse_loss(q_taken, targets.unsqueeze(-1).expand_as(q_taken))
        self.critic_optimizer.zero_grad()
        critic_loss.backward()
        th.nn.utils.clip_grad_norm_(self.critic.parameters(), self.max_grad_norm)
        self.critic_optimizer.step()
        polyak_update(self.critic.parameters(), self.critic_target.parameters(), self.critic_tau)
        return critic_loss.item()

    def _get_torch_save_params(self) -> tuple[list[str], list[str]]:
        state_dicts = ["policy", "policy.optimizer"]
        if self.uses_critic:
            state_dicts += ["critic", "critic_target", "critic_optimizer"]
        if self._advantage_scale == "returns":
            state_dicts.append("return_stats")
        if self.uses_critic and self.critic_value_norm:
            state_dicts.append("q_norm")
        return state_dicts, []

    def learn(  # type: ignore[override]
        self: SelfMA2DBT,
        total_timesteps: int = DEFAULT_TOTAL_TIMESTEPS,
        callback: MaybeCallback = None,
        log_interval: int = 1,
        tb_log_name: str = "MA2DBT",
        reset_num_timesteps: bool = True,
        progress_bar: bool = False,
    ) -> SelfMA2DBT:
        """Train (the default budget is :data:`DEFAULT_TOTAL_TIMESTEPS` team-steps).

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
        return [
            *super()._excluded_save_params(),
            "_masks_supported",
            "_last_states",
            "_q_explained_variance",
            "_rollout_policy",
        ]
