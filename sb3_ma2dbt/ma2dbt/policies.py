"""Policy aliases of MA2DBT (sb3-contrib layout: the machinery lives in ``sb3_ma2dbt.common.policies``)."""

from sb3_ma2dbt.common.policies import TeamTransformerPolicy

MlpPolicy = TeamTransformerPolicy

__all__ = ["MlpPolicy"]
