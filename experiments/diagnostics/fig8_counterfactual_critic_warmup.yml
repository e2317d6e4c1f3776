# Diagnostic for docs/results/fig8_baselines_toys.md (not a paper figure): does a critic warm-up (4,096 team-steps of Q and V training before the actor's first update) stop the counterfactual
# baseline's entropy collapse on Cleaner and Fire Fighter? fig8_baselines_toys settings otherwise.
#   python -m sb3_ma2dbt.experiments run experiments/diagnostics/fig8_counterfactual_critic_warmup.yml --out results --workers 1
#   python -m sb3_ma2dbt.experiments entropy results/fig8_counterfactual_critic_warmup
name: fig8_counterfactual_critic_warmup
paper: >-
  Not a paper figure: the fig8_baselines_toys spec's counterfactual row with critic_warmup 4096
  (the paper has none), same budget 16,384 team-steps and seeds.
algos:
  - {algo: ma2dbt, label: counterfactual_critic_warmup4096, hyperparams: {baseline: counterfactual, critic_warmup: 4096}}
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
