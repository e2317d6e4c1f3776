"""Every config entry checked before it reaches the algorithm: a key that is neither an RL Zoo key (:data:`ZOO_KEYS`)
nor an argument of the algorithm, and a ``policy_kwargs`` key that the policy does not take, are errors that name the
key, the entry and the closest valid key; ``key:value`` command-line items read as YAML (:func:`parse_kwargs`)."""

from __future__ import annotations

import inspect
from collections.abc import Callable, Sequence
from typing import Any

import yaml
from stable_baselines3.common.base_class import BaseAlgorithm

from sb3_ma2dbt.zoo.errors import ZooInputError
from sb3_ma2dbt.zoo.errors import did_you_mean as _did_you_mean

__all__ = ["ZOO_KEYS", "accepted_arguments", "check_hyperparameters", "check_policy_kwargs", "parse_kwargs"]

#: Keys of a config entry that the RL Zoo consumes itself (not passed to the algorithm).
ZOO_KEYS = frozenset(
    {
        "n_timesteps",
        "n_envs",
        "policy",
        "policy_kwargs",
        "env_kwargs",
        "normalize",
        "frame_stack",
        "env_wrapper",
        "vec_env_wrapper",
        "callback",
        "monitor_kwargs",
    }
)

#: Constructor arguments that rl_zoo3 sets from its command line; a config entry must not repeat them.
_COMMAND_LINE_ARGUMENTS = {"seed": "--seed", "verbose": "--verbose", "device": "--device", "tensorboard_log": "-tb"}

#: IPPO constructor arguments that describe an env the RL Zoo builds itself.
_IPPO_ENV_ARGUMENTS = {"n_copies": "n_envs", "num_cpus": "--vec-env subproc", "env_kwargs": "env_kwargs"}


def accepted_arguments(function: Callable[..., Any]) -> set[str] | None:
    """The keyword arguments a class (its ``__init__`` along the MRO, while they pass ``**kwargs`` on) accepts.

    :param function: a class or a function
    :return: the argument names, or None when some ``**kwargs`` leads nowhere known (anything is accepted)
    """
    targets = [c.__init__ for c in inspect.getmro(function)] if inspect.isclass(function) else [function]
    names: set[str] = set()
    for target in targets:
        if target is object.__init__:
            return None
        parameters = inspect.signature(target).parameters.values()
        names.update(p.name for p in parameters if p.kind in (p.POSITIONAL_OR_KEYWORD, p.KEYWORD_ONLY))
        if not any(p.kind is p.VAR_KEYWORD for p in parameters):
            return names - {"self"}
    return None


def check_hyperparameters(algo: str, cls: type[BaseAlgorithm], hyperparams: dict[str, Any], where: str) -> None:
    """Raise :class:`ZooInputError` for a config key that neither the RL Zoo nor the algorithm takes.

    :param algo: the RL Zoo name
    :param cls: the algorithm class
    :param hyperparams: the entry (after ``-params`` overrides)
    :param where: ``"<file> entry <env id>"`` for the message
    """
    accepted = accepted_arguments(cls)
    for key in hyperparams:
        if key in _COMMAND_LINE_ARGUMENTS:
            raise ZooInputError(
                f"{where}: key {key!r} is set by the RL Zoo's {_COMMAND_LINE_ARGUMENTS[key]} flag, not the config"
            )
        if algo == "ippo" and key in _IPPO_ENV_ARGUMENTS and key not in ZOO_KEYS:
            raise ZooInputError(f"{where}: key {key!r} is not used by the RL Zoo's IPPO env; use {_IPPO_ENV_ARGUMENTS[key]}")
        if key in ZOO_KEYS or accepted is None or key in accepted:
            continue
        valid = sorted(ZOO_KEYS | (accepted - {"env", "policy_kwargs", "_init_setup_model"}))
        raise ZooInputError(f"{where}: unknown key {key!r} for {cls.__name__}{_did_you_mean(key, valid)}")


def check_policy_kwargs(cls: type[BaseAlgorithm], hyperparams: dict[str, Any], where: str) -> None:
    """Raise :class:`ZooInputError` for a ``policy_kwargs`` key the policy class does not take.

    :param cls: the algorithm class
    :param hyperparams: the preprocessed entry (``policy_kwargs`` already a dict)
    :param where: ``"<file> entry <env id>"`` for the message
    """
    policy_kwargs = hyperparams.get("policy_kwargs")
    if policy_kwargs is None:
        return
    if not isinstance(policy_kwargs, dict):
        raise ZooInputError(f"{where}: policy_kwargs must be a dict (or a string of one), got {policy_kwargs!r}")
    policy = hyperparams.get("policy", "MlpPolicy")
    if isinstance(policy, str):
        if policy not in cls.policy_aliases:
            raise ZooInputError(
                f"{where}: unknown policy {policy!r} for {cls.__name__}; choose one of {list(cls.policy_aliases)}"
            )
        policy = cls.policy_aliases[policy]
    accepted = accepted_arguments(policy)
    if accepted is None:
        return
    valid = sorted(accepted - {"observation_space", "action_space", "lr_schedule"})
    for key in policy_kwargs:
        if key not in valid:
            raise ZooInputError(f"{where}: unknown policy_kwargs key {key!r} for {policy.__name__}{_did_you_mean(key, valid)}")


def parse_kwargs(items: Sequence[str] | None) -> dict[str, Any]:
    """``["key:value", ...]`` → dict, each value read as YAML (``max_cycles:200``, ``level:jam3``, ``x:[1, 2]``).

    :param items: the command-line items (None: none)
    :return: the keyword arguments
    """
    kwargs: dict[str, Any] = {}
    for item in items or []:
        key, sep, value = item.partition(":")
        if not sep or not key:
            raise ZooInputError(f"expected key:value, got {item!r}")
        try:
            kwargs[key] = yaml.safe_load(value)
        except yaml.YAMLError as error:
            raise ZooInputError(f"cannot read the value of {key!r} ({value!r}): {error}") from error
    return kwargs
