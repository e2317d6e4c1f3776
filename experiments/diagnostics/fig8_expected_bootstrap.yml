# Diagnostic for docs/results/fig8_baselines_toys.md (not a paper figure; issue 14 item 4): the counterfactual
# baseline's critic trained on eq. 22's expected targets (critic_bootstrap: expected, the next step's Q̂ averaged
# over π token by token) instead of COMA's TD(λ) on the next taken joint action, with the default λ 0.8 and with
# λ 0 (eq. 22 as written: r + γ Σ ω Q̂). Go Together with 8 seeds, as fig8_go_together_seeds (whose gae and
# counterfactual rows are rerun here so that the comparison is one grid). A fifth row (added after the first four
# had run; the grid runner then trains only its runs) gives the Q critic each token's own agent's observation as
# well (critic_kwargs agent_obs, the agent's input of the paper's Fig. 3).
#   python -m sb3_ma2dbt.experiments run experiments/diagnostics/fig8_expected_bootstrap.yml --out results --workers 1
#   python -m sb3_ma2dbt.experiments plot results/fig8_expected_bootstrap
name: fig8_expected_bootstrap
paper: >-
  Not a paper figure: Fig. 8c's env with 8 seeds, the fig8_baselines_toys budget of 16,384 team-steps per run;
  the paper trains its critic with eq. 22 and does not state λ.
algos:
  - {algo: ma2dbt, label: gae, hyperparams: {baseline: gae}}
  - {algo: ma2dbt, label: counterfactual, hyperparams: {baseline: counterfactual}}
  - {algo: ma2dbt, label: counterfactual_expected, hyperparams: {baseline: counterfactual, critic_bootstrap: expected}}
  - {algo: ma2dbt, label: counterfactual_expected_lambda0, hyperparams: {baseline: counterfactual, critic_bootstrap: expected, critic_lambda: 0.0}}
  - {algo: ma2dbt, label: counterfactual_agent_obs, hyperparams: {baseline: counterfactual, critic_kwargs: {agent_obs: true}}}
envs:
  - {id: GoTogether-v0}
seeds: [0, 1, 2, 3, 4, 5, 6, 7]
budget: 16384
eval_every: 2048
eval_episodes: 20
curve_episodes: 5
deterministic: false
metric: return
