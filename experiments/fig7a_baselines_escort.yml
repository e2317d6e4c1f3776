# Paper Fig. 7a (thesis 6.3.4, Fig. 6-8): MA2DBT's advantage baselines on the escort mission. The paper reads:
# the counterfactual baseline is best (the thesis' Fig. 6-8: the state-value baseline).
#   python -m sb3_ma2dbt.experiments run experiments/fig7a_baselines_escort.yml --out results --workers 2
#   python -m sb3_ma2dbt.experiments plot results/fig7a_baselines_escort
# Not run yet: its budget becomes meaningful after the throughput and escort-learning issues; rerun then.
name: fig7a_baselines_escort
paper: >-
  Paper budget: 5,000,000 team-steps per run (thesis 6.3.4), episodes of 1000 steps, 16 envs, batch 256.
  This spec's budget: 16,384 team-steps per run (0.33%; --scale 305 gives the paper's), estimated at about
  an hour for the 15 runs with --workers 2 here (docs/results/baseline_choice_escort.md: 190-410 s per
  16,384 team-steps, plus about 150 s of evaluation per run).
algos:
  - {algo: ma2dbt, label: gae, hyperparams: {baseline: gae}}
  - {algo: ma2dbt, label: q_minus_v, hyperparams: {baseline: q_minus_v}}
  - {algo: ma2dbt, label: counterfactual, hyperparams: {baseline: counterfactual}}
  - {algo: ma2dbt, label: counterfactual_prefix, hyperparams: {baseline: counterfactual_prefix}}
  - {algo: ma2dbt, label: optimal, hyperparams: {baseline: optimal}}
envs:
  - {id: EscortEnv-v0}
seeds: [0, 1, 2]
budget: 16384
eval_every: 4096
eval_episodes: 10
curve_episodes: 1
deterministic: true
metric: return
