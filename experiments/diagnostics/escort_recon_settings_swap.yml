# Diagnostic for docs/results/escort_recon_algos.md (not a paper figure): is MAPPO's lead over MA2DBT on recon its
# settings or its model? Each algorithm with the other's settings: MAPPO with MA2DBT's recon settings
# (zoo_configs/ma2dbt_escort_recon.yml: 8 envs, 128 steps, lr 1e-3 -> 0, gamma 0.995, entropy 0.003, gradient
# norm 0.5) and MA2DBT with MAPPO's (zoo_configs/mappo.yml's escort entry: 16 envs, 64 steps, lr 1e-3 constant,
# gamma 0.99, entropy 0.01, gradient norm 10; MA2DBT's own value normalisation on, as MAPPO's is). Everything
# else as escort_recon_algos: 300k team-steps, 5 seeds (MA2DBT's row ran 3 so far), the sampled policy on 32 held-out
# layouts. The page: docs/results/escort_recon_settings_swap.md.
#   python -m sb3_ma2dbt.experiments run experiments/diagnostics/escort_recon_settings_swap.yml --out results --workers 2
#   python -m sb3_ma2dbt.benchmarks.escort_summary --level recon --compare results/escort_recon_settings_swap/mappo_ma2dbt_settings/recon results/escort_recon_algos/mappo/recon
name: escort_recon_settings_swap
paper: >-
  Not a paper figure: escort_recon_algos' MAPPO and MA2DBT rows with each other's PPO settings, the same budget
  (300,000 team-steps per run, 12% of the thesis' 2,500,000 per complexity level), seeds and evaluation.
algos:
  - algo: mappo
    label: mappo_ma2dbt_settings
    hyperparams:
      n_envs: 8
      n_steps: 128
      batch_size: 256
      learning_rate: lin_1e-3
      n_epochs: 5
      gamma: 0.995
      ent_coef: 0.003
      max_grad_norm: 0.5
  - algo: ma2dbt
    label: ma2dbt_mappo_settings
    hyperparams:
      n_envs: 16
      n_steps: 64
      batch_size: 256
      learning_rate: !!float 1e-3
      n_epochs: 5
      gamma: 0.99
      ent_coef: 0.01
      max_grad_norm: 10.0
      policy_kwargs: {value_norm: true}
      baseline: gae
envs:
  - {id: EscortEnv-v0, label: recon, kwargs: {level: recon, max_cycles: 1000}}
seeds: [0, 1, 2, 3, 4]
budget: 300000
eval_every: 20000
eval_episodes: 32
curve_episodes: 8
deterministic: false
metric: success
