# SB3's PPO on the team view (the flattened team observation in, one MultiDiscrete head per sub-action of
# every agent out: independent heads, no decision order), the PPO row of the paper's Fig. 4. rl_zoo3's own
# hyperparameter files know none of these envs, so name this file:
#   python -m sb3_ma2dbt.train --algo ppo --env <id> -conf zoo_configs/ppo.yml
# (the experiment runner, python -m sb3_ma2dbt.experiments, reads it for the algorithm "ppo").
# Paper settings (thesis section 6.3): 16 parallel envs, minibatches of 256 team-steps, lr 1e-3, episodes of
# 1000 steps, 3M steps on the empty-goal task (5M on the escort mission); 16 envs x 64 steps = 1024
# team-steps per rollout, as for MAPPO (zoo_configs/mappo.yml). PPO ignores the env's action masks.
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

# Paper section IV.A / thesis 6.3.1: the empty-goal task decided k = 2 steps at a time, 3M steps.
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
