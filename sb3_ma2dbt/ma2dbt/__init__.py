from sb3_ma2dbt.ma2dbt.ma2dbt import MA2DBT
from sb3_ma2dbt.ma2dbt.policies import MlpPolicy

__all__ = ["MA2DBT", "MlpPolicy"]
