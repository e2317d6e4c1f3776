# Paper Fig. 5 (e)-(h): Go Together with k = 2...5 primitive steps per decision (Jiang & Amato's toy problem:
# two agents must reach the goal together; optimum 9.5, random about -80; docs/toy_envs.md).
#   python -m sb3_ma2dbt.experiments run experiments/fig5_go_together.yml --out results --workers 2
#   python -m sb3_ma2dbt.experiments plot results/fig5_go_together
# Rows: MA2DBT (zoo config: DeLighT, counterfactual baseline), MAT, MAPPO, MADDPG.
# Settings: the zoo configs (paper settings: 16 envs x 64 steps per rollout, batch 256, lr 1e-3). MADDPG's
# openai settings learn from step 25,600 with one update per 100 env steps, which this budget never reaches:
# here it learns from 1,024 team-steps with one gradient step per 16 team-steps (ours, to fit the budget).
name: fig5_go_together
paper: >-
  Paper budget: not stated for the toy envs (the zoo configs' 1,000,000 team-steps are ours).
  This spec's budget: 32,768 team-steps per run (3.3% of 1M; --scale 30.5 gives 1M), about an hour for the
  48 runs with --workers 2 on the project's 2-core machine (estimated: MA2DBT and MAT 250 team-steps/s,
  MAPPO 1000, MADDPG about 800).
algos: [ma2dbt, mat, mappo, maddpg]
envs:
  - {id: GoTogether-v0, label: GoTogether-k2, kwargs: {steps_per_decision: 2}}
  - {id: GoTogether-v0, label: GoTogether-k3, kwargs: {steps_per_decision: 3}}
  - {id: GoTogether-v0, label: GoTogether-k4, kwargs: {steps_per_decision: 4}}
  - {id: GoTogether-v0, label: GoTogether-k5, kwargs: {steps_per_decision: 5}}
seeds: [0, 1, 2]
budget: 32768
eval_every: 4096
eval_episodes: 20
curve_episodes: 5
deterministic: false  # stochastic evaluation, as docs/results/toy_envs.md and baselines.md
metric: return
hyperparams:
  maddpg: {learning_starts: 1024, train_freq: 10, gradient_steps: 10, buffer_size: 100000}
