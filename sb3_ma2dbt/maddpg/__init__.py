from sb3_ma2dbt.maddpg.maddpg import MADDPG
from sb3_ma2dbt.maddpg.policies import MlpPolicy

__all__ = ["MADDPG", "MlpPolicy"]
