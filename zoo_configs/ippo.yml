# IPPO (SB3's PPO, one policy shared by every agent, over SuperSuit's VecEnv) in the RL Zoo format:
#   python -m sb3_ma2dbt.train --algo ippo --env <id>
# The RL Zoo cannot build SuperSuit's VecEnv itself; sb3_ma2dbt.train builds it over the same ParallelEnv
# as the team view (env_kwargs and the composite-action wrapper included). Evaluation runs on the team view.
# Units: n_envs is the number of env copies; n_timesteps, n_steps and batch_size count AGENT-steps (one slot
# per agent), so each budget below is the team budget of the other algorithms times the number of agents
# (escort 6, fire fighter 3, go together / cleaner / coordination 2, empty goal 1).
# Paper settings (thesis section 6.3): 16 parallel envs, minibatches of 256, lr 1e-3, episodes of 1000 steps.
EscortEnv-v0: &paper
  n_timesteps: !!float 3e7
  n_envs: 16
  policy: MlpPolicy
  n_steps: 64
  batch_size: 256
  learning_rate: !!float 1e-3
  n_epochs: 5
  clip_range: 0.2
  policy_kwargs: "dict(net_arch=dict(pi=[64, 64], vf=[64, 64]))"
  env_kwargs:
    max_cycles: 1000

EmptyGoal-v0:
  <<: *paper
  n_timesteps: !!float 3e6
  env_kwargs:
    steps_per_decision: 2

# Paper Fig. 5: 2-5 primitive steps per decision (k = 2 here). Budget: ours (1M team-steps).
FireFighter-v0:
  <<: *paper
  n_timesteps: !!float 3e6
  env_kwargs:
    steps_per_decision: 2

GoTogether-v0:
  <<: *paper
  n_timesteps: !!float 2e6
  env_kwargs:
    steps_per_decision: 2

# Not in the paper. Budget: ours (1M team-steps).
Cleaner-v0:
  <<: *paper
  n_timesteps: !!float 2e6
  env_kwargs: {}

# The coordination test problem (8-step episodes). Budget: ours (2e5 team-steps).
CoordinationGame-v0:
  <<: *paper
  n_timesteps: !!float 4e5
  n_steps: 16
  env_kwargs: {}
