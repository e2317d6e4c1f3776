# Paper Fig. 4 (thesis section 6.3.1, Figs. 6-3 to 6-5): one football player deciding k = 2, 3, 4 primitive
# steps at a time (19^k composite actions) on the empty-goal task. EmptyGoal-v0 is a numpy stand-in for GRF's
# academy_empty_goal_close, not Google Research Football (docs/toy_envs.md).
#   python -m sb3_ma2dbt.experiments run experiments/fig4_empty_goal.yml --out results --workers 2
#   python -m sb3_ma2dbt.experiments plot results/fig4_empty_goal
# Rows: MA2DBT with DeLighT blocks and with vanilla blocks (the zoo config's MA2DBT, counterfactual baseline),
# MAT (one token per agent over the product of its sub-actions), SB3's PPO on the team view (independent heads).
# MAT is not run at k = 4: its product view has 130,321 options per decision (a 17M-parameter head, 6 s per
# update here, docs/results/toy_envs.md), as the paper's own equipment could not run it either.
# Settings: the zoo configs (paper settings: 16 envs x 64 steps per rollout, batch 256, lr 1e-3).
name: fig4_empty_goal
paper: >-
  Paper budget: 3,000,000 team-steps per run (thesis 6.3.1), episodes of 1000 steps, 16 envs.
  This spec's budget: 32,768 team-steps (1.1% of the paper's; --scale 91.55 gives the paper's), about an hour
  for the 33 runs with --workers 2 on the project's 2-core machine (estimated from the toy envs' 250
  team-steps/s of MA2DBT and MAT, 1000 of PPO).
algos:
  - ma2dbt
  - algo: ma2dbt
    label: ma2dbt_vanilla
    hyperparams:
      policy_kwargs: {block: vanilla, decision_order: agent, split_actions: true, d_model: 64, n_blocks: 1, n_head: 1}
  - mat
  - ppo
envs:
  - {id: EmptyGoal-v0, label: EmptyGoal-k2, kwargs: {steps_per_decision: 2}}
  - {id: EmptyGoal-v0, label: EmptyGoal-k3, kwargs: {steps_per_decision: 3}}
  - {id: EmptyGoal-v0, label: EmptyGoal-k4, kwargs: {steps_per_decision: 4}}
exclude:
  - {algo: mat, env: EmptyGoal-k4}
seeds: [0, 1, 2]
budget: 32768
eval_every: 4096
eval_episodes: 20
curve_episodes: 5
deterministic: false  # stochastic evaluation, as docs/results/toy_envs.md
metric: return
