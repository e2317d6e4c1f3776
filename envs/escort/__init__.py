"""The UAV-swarm escort mission of the MA2DBT paper as a PettingZoo ParallelEnv (see :mod:`envs.escort.env`).

:class:`EscortVecEnv` (:mod:`envs.escort.vec_env`, many copies as one Stable-Baselines3 ``VecEnv``) is imported on
first use: SB3's ``VecEnv`` loads torch, and ``import envs.escort`` stays light.
"""

from typing import Any

from envs.escort.config import EscortConfig
from envs.escort.env import LEVELS, VARIANTS, EscortEnv, parallel_env
from envs.escort.scripted import ScriptedPolicy, run_episode

__all__ = [
    "LEVELS",
    "VARIANTS",
    "EscortConfig",
    "EscortEnv",
    "EscortVecEnv",
    "ScriptedPolicy",
    "parallel_env",
    "run_episode",
]


def __getattr__(name: str) -> Any:
    if name == "EscortVecEnv":
        from envs.escort.vec_env import EscortVecEnv

        return EscortVecEnv
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
