# Diagnostic for docs/results/escort_recon_algos.md (not a paper figure): MAPPO's centralised critic reads the
# escort's global state (envs/escort/env.py `state()`: every radar's true position and band, the fire units, the
# bomber), which no agent observes, while MA2DBT's values come from its encoder over the agents' observations
# (the paper's Sec. III.C). Is MAPPO's lead over MA2DBT on recon that privileged critic? MAPPO here runs its own
# settings (zoo_configs/mappo.yml's escort entry, as escort_recon_algos' MAPPO row) with `state_dim: 0`: its
# critic then scores the joint observation (every agent's observation, plus the agent's own and its id), the
# information MA2DBT's values have. Everything else as escort_recon_algos: 300k team-steps, 5 seeds, the sampled
# policy on 32 held-out layouts. The page: docs/results/escort_recon_critic_state.md.
#   python -m sb3_ma2dbt.experiments run experiments/diagnostics/escort_recon_critic_state.yml --out results --workers 2
#   python -m sb3_ma2dbt.benchmarks.escort_summary --level recon --compare results/escort_recon_critic_state/mappo_obs_critic/recon results/escort_recon_algos/mappo/recon
name: escort_recon_critic_state
paper: >-
  Not a paper figure: escort_recon_algos' MAPPO row with the critic on the joint observation instead of the env's
  global state, the same budget (300,000 team-steps per run, 12% of the thesis' 2,500,000 per complexity level),
  seeds and evaluation.
algos:
  - algo: mappo
    label: mappo_obs_critic
    hyperparams:
      policy_kwargs: {net_arch: {pi: [64, 64], vf: [64, 64]}, state_dim: 0}
envs:
  - {id: EscortEnv-v0, label: recon, kwargs: {level: recon, max_cycles: 1000}}
seeds: [0, 1, 2, 3, 4]
budget: 300000
eval_every: 20000
eval_episodes: 32
curve_episodes: 8
deterministic: false
metric: success
