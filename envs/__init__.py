"""PettingZoo environments of sb3_ma2dbt, registered with gymnasium as team views.

Each module here is a native PettingZoo ``ParallelEnv`` built by ``<module>.parallel_env(**kwargs)``.
Importing :mod:`envs` registers one gymnasium id per environment; ``gymnasium.make(id, **kwargs)``
returns the :class:`sb3_ma2dbt.team_env.TeamEnv` view of it (observation ``(n_agents, obs_dim)``,
one ``MultiDiscrete`` action of every agent's sub-actions, the team reward), so SB3's
``make_vec_env``, ``evaluate_policy`` and the RL Zoo work unchanged.
"""

from gymnasium.envs.registration import register, registry

#: gymnasium id -> module whose ``parallel_env(**kwargs)`` builds the ParallelEnv.
ENV_MODULES: dict[str, str] = {
    "CoordinationGame-v0": "envs.coordination",
    "Cleaner-v0": "envs.cleaner",
    "FireFighter-v0": "envs.fire_fighter",
    "GoTogether-v0": "envs.go_together",
    "EmptyGoal-v0": "envs.empty_goal",
    "EscortEnv-v0": "envs.escort",
}

for _env_id, _module in ENV_MODULES.items():
    if _env_id not in registry:
        # The ParallelEnv's own horizon ends episodes (truncation); no gymnasium TimeLimit on top.
        register(_env_id, entry_point="sb3_ma2dbt.team_env:make_team_env", kwargs={"module": _module})

__all__ = ["ENV_MODULES"]
