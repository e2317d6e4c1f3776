# Diagnostic for docs/results/fig8_baselines_toys.md (not a paper figure): the optimal baseline (eq. 21), which beat
# gae on Go Together with 8 seeds, with the critic levers that helped the counterfactual baseline: 40 critic passes
# per rollout (critic_epochs) alone, and with standardised critic targets (critic_value_norm) as well. Does a better
# fitted Q stop the optimal baseline's entropy collapse on Cleaner and Fire Fighter? fig8_baselines_toys settings
# otherwise (budget, seeds, evaluation seeds, episodes).
#   python -m sb3_ma2dbt.experiments run experiments/diagnostics/fig8_optimal_critic_levers.yml --out results --workers 2
#   python -m sb3_ma2dbt.experiments entropy results/fig8_optimal_critic_levers
name: fig8_optimal_critic_levers
paper: >-
  Not a paper figure: the fig8_baselines_toys spec's optimal row with critic_epochs 40, without and with
  critic_value_norm (both beyond the paper), same budget 16,384 team-steps and seeds.
algos:
  - {algo: ma2dbt, label: optimal_critic_epochs40, hyperparams: {baseline: optimal, critic_epochs: 40}}
  - {algo: ma2dbt, label: optimal_critic_epochs40_value_norm, hyperparams: {baseline: optimal, critic_epochs: 40, critic_value_norm: true}}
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
