"""Policy aliases of IPPO: SB3's own actor-critic, shared by every agent."""

from stable_baselines3.common.policies import ActorCriticPolicy

MlpPolicy = ActorCriticPolicy

__all__ = ["MlpPolicy"]
