"""This package's algorithms in rl_zoo3's three dicts (``ALGOS``, the samplers, the converters), the folder of
their configs, and the checks of ``--algo`` and ``--env``."""

from __future__ import annotations

from pathlib import Path

import gymnasium as gym
from rl_zoo3 import exp_manager as zoo_exp_manager
from rl_zoo3 import hyperparams_opt
from rl_zoo3 import utils as zoo_utils
from rl_zoo3.callbacks import TrialEvalCallback
from stable_baselines3.common.base_class import BaseAlgorithm

import envs
from sb3_ma2dbt import registry
from sb3_ma2dbt.common.callbacks import TeamEvalCallback
from sb3_ma2dbt.common.config_checks import CONFIG_DIR
from sb3_ma2dbt.zoo.errors import ZooInputError
from sb3_ma2dbt.zoo.errors import did_you_mean as _did_you_mean
from sb3_ma2dbt.zoo.hyperparams_opt import CONVERTERS, SAMPLERS

__all__ = [
    "ALGORITHMS",
    "CONFIG_DIR",
    "UNAVAILABLE",
    "TeamTrialEvalCallback",
    "algorithm_for_class",
    "check_algorithm",
    "check_env_id",
    "config_path",
    "register",
]

#: RL Zoo name → ``"module:Class"`` of every algorithm of this package (from :mod:`sb3_ma2dbt.registry`).
ALGORITHMS: dict[str, str] = {name: entry.target for name, entry in registry.ALGORITHMS.items()}

#: Algorithms of :data:`ALGORITHMS` that failed to import, with the reason (filled by :func:`register`).
UNAVAILABLE: dict[str, str] = {}


def _import_algorithm(name: str) -> type[BaseAlgorithm]:
    """Import the class of one entry of :data:`ALGORITHMS`.

    :param name: the RL Zoo name (``"ma2dbt"``, ...)
    :return: the algorithm class
    """
    return registry.resolve(ALGORITHMS[name])


def register() -> dict[str, type[BaseAlgorithm]]:
    """Add every importable algorithm of :data:`ALGORITHMS` to rl_zoo3 (``ALGOS``, samplers, converters).

    An algorithm whose module fails to import is left out and recorded in :data:`UNAVAILABLE`; the others
    are registered all the same. Calling this again is harmless.

    :return: name → class of the registered algorithms of this package
    """
    registered: dict[str, type[BaseAlgorithm]] = {}
    for name in ALGORITHMS:
        try:
            cls = _import_algorithm(name)
        except (ImportError, AttributeError) as error:
            UNAVAILABLE[name] = f"{type(error).__name__}: {error}"
            continue
        UNAVAILABLE.pop(name, None)
        registered[name] = cls
        zoo_utils.ALGOS[name] = cls
        hyperparams_opt.HYPERPARAMS_SAMPLER[name] = SAMPLERS[name]
        hyperparams_opt.HYPERPARAMS_CONVERTER[name] = CONVERTERS[name]
    # --eval-freq and the -optimize trials evaluate with the env's action masks (sb3_ma2dbt.common.callbacks);
    # for a model or an env without masks they evaluate exactly as rl_zoo3's own callbacks.
    zoo_exp_manager.EvalCallback = TeamEvalCallback
    zoo_exp_manager.TrialEvalCallback = TeamTrialEvalCallback
    return registered


class TeamTrialEvalCallback(TrialEvalCallback, TeamEvalCallback):
    """rl_zoo3's ``TrialEvalCallback`` (reports to Optuna, prunes) evaluating with action masks (``TeamEvalCallback``)."""


def algorithm_for_class(class_path: str | None) -> str | None:
    """The registered name of the algorithm whose ``"module.ClassName"`` is ``class_path``.

    :param class_path: what a zip of this package records as ``algorithm_class``
    :return: the RL Zoo name, or None when no registered algorithm has that class
    """
    for name, cls in zoo_utils.ALGOS.items():
        if class_path == f"{cls.__module__}.{cls.__qualname__}":
            return name
    return None


def config_path(algo: str) -> Path:
    """The default config file of one of our algorithms.

    :param algo: the RL Zoo name
    :return: ``zoo_configs/<algo>.yml``
    """
    return CONFIG_DIR / f"{algo}.yml"


def check_algorithm(algo: str) -> None:
    """Raise :class:`ZooInputError` unless ``algo`` is registered in rl_zoo3.

    :param algo: the ``--algo`` value
    """
    if algo in zoo_utils.ALGOS:
        return
    if algo in UNAVAILABLE:
        raise ZooInputError(f"algorithm {algo!r} is not available here: its module failed to import ({UNAVAILABLE[algo]})")
    ours = [name for name in ALGORITHMS if name in zoo_utils.ALGOS]
    others = [name for name in zoo_utils.ALGOS if name not in ALGORITHMS]
    raise ZooInputError(
        f"unknown algorithm {algo!r}{_did_you_mean(algo, list(zoo_utils.ALGOS))}; this package's: {', '.join(ours)}; "
        f"rl_zoo3's: {', '.join(others)}"
    )


def check_env_id(env_id: str) -> None:
    """Raise :class:`ZooInputError` unless ``env_id`` is a registered gymnasium id.

    :param env_id: the ``--env`` value
    """
    if env_id not in gym.registry:
        raise ZooInputError(
            f"unknown env {env_id!r}{_did_you_mean(env_id, list(gym.registry))}; this package's envs: "
            f"{', '.join(envs.ENV_MODULES)}"
        )
