"""sb3_ma2dbt: MA2DBT (multi-agent RL with composite actions) for Stable-Baselines3.

Importing the package registers the environments of :mod:`envs` with gymnasium
(``EscortEnv-v0``, ``GoTogether-v0``, ...), each returning the :class:`TeamEnv` view.
"""

import envs  # noqa: F401  (registers the gymnasium ids)
from sb3_ma2dbt.common.callbacks import TeamEvalCallback
from sb3_ma2dbt.ippo import IPPO
from sb3_ma2dbt.ma2dbt import MA2DBT, MA2DT, MA2T, MAT
from sb3_ma2dbt.maddpg import MADDPG
from sb3_ma2dbt.mappo import MAPPO
from sb3_ma2dbt.team_env import TeamEnv, make_team_env

__version__ = "0.1.0"

__all__ = [
    "IPPO",
    "MA2DBT",
    "MA2DT",
    "MA2T",
    "MADDPG",
    "MAPPO",
    "MAT",
    "TeamEnv",
    "TeamEvalCallback",
    "__version__",
    "make_team_env",
]
