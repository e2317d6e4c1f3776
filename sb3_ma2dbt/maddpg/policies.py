"""Policy aliases of MADDPG (sb3-contrib layout: the machinery lives in ``sb3_ma2dbt.common.maddpg_policies``)."""

from sb3_ma2dbt.common.maddpg_policies import MADDPGPolicy

MlpPolicy = MADDPGPolicy

__all__ = ["MlpPolicy"]
