# Diagnostic for docs/results/fig8_baselines_toys.md (not a paper figure): the counterfactual baseline with a
# Q critic that learns standardised TD(lambda) targets (critic_value_norm: running mean/std of the targets, Q read
# back in return units). Fire Fighter's returns are in the thousands, so the raw targets make the critic's MSE,
# and its gradients clipped at max_grad_norm, large; fig8_baselines_toys settings otherwise.
#   python -m sb3_ma2dbt.experiments run experiments/diagnostics/fig8_counterfactual_critic_value_norm.yml --out results --workers 2
#   python -m sb3_ma2dbt.experiments entropy results/fig8_counterfactual_critic_value_norm
name: fig8_counterfactual_critic_value_norm
paper: >-
  Not a paper figure: the fig8_baselines_toys spec's counterfactual row with critic_value_norm (beyond the paper,
  which does not say whether its critic's targets are normalised), same budget 16,384 team-steps and seeds.
algos:
  - {algo: ma2dbt, label: counterfactual_critic_value_norm, hyperparams: {baseline: counterfactual, critic_value_norm: true}}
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
