from sb3_ma2dbt.ma2dbt.ma2dbt import MA2DBT
from sb3_ma2dbt.ma2dbt.policies import MlpPolicy
from sb3_ma2dbt.ma2dbt.presets import MA2DT, MA2T, MAT

__all__ = ["MA2DBT", "MA2DT", "MA2T", "MAT", "MlpPolicy"]
