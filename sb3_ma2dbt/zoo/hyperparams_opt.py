"""``-optimize`` samplers and ``--trial-id`` converters of this package's algorithms (the RL Zoo's
``hyperparams_opt.py``): :data:`SAMPLERS` and :data:`CONVERTERS`, one per entry of :mod:`sb3_ma2dbt.registry`."""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import optuna
from torch import nn

from sb3_ma2dbt import registry

__all__ = [
    "CONVERTERS",
    "SAMPLERS",
    "convert_maddpg_params",
    "convert_mappo_params",
    "convert_transformer_params",
    "make_transformer_sampler",
    "sample_ma2dbt_params",
    "sample_ma2dt_params",
    "sample_maddpg_params",
    "sample_mappo_params",
    "sample_mat_params",
]

_ACTIVATIONS: dict[str, type[nn.Module]] = {"tanh": nn.Tanh, "relu": nn.ReLU}
_MLP_SIZES: dict[str, list[int]] = {"small": [64, 64], "medium": [128, 128], "large": [256, 256]}
#: Sampled names that belong in the transformer policy's ``policy_kwargs``.
_TRANSFORMER_POLICY_KEYS = ("block", "d_model", "n_blocks", "n_head", "decision_order")


def _convert_common(sampled: dict[str, Any]) -> dict[str, Any]:
    """``one_minus_*`` → γ / λ and ``*_pow`` → powers of two (the RL Zoo's conventions).

    :param sampled: a trial's parameters
    :return: a copy with the converted values
    """
    hyperparams = dict(sampled)
    for name in ("gamma", "gae_lambda"):
        if f"one_minus_{name}" in hyperparams:
            hyperparams[name] = 1.0 - hyperparams.pop(f"one_minus_{name}")
    for name in ("batch_size", "n_steps"):
        if f"{name}_pow" in hyperparams:
            hyperparams[name] = 2 ** int(hyperparams.pop(f"{name}_pow"))
    return hyperparams


def convert_transformer_params(sampled: dict[str, Any]) -> dict[str, Any]:
    """A trial of :func:`make_transformer_sampler` → hyperparameters of MA2DBT / MA2DT / MA2T / MAT.

    :param sampled: the trial's parameters
    :return: constructor arguments (the policy's in ``policy_kwargs``)
    """
    hyperparams = _convert_common(sampled)
    policy_kwargs = {key: hyperparams.pop(key) for key in _TRANSFORMER_POLICY_KEYS if key in hyperparams}
    if policy_kwargs:
        hyperparams["policy_kwargs"] = policy_kwargs
    return hyperparams


def _sample_team_ppo(trial: optuna.Trial, n_envs: int) -> dict[str, Any]:
    """The PPO part shared by the team samplers (rollout, minibatch, γ, λ, lr, ε, epochs, entropy, clipping).

    :param trial: the Optuna trial
    :param n_envs: parallel envs (a minibatch never exceeds one rollout)
    :return: raw trial parameters
    """
    n_steps_pow = trial.suggest_int("n_steps_pow", 5, 10)
    batch_size_pow = trial.suggest_int("batch_size_pow", 5, 9)
    # Keep a minibatch within one rollout (n_steps · n_envs team-steps).
    max_pow = (2**n_steps_pow * max(1, n_envs)).bit_length() - 1
    params = {
        "n_steps_pow": n_steps_pow,
        "batch_size_pow": min(batch_size_pow, max_pow),
        "one_minus_gamma": trial.suggest_float("one_minus_gamma", 5e-4, 0.05, log=True),
        "one_minus_gae_lambda": trial.suggest_float("one_minus_gae_lambda", 1e-3, 0.2, log=True),
        "learning_rate": trial.suggest_float("learning_rate", 1e-5, 3e-3, log=True),
        "clip_range": trial.suggest_categorical("clip_range", [0.05, 0.1, 0.2, 0.3]),
        "n_epochs": trial.suggest_categorical("n_epochs", [3, 5, 10, 15]),
        "ent_coef": trial.suggest_float("ent_coef", 1e-5, 0.05, log=True),
        "max_grad_norm": trial.suggest_categorical("max_grad_norm", [0.5, 1.0, 5.0, 10.0]),
    }
    trial.set_user_attr("n_steps", 2**n_steps_pow)
    trial.set_user_attr("batch_size", 2 ** params["batch_size_pow"])
    trial.set_user_attr("gamma", 1.0 - params["one_minus_gamma"])
    return params


