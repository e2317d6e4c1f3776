# MA2DBT on the escort mission's recon level (issue 14) in the RL Zoo format: the settings that measured best on
# the recon pages of docs/results/ (each chosen by changing one setting at a time and comparing mean success over
# the held-out curve, `python -m sb3_ma2dbt.benchmarks.escort_summary --compare`; not an Optuna study). Use:
#   python -m sb3_ma2dbt.train --algo ma2dbt --env EscortEnv-v0 -conf zoo_configs/ma2dbt_escort_recon.yml
# What these settings reach (12 training seeds, 300k team-steps, 32 held-out layouts, sampled policy; page
# docs/results/escort_learning_recon_300k_gradnorm0.5.md): success 0.49 ± 0.17 at the end, 0.80 ± 0.07 for each
# run's best checkpoint chosen on validation layouts (the zoo keeps such a best_model.zip with --eval-freq; it
# chooses on the mean return of its evaluation envs). Scripted policy 0.94, random 0.00. Every comment below names
# the page that decided the choice: the value tried instead and its mean success over the curve against this
# configuration's 0.48 (or, for pages of earlier settings, their final success).
EscortEnv-v0:
  n_timesteps: !!float 3e5  # the goal's budget (issue 14: recon success >= 0.8 within 300k team-steps)
  n_envs: 8  # 32 envs with batch 1024: final 0.39 ± 0.04 (escort_learning_envs32.md, older settings)
  policy: MlpPolicy
  n_steps: 128  # 256 with batch 512: final 0.40 ± 0.32 (escort_learning_recon_300k_n256_b512.md)
  batch_size: 256
  learning_rate: lin_1e-3  # from 2e-3: 0.23 (..._lin2e-3.md); from 5e-4: final 0.18 (..._lin5e-4.md); constant 1e-3 unstable late (escort_learning_constant_lr.md)
  n_epochs: 5  # 10 (MA2DBT's default): 0.28 (..._epochs10.md)
  gamma: 0.995  # 0.999: 0.30 (..._gamma0.999.md); the reward terms page (escort_reward_terms_recon.md) says why it was tried
  ent_coef: 0.003  # 0.01: final 0.46 at 200k (escort_learning.md); 0: 0.52 (escort_learning_recon_ent0.md); 0.003: 0.70 ± 0.18 at 200k (escort_learning_recon_ent3e-3.md)
  max_grad_norm: 0.5  # MA2DBT's default 10: final 0.48 ± 0.65 at 300k (escort_learning_recon_ent3e-3_300k.md)
  clip_range: 0.2  # 0.1: 0.45, can't tell (..._clip0.1.md, 4 seeds)
  baseline: gae  # counterfactual with a critic warm-up: final 0.08 (..._counterfactual_warmup.md); optimal: 0.00 (..._optimal.md)
  policy_kwargs: "dict(value_norm=True)"  # separate value encoder: 0.71 ± 0.12 best on validation vs 0.80 (..._value_encoder.md); action-priority order: can't tell (..._action_order.md); d_model 128: 0.35 (..._d128.md); team_attention=False with state_value: final 0.61 but 0.37 over the curve, not the paper's model (escort_recon_team_attention.md)
  env_kwargs:
    level: recon
    max_cycles: 1000  # the thesis' episode length
