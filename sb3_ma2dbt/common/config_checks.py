"""The checks of an RL Zoo config entry, without the zoo extra: a key that is neither an RL Zoo key (:data:`ZOO_KEYS`)
nor an argument of the algorithm, and a ``policy_kwargs`` key that the policy does not take, are errors
(:class:`ZooInputError`) that name the key, the entry and the closest valid key; :data:`CONFIG_DIR`, the folder of
the zoo configs.

They live here, not in :mod:`sb3_ma2dbt.zoo` (which re-exports every name), because a benchmark and the main job
(``python -m sb3_ma2dbt``, a plain ``pip install .``) read their settings from ``zoo_configs/`` with the same checks
and must not need rl_zoo3.
"""

from __future__ import annotations

import difflib
import importlib.resources
import inspect
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

from stable_baselines3.common.base_class import BaseAlgorithm

__all__ = [
    "CONFIG_DIR",
    "ZOO_KEYS",
    "ZooInputError",
    "accepted_arguments",
    "check_hyperparameters",
    "check_policy_kwargs",
    "did_you_mean",
]


class ZooInputError(ValueError):
    """A bad command-line or config input, reported as one line."""


def did_you_mean(word: str, choices: Sequence[str]) -> str:
    """``" (did you mean 'x'?)"`` for the closest choice, or an empty string.

    :param word: the unknown word
    :param choices: the valid words
    :return: the hint
    """
    close = difflib.get_close_matches(word, list(choices), n=1)
    return f" (did you mean {close[0]!r}?)" if close else ""


def _config_dir() -> Path:
    """The repository's ``zoo_configs/``, installed as the package ``sb3_ma2dbt.zoo_configs`` (setup.py).

    The folder of the ``sb3_ma2dbt`` that is imported: inside it in a wheel install, beside it in a source tree or
    an editable install (so a source tree on the path never reads the configs of another, installed, checkout).
    """
    package = Path(__file__).resolve().parent.parent  # sb3_ma2dbt/ (this file is sb3_ma2dbt/common/…)
    for candidate in (package / "zoo_configs", package.parent / "zoo_configs"):
        if (candidate / "__init__.py").is_file():
            return candidate
    return Path(str(importlib.resources.files("sb3_ma2dbt.zoo_configs")))


#: The folder of ``<algo>.yml`` configs, found in a wheel install as in an editable one or a source tree.
CONFIG_DIR = _config_dir()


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
        raise ZooInputError(f"{where}: unknown key {key!r} for {cls.__name__}{did_you_mean(key, valid)}")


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
            raise ZooInputError(f"{where}: unknown policy_kwargs key {key!r} for {policy.__name__}{did_you_mean(key, valid)}")
