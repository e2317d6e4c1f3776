# Diagnostic for docs/results/fig8_baselines_toys.md (not a paper figure): Go Together with 8 training seeds for the
# rows whose 3-seed scores there spread from -71 to 9 (gae, counterfactual, optimal, and the counterfactual baseline
# with both critic levers: critic_epochs 40 and critic_value_norm). The paper's Fig. 8c reads: the counterfactual
# baseline is best on Go Together. fig8_baselines_toys settings otherwise (budget, evaluation seeds, episodes).
#   python -m sb3_ma2dbt.experiments run experiments/diagnostics/fig8_go_together_seeds.yml --out results --workers 2
#   python -m sb3_ma2dbt.experiments plot results/fig8_go_together_seeds
name: fig8_go_together_seeds
paper: >-
  Not a paper figure: Fig. 8c's env with 8 seeds instead of 3 (the paper's seed count is not stated), the
  fig8_baselines_toys budget of 16,384 team-steps per run.
algos:
  - {algo: ma2dbt, label: gae, hyperparams: {baseline: gae}}
  - {algo: ma2dbt, label: counterfactual, hyperparams: {baseline: counterfactual}}
  - {algo: ma2dbt, label: optimal, hyperparams: {baseline: optimal}}
  - {algo: ma2dbt, label: counterfactual_critic_epochs40_value_norm, hyperparams: {baseline: counterfactual, critic_epochs: 40, critic_value_norm: true}}
envs:
  - {id: GoTogether-v0}
seeds: [0, 1, 2, 3, 4, 5, 6, 7]
budget: 16384
eval_every: 2048
eval_episodes: 20
curve_episodes: 5
deterministic: false
metric: return
