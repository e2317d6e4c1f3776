# Diagnostic for docs/results/fig8_baselines_toys.md (not a paper figure): does a 10x faster Q critic stop the counterfactual
# baseline's entropy collapse on Cleaner and Fire Fighter? fig8_baselines_toys settings otherwise.
#   python -m sb3_ma2dbt.experiments run experiments/diagnostics/fig8_counterfactual_critic_lr.yml --out results --workers 1
#   python -m sb3_ma2dbt.experiments entropy results/fig8_counterfactual_critic_lr
name: fig8_counterfactual_critic_lr
paper: >-
  Not a paper figure: the fig8_baselines_toys spec's counterfactual row with critic_learning_rate 1e-3
  (paper 1e-4), same budget 16,384 team-steps and seeds.
algos:
  - {algo: ma2dbt, label: counterfactual_critic_lr1e-3, hyperparams: {baseline: counterfactual, critic_learning_rate: 0.001}}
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
