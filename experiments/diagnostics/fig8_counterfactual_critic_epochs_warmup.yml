# Diagnostic for docs/results/fig8_baselines_toys.md (not a paper figure): the counterfactual baseline after a
# critic warm-up of 4,096 team-steps (fig8_counterfactual_critic_warmup.yml) with a
# Q critic that takes 4x the actor's passes over each rollout (critic_epochs 40 against the actor's 10: 160 critic
# steps per rollout of 1,024 team-steps instead of 40), fig8_baselines_toys settings otherwise. Does a critic that
# has fit each rollout's TD(lambda) targets closer give per-option differences that point the right way?
#   python -m sb3_ma2dbt.experiments run experiments/diagnostics/fig8_counterfactual_critic_epochs_warmup.yml --out results --workers 2
#   python -m sb3_ma2dbt.experiments entropy results/fig8_counterfactual_critic_epochs_warmup
name: fig8_counterfactual_critic_epochs_warmup
paper: >-
  Not a paper figure: the fig8_baselines_toys spec's counterfactual row with critic_epochs 40 and critic_warmup 4096 (beyond the paper,
  whose critic steps beside the actor), same budget 16,384 team-steps and seeds.
algos:
  - {algo: ma2dbt, label: counterfactual_critic_epochs40_warmup4096, hyperparams: {baseline: counterfactual, critic_epochs: 40, critic_warmup: 4096}}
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
