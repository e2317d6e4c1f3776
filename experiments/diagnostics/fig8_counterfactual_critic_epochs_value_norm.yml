# Diagnostic for docs/results/fig8_baselines_toys.md (not a paper figure): the two critic levers together, standardised
# targets (critic_value_norm, fig8_counterfactual_critic_value_norm.yml) and a
# Q critic that takes 4x the actor's passes over each rollout (critic_epochs 40 against the actor's 10: 160 critic
# steps per rollout of 1,024 team-steps instead of 40), fig8_baselines_toys settings otherwise. Does a critic that
# has fit each rollout's TD(lambda) targets closer give per-option differences that point the right way?
#   python -m sb3_ma2dbt.experiments run experiments/diagnostics/fig8_counterfactual_critic_epochs_value_norm.yml --out results --workers 2
#   python -m sb3_ma2dbt.experiments entropy results/fig8_counterfactual_critic_epochs_value_norm
name: fig8_counterfactual_critic_epochs_value_norm
paper: >-
  Not a paper figure: the fig8_baselines_toys spec's counterfactual row with critic_epochs 40 and critic_value_norm (beyond the paper,
  whose critic steps beside the actor), same budget 16,384 team-steps and seeds.
algos:
  - {algo: ma2dbt, label: counterfactual_critic_epochs40_value_norm, hyperparams: {baseline: counterfactual, critic_epochs: 40, critic_value_norm: true}}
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
