# Diagnostic for docs/results/fig8_baselines_toys.md (not a paper figure): is the counterfactual baseline's entropy
# collapse the per-minibatch advantage normalisation scaling tiny, noisy advantages up to unit size
# (docs/results/escort_learning_recon_300k_counterfactual_warmup.md)? The fig8 counterfactual row with
# normalize_advantage false, fig8_baselines_toys settings otherwise.
#   python -m sb3_ma2dbt.experiments run experiments/diagnostics/fig8_counterfactual_raw_advantages.yml --out results --workers 2
#   python -m sb3_ma2dbt.experiments entropy results/fig8_counterfactual_raw_advantages
name: fig8_counterfactual_raw_advantages
paper: >-
  Not a paper figure: the fig8_baselines_toys spec's counterfactual row with normalize_advantage false
  (the paper does not say whether it normalises), same budget 16,384 team-steps and seeds.
algos:
  - {algo: ma2dbt, label: counterfactual_raw_advantages, hyperparams: {baseline: counterfactual, normalize_advantage: false}}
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
