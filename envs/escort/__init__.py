"""The UAV-swarm escort mission of the MA2DBT paper as a PettingZoo ParallelEnv (see :mod:`envs.escort.env`)."""

from envs.escort.config import EscortConfig
from envs.escort.env import LEVELS, VARIANTS, EscortEnv, parallel_env
from envs.escort.scripted import ScriptedPolicy, run_episode

__all__ = ["LEVELS", "VARIANTS", "EscortConfig", "EscortEnv", "ScriptedPolicy", "parallel_env", "run_episode"]
