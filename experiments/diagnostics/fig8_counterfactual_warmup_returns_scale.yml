# Diagnostic for docs/results/fig8_baselines_toys.md (not a paper figure): the counterfactual baseline after a
# critic warm-up of 4,096 team-steps (as fig8_counterfactual_critic_warmup.yml) with its
# advantages divided by the running std of the returns (normalize_advantage "returns": no per-minibatch
# standardisation that scales tiny, noisy Q advantages up to unit size; unlike "false", independent of the
# reward's units once the values have learnt them). fig8_baselines_toys settings otherwise.
#   python -m sb3_ma2dbt.experiments run experiments/diagnostics/fig8_counterfactual_warmup_returns_scale.yml --out results --workers 2
#   python -m sb3_ma2dbt.experiments entropy results/fig8_counterfactual_warmup_returns_scale
name: fig8_counterfactual_warmup_returns_scale
paper: >-
  Not a paper figure: the fig8_baselines_toys spec's counterfactual row with critic_warmup 4096 and normalize_advantage "returns"
  (beyond the paper, which does not say how it scales advantages), same budget 16,384 team-steps and seeds.
algos:
  - {algo: ma2dbt, label: counterfactual_warmup_returns_scale, hyperparams: {baseline: counterfactual, critic_warmup: 4096, normalize_advantage: returns}}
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
