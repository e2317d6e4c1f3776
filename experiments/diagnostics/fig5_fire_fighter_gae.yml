# Diagnostic for docs/results/fig5_fire_fighter.md (not a paper figure): the MA2DBT row with MA2DBT's own
# default baseline (gae) instead of the zoo config's counterfactual one; everything else as fig5_fire_fighter.
#   python -m sb3_ma2dbt.experiments run experiments/diagnostics/fig5_fire_fighter_gae.yml --out results --workers 2
#   python -m sb3_ma2dbt.experiments plot results/fig5_fire_fighter_gae
name: fig5_fire_fighter_gae
paper: >-
  Not a paper figure: the fig5_fire_fighter spec's MA2DBT row with baseline gae, same budget (32,768 team-steps),
  seeds and evaluation.
algos:
  - {algo: ma2dbt, label: ma2dbt_gae, hyperparams: {baseline: gae}}
envs:
  - {id: FireFighter-v0, label: FireFighter-k2, kwargs: {steps_per_decision: 2}}
  - {id: FireFighter-v0, label: FireFighter-k3, kwargs: {steps_per_decision: 3}}
  - {id: FireFighter-v0, label: FireFighter-k4, kwargs: {steps_per_decision: 4}}
  - {id: FireFighter-v0, label: FireFighter-k5, kwargs: {steps_per_decision: 5}}
seeds: [0, 1, 2]
budget: 32768
eval_every: 4096
eval_episodes: 20
curve_episodes: 5
deterministic: false
metric: return
