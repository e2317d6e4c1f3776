# MAPPO (Yu et al. 2021: shared actor, centralised critic on the env's state, value normalisation)
# in the RL Zoo format:
#   python -m sb3_ma2dbt.train --algo mappo --env <id>
# Paper settings (thesis section 6.3): 16 parallel envs, minibatches of 256 team-steps, lr 1e-3, episodes
# of 1000 steps, 5M steps on the full escort mission, 3M on the empty-goal task; 16 envs x 64 steps =
# 1024 team-steps per rollout (the thesis' "buffer of one episode length"). MAPPO has one optimizer for
# its actor and critic, so the thesis' separate critic lr 1e-4 has no counterpart here.
# Budgets that the paper does not give (toy envs) are ours and say so.
EscortEnv-v0: &paper
  n_timesteps: !!float 5e6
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

# Paper Fig. 5: 2-5 primitive steps per decision (k = 2 here). Budget: ours.
FireFighter-v0:
  <<: *paper
  n_timesteps: !!float 1e6
  env_kwargs:
    steps_per_decision: 2

GoTogether-v0:
  <<: *paper
  n_timesteps: !!float 1e6
  env_kwargs:
    steps_per_decision: 2

# Not in the paper. Budget: ours.
Cleaner-v0:
  <<: *paper
  n_timesteps: !!float 1e6
  env_kwargs: {}

# The coordination test problem (8-step episodes). Budget: ours.
CoordinationGame-v0:
  <<: *paper
  n_timesteps: !!float 2e5
  n_steps: 16
  env_kwargs: {}
