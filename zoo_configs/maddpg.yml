# MADDPG (Lowe et al. 2017, discrete actions by straight-through Gumbel-softmax, one centralised critic per
# agent) in the RL Zoo format:
#   python -m sb3_ma2dbt.train --algo maddpg --env <id>
# Paper settings (thesis section 6.3): 16 parallel envs, minibatches of 256, lr 1e-3, episodes of 1000
# steps, 5M steps on the full escort mission, 3M on the empty-goal task. MADDPG has one learning rate for
# its actors and critics. The rest is openai/maddpg's (tau 0.01, gradient clipping 0.5, an update every
# 100 env steps); gamma 0.99 instead of its 0.95 (episodes here are 8-1000 steps, not 25). Replay buffers are sized to fit memory: an escort transition is about 5 kB.
# Budgets that the paper does not give (toy envs) are ours and say so.
EscortEnv-v0: &paper
  n_timesteps: !!float 5e6
  n_envs: 16
  policy: MlpPolicy
  learning_rate: !!float 1e-3
  batch_size: 256
  buffer_size: 100000
  learning_starts: 25600
  tau: 0.01
  gamma: 0.99
  train_freq: 100
  gradient_steps: 1
  max_grad_norm: 0.5
  policy_kwargs: "dict(net_arch=[64, 64])"
  env_kwargs:
    max_cycles: 1000

EmptyGoal-v0:
  <<: *paper
  n_timesteps: !!float 3e6
  buffer_size: 300000
  env_kwargs:
    steps_per_decision: 2

# Paper Fig. 5: 2-5 primitive steps per decision (k = 2 here). Budget: ours.
FireFighter-v0:
  <<: *paper
  n_timesteps: !!float 1e6
  buffer_size: 1000000
  env_kwargs:
    steps_per_decision: 2

GoTogether-v0:
  <<: *paper
  n_timesteps: !!float 1e6
  buffer_size: 1000000
  env_kwargs:
    steps_per_decision: 2

# Not in the paper. Budget: ours.
Cleaner-v0:
  <<: *paper
  n_timesteps: !!float 1e6
  buffer_size: 100000
  env_kwargs: {}

# The coordination test problem (8-step episodes). Budget: ours.
CoordinationGame-v0:
  <<: *paper
  n_timesteps: !!float 2e5
  buffer_size: 200000
  learning_starts: 2048
  env_kwargs: {}
