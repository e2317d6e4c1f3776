from sb3_ma2dbt.ippo.ippo import IPPO
from sb3_ma2dbt.ippo.policies import MlpPolicy

__all__ = ["IPPO", "MlpPolicy"]