def make_transformer_sampler(
    tune_baseline: bool, tune_block: bool, tune_order: bool
) -> Callable[[optuna.Trial, int, int, dict[str, Any]], dict[str, Any]]:
    """A ``-optimize`` sampler of the transformer algorithms' own hyperparameters.

    Always: the PPO part (rollout length, minibatch, γ, λ, actor lr, ε, epochs, entropy, gradient clipping),
    the width ``d_model`` (32/64/128), ``n_blocks`` (1–3) and ``n_head`` (1/2/4, vanilla blocks). MA2DBT also
    tunes the ``baseline`` (every form of ``BASELINES``), the ``critic_learning_rate``, the ``block`` (DeLighT
    or vanilla) and the ``decision_order`` (agent or action priority); a preset keeps what defines its row.

    :param tune_baseline: sample the advantage baseline and the critic's learning rate
    :param tune_block: sample the block type
    :param tune_order: sample the decision order (meaningless for MAT's one token per agent)
    :return: ``sampler(trial, n_actions, n_envs, additional_args) -> hyperparameters``
    """
    from sb3_ma2dbt.ma2dbt.baselines import BASELINES
    from sb3_ma2dbt.ma2dbt.policies import DECISION_ORDERS

    def sample(trial: optuna.Trial, n_actions: int, n_envs: int, additional_args: dict[str, Any]) -> dict[str, Any]:
        params = _sample_team_ppo(trial, n_envs)
        params["d_model"] = trial.suggest_categorical("d_model", [32, 64, 128])
        params["n_blocks"] = trial.suggest_int("n_blocks", 1, 3)
        params["n_head"] = trial.suggest_categorical("n_head", [1, 2, 4])
        if tune_baseline:
            params["baseline"] = trial.suggest_categorical("baseline", list(BASELINES))
            params["critic_learning_rate"] = trial.suggest_float("critic_learning_rate", 1e-5, 1e-3, log=True)
        if tune_block:
            params["block"] = trial.suggest_categorical("block", ["delight", "vanilla"])
        if tune_order:
            params["decision_order"] = trial.suggest_categorical("decision_order", list(DECISION_ORDERS))
        return convert_transformer_params(params)

    return sample


def _with_policy_kwargs(hyperparams: dict[str, Any], moved: dict[str, Any]) -> dict[str, Any]:
    """Move the sampled policy settings into ``policy_kwargs``, each converted (a size name → its layers, ...).

    :param hyperparams: the converted trial, policy settings still at the top level
    :param moved: policy setting → the function that turns its sampled value into the policy's
    :return: the same dict, with ``policy_kwargs`` when any setting was sampled
    """
    policy_kwargs = {key: convert(hyperparams.pop(key)) for key, convert in moved.items() if key in hyperparams}
    if policy_kwargs:
        hyperparams["policy_kwargs"] = policy_kwargs
    return hyperparams


def convert_mappo_params(sampled: dict[str, Any]) -> dict[str, Any]:
    """A trial of :func:`sample_mappo_params` → MAPPO's hyperparameters.

    :param sampled: the trial's parameters
    :return: constructor arguments
    """
    return _with_policy_kwargs(
        _convert_common(sampled), {"net_arch": lambda v: list(_MLP_SIZES[v]), "activation_fn": _ACTIVATIONS.__getitem__}
    )


