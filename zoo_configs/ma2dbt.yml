# MA2DBT (DeLighT blocks, one token per sub-action, critic baseline) in the RL Zoo format:
#   python -m sb3_ma2dbt.train --algo ma2dbt --env <id>
# Paper settings (thesis section 6.3, which the IEEE Access paper summarises): 16 parallel envs,
# minibatches of 256 team-steps, actor lr 1e-3, critic lr 1e-4, episodes of 1000 steps, 5M steps on the
# full escort mission (2.5M on its complexity levels, 3M on the empty-goal task). The thesis draws its
# minibatches from "a buffer of one episode length": 16 envs x 64 steps = 1024 team-steps per rollout.
# Budgets that the paper does not give (toy envs) are ours and say so.
EscortEnv-v0: &paper
  n_timesteps: !!float 5e6
  n_envs: 16
  policy: MlpPolicy
  n_steps: 64
  batch_size: 256
  learning_rate: !!float 1e-3
  critic_learning_rate: !!float 1e-4
  # The paper's counterfactual baseline (eq. 19), kept to reproduce the paper; MA2DBT's own default is gae,
  # which measured better here (docs/results/baseline_choice.md, baseline_choice_escort.md).
  baseline: counterfactual
  policy_kwargs: "dict(block='delight', decision_order='agent', split_actions=True, d_model=64, n_blocks=1)"
  env_kwargs:
    max_cycles: 1000

# Paper section IV.A / thesis 6.3.1: the empty-goal task decided k = 2 steps at a time, 3M steps.
EmptyGoal-v0:
  <<: *paper
  n_timesteps: !!float 3e6
  env_kwargs:
    steps_per_decision: 2

# Paper Fig. 5: 2-5 primitive steps per decision (k = 2 here; --env-kwargs steps_per_decision:3 ...).
# Budget: ours.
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
