# MA2DBT, MAT and MAPPO on the escort's recon level at equal budget (issue 14's "MA2DBT > MAT > MAPPO", thesis
# Fig. 6-6's first level): 300k team-steps, the budget of the recon goal (success >= 0.8 within 300k). MA2DBT runs
# the settings of zoo_configs/ma2dbt_escort_recon.yml (the recon pages' best, docs/results/
# escort_learning_recon_300k_gradnorm0.5.md: success 0.49 +- 0.17 at the end, 12 seeds); MAT and MAPPO their
# zoo_configs/ entries for the escort (the paper's settings, not tuned on recon). The final evaluation and the
# curve use the sampled policy (the escort pages' convention) on 32 held-out layouts, masks on.
#   python -m sb3_ma2dbt.experiments run experiments/escort_recon_algos.yml --out results --workers 2
#   python -m sb3_ma2dbt.experiments plot results/escort_recon_algos
# Run so far: MAPPO, 5 seeds (docs/results/escort_recon_algos.md, docs/results/escort_recon_settings_swap.md);
# MA2DBT's row is the 12 seeds of escort_learning_recon_300k_gradnorm0.5.md; MAT not yet.
name: escort_recon_algos
paper: >-
  Paper budget: 2,500,000 team-steps per run for the complexity levels (thesis 6.3.2), episodes of 1000 steps,
  16 envs. This spec's budget: 300,000 team-steps per run (12%; --scale 8.33 gives the thesis'), the recon goal's.
  Estimated at about 4.5 hours for the 15 runs with --workers 2 here (MA2DBT about 15-20 min per run, MAPPO
  about 8, MAT about an hour at its 84 team-steps/s of docs/results/train_speed.md, plus the evaluations); --scale
  0.33 gives a 100k-team-step look in under an hour.
algos:
  - algo: ma2dbt
    hyperparams:
      n_envs: 8
      n_steps: 128
      batch_size: 256
      learning_rate: lin_1e-3
      n_epochs: 5
      gamma: 0.995
      ent_coef: 0.003
      max_grad_norm: 0.5
      policy_kwargs: {value_norm: true}
      baseline: gae  # the entry for the escort keeps the paper's counterfactual baseline; the recon pages ran gae
  - mat
  - mappo
envs:
  - {id: EscortEnv-v0, label: recon, kwargs: {level: recon, max_cycles: 1000}}
seeds: [0, 1, 2, 3, 4]
budget: 300000
eval_every: 20000
eval_episodes: 32
curve_episodes: 8
deterministic: false
metric: success