def sample_mappo_params(trial: optuna.Trial, n_actions: int, n_envs: int, additional_args: dict[str, Any]) -> dict[str, Any]:
    """``-optimize`` sampler of MAPPO: the PPO part, the value-clip range, the MLP sizes and activation.

    :param trial: the Optuna trial
    :param n_actions: unused (continuous actions only)
    :param n_envs: parallel envs
    :param additional_args: unused
    :return: hyperparameters
    """
    params = _sample_team_ppo(trial, n_envs)
    params["clip_range_vf"] = trial.suggest_categorical("clip_range_vf", [0.1, 0.2, 0.5])
    params["net_arch"] = trial.suggest_categorical("net_arch", list(_MLP_SIZES))
    params["activation_fn"] = trial.suggest_categorical("activation_fn", list(_ACTIVATIONS))
    return convert_mappo_params(params)


def convert_maddpg_params(sampled: dict[str, Any]) -> dict[str, Any]:
    """A trial of :func:`sample_maddpg_params` → MADDPG's hyperparameters.

    :param sampled: the trial's parameters
    :return: constructor arguments
    """
    return _with_policy_kwargs(_convert_common(sampled), {"net_arch": lambda v: list(_MLP_SIZES[v]), "gumbel_tau": float})


def sample_maddpg_params(trial: optuna.Trial, n_actions: int, n_envs: int, additional_args: dict[str, Any]) -> dict[str, Any]:
    """``-optimize`` sampler of MADDPG: lr, minibatch, τ, γ, update frequency, MLP sizes, Gumbel temperature.

    :param trial: the Optuna trial
    :param n_actions: unused
    :param n_envs: unused
    :param additional_args: unused
    :return: hyperparameters
    """
    params = {
        "learning_rate": trial.suggest_float("learning_rate", 1e-4, 1e-2, log=True),
        "batch_size_pow": trial.suggest_int("batch_size_pow", 7, 10),
        "tau": trial.suggest_float("tau", 1e-3, 0.05, log=True),
        "one_minus_gamma": trial.suggest_float("one_minus_gamma", 5e-3, 0.1, log=True),
        "train_freq": trial.suggest_categorical("train_freq", [1, 10, 50, 100]),
        "max_grad_norm": trial.suggest_categorical("max_grad_norm", [0.5, 1.0, 5.0]),
        "net_arch": trial.suggest_categorical("net_arch", list(_MLP_SIZES)),
        "gumbel_tau": trial.suggest_categorical("gumbel_tau", [0.5, 1.0, 2.0]),
    }
    return convert_maddpg_params(params)


#: ``-optimize`` sampler of MA2DBT: the PPO part, the width and depth, the baseline, the block and the order.
sample_ma2dbt_params = make_transformer_sampler(tune_baseline=True, tune_block=True, tune_order=True)
#: ``-optimize`` sampler of MA2DT and MA2T (a preset keeps the baseline and the block that define its row).
sample_ma2dt_params = make_transformer_sampler(tune_baseline=False, tune_block=False, tune_order=True)
#: ``-optimize`` sampler of MAT (one token per agent: no decision order to tune).
sample_mat_params = make_transformer_sampler(tune_baseline=False, tune_block=False, tune_order=False)

#: ``-optimize`` sampler of each algorithm, as :mod:`sb3_ma2dbt.registry` names it (IPPO: the RL Zoo's PPO sampler).
SAMPLERS: dict[str, Callable[..., dict[str, Any]]] = {
    name: registry.resolve(entry.sampler) for name, entry in registry.ALGORITHMS.items()
}

#: Trial parameters → hyperparameters, for ``--trial-id`` (the inverse direction of each sampler's output).
CONVERTERS: dict[str, Callable[[dict[str, Any]], dict[str, Any]]] = {
    name: registry.resolve(entry.converter) for name, entry in registry.ALGORITHMS.items()
}
