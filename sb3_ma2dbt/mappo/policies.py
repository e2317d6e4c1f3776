"""Policy aliases of MAPPO (sb3-contrib layout: the machinery lives in ``sb3_ma2dbt.common.mappo_policies``)."""

from sb3_ma2dbt.common.mappo_policies import MAPPOPolicy

MlpPolicy = MAPPOPolicy

__all__ = ["MlpPolicy"]
