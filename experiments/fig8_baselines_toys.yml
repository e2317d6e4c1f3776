# Paper Fig. 8: MA2DBT's advantage baselines (section III.C, eqs. 15-21) on (a) Cleaner, (b) Fire Fighter,
# (c) Go Together. The paper reads: GAE best on Cleaner, the advantage by its definition (q_minus_v) best on
# Fire Fighter, the counterfactual baseline best on Go Together.
#   python -m sb3_ma2dbt.experiments run experiments/fig8_baselines_toys.yml --out results --workers 2
#   python -m sb3_ma2dbt.experiments plot results/fig8_baselines_toys
# Rows: MA2DBT (zoo config: DeLighT, width 64, one block, critic lr 1e-4) with each baseline; the envs at the
# zoo configs' k (Fire Fighter and Go Together: 2 steps per decision; Cleaner: 1).
name: fig8_baselines_toys
paper: >-
  Paper budget: not stated for Fig. 8 (thesis 6.3.4 gives 5,000,000 team-steps for the escort baselines).
  This spec's budget: 16,384 team-steps per run (--scale 61 gives 1M, the zoo configs' own toy budget),
  about an hour for the 45 runs with --workers 2 on the project's 2-core machine (estimated: 200
  team-steps/s with a critic baseline).
algos:
  - {algo: ma2dbt, label: gae, hyperparams: {baseline: gae}}
  - {algo: ma2dbt, label: q_minus_v, hyperparams: {baseline: q_minus_v}}
  - {algo: ma2dbt, label: counterfactual, hyperparams: {baseline: counterfactual}}
  - {algo: ma2dbt, label: counterfactual_prefix, hyperparams: {baseline: counterfactual_prefix}}
  - {algo: ma2dbt, label: optimal, hyperparams: {baseline: optimal}}
envs:
  - {id: Cleaner-v0}
  - {id: FireFighter-v0}
  - {id: GoTogether-v0}
seeds: [0, 1, 2]
budget: 16384
eval_every: 2048
eval_episodes: 20
curve_episodes: 5
deterministic: false
metric: return
