"""The package's algorithms, in one registry read by the RL Zoo glue, the benchmarks and the tests.

An entry names the algorithm's class, its ``-optimize`` sampler and the converter of a trial's parameters
(as ``"module:attribute"`` paths, imported only when used: the samplers need the ``zoo`` extra), the
smallest settings that run it end to end in a test, and whether it trains on the team view (IPPO trains on
SuperSuit's per-agent VecEnv and counts its budget in agent-steps). Adding an algorithm is its folder, one
:class:`AlgorithmEntry` here and one ``zoo_configs/<name>.yml``.
"""

from __future__ import annotations

import importlib
from dataclasses import dataclass, field
from typing import Any

__all__ = ["ALGORITHMS", "AlgorithmEntry", "algorithm", "resolve"]


def resolve(path: str) -> Any:
    """The object named by ``"module:attribute"``.

    :param path: e.g. ``"sb3_ma2dbt.ma2dbt:MA2DBT"``
    :return: the attribute
    :raises ImportError: when the module cannot be imported
    :raises AttributeError: when it has no such attribute
    """
    module, _, name = path.partition(":")
    return getattr(importlib.import_module(module), name)


@dataclass(frozen=True)
class AlgorithmEntry:
    """One algorithm of the package.

    :param name: the RL Zoo name (``--algo``), also the ``zoo_configs/<name>.yml`` file
    :param target: ``"module:Class"`` of the algorithm
    :param sampler: ``"module:function"`` of its ``-optimize`` sampler ``(trial, n_actions, n_envs, additional_args)``
    :param converter: ``"module:function"`` turning a trial's parameters into hyperparameters (``--trial-id``)
    :param tiny: constructor arguments of a run of a few dozen steps (tests), next to ``n_envs`` envs
    :param n_envs: env copies of the tiny run
    :param team_view: trains on the team view (False: on SuperSuit's per-agent VecEnv, budget in agent-steps)
    """

    name: str
    target: str
    sampler: str
    converter: str
    tiny: dict[str, Any] = field(default_factory=dict)
    n_envs: int = 2
    team_view: bool = True

    def load(self) -> type:
        """The algorithm's class (imports its module)."""
        return resolve(self.target)

    def zoo_params(self) -> list[str]:
        """The tiny run's settings as the RL Zoo's ``-params key:value`` words (``n_envs`` included)."""
        return [f"n_envs:{self.n_envs}", *(f"{key}:{value}" for key, value in self.tiny.items())]


_ZOO = "sb3_ma2dbt.zoo.hyperparams_opt"  # our samplers and converters
_TINY_PPO = {"n_steps": 8, "batch_size": 16, "n_epochs": 1}
_TRANSFORMER = {"converter": f"{_ZOO}:convert_transformer_params", "tiny": _TINY_PPO}

#: RL Zoo name -> entry, in the order of the paper's Table 1 and its comparisons.
ALGORITHMS: dict[str, AlgorithmEntry] = {
    entry.name: entry
    for entry in (
        AlgorithmEntry("ma2dbt", "sb3_ma2dbt.ma2dbt:MA2DBT", sampler=f"{_ZOO}:sample_ma2dbt_params", **_TRANSFORMER),
        AlgorithmEntry("ma2dt", "sb3_ma2dbt.ma2dbt:MA2DT", sampler=f"{_ZOO}:sample_ma2dt_params", **_TRANSFORMER),
        AlgorithmEntry("ma2t", "sb3_ma2dbt.ma2dbt:MA2T", sampler=f"{_ZOO}:sample_ma2dt_params", **_TRANSFORMER),
        AlgorithmEntry("mat", "sb3_ma2dbt.ma2dbt:MAT", sampler=f"{_ZOO}:sample_mat_params", **_TRANSFORMER),
        AlgorithmEntry(
            "mappo",
            "sb3_ma2dbt.mappo:MAPPO",
            sampler=f"{_ZOO}:sample_mappo_params",
            converter=f"{_ZOO}:convert_mappo_params",
            tiny=_TINY_PPO,
        ),
        AlgorithmEntry(
            "ippo",
            "sb3_ma2dbt.ippo:IPPO",
            sampler="rl_zoo3.hyperparams_opt:sample_ppo_params",  # IPPO is SB3's PPO: the RL Zoo's own sampler
            converter="rl_zoo3.hyperparams_opt:convert_onpolicy_params",
            tiny=_TINY_PPO,
            n_envs=1,
            team_view=False,
        ),
        AlgorithmEntry(
            "maddpg",
            "sb3_ma2dbt.maddpg:MADDPG",
            sampler=f"{_ZOO}:sample_maddpg_params",
            converter=f"{_ZOO}:convert_maddpg_params",
            tiny={"learning_starts": 8, "batch_size": 16, "buffer_size": 256, "train_freq": 8},
        ),
    )
}


def algorithm(name: str) -> AlgorithmEntry:
    """The entry of a registered algorithm.

    :param name: the RL Zoo name
    :return: its entry
    :raises KeyError: naming the registered algorithms, for an unknown name
    """
    try:
        return ALGORITHMS[name]
    except KeyError:
        raise KeyError(f"unknown algorithm {name!r}; registered: {', '.join(ALGORITHMS)}") from None
