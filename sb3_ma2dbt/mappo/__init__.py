from sb3_ma2dbt.mappo.mappo import MAPPO
from sb3_ma2dbt.mappo.policies import MlpPolicy

__all__ = ["MAPPO", "MlpPolicy"]
