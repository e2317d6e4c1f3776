# Thesis Fig. 6-6 (section 6.3.2): the escort mission at four complexity levels: reconnaissance only, jamming
# three radars, jamming six radars, the full mission (composite actions of 45, 150, 330 and 990 options per
# UAV). The thesis reads: similar results at the reconnaissance level, MA2DBT ahead and smoother as the
# complexity grows.
#   python -m sb3_ma2dbt.experiments run experiments/thesis_fig6_6_levels.yml --out results --workers 2
#   python -m sb3_ma2dbt.experiments plot results/thesis_fig6_6_levels
# Not run yet: its budget becomes meaningful after the throughput and escort-learning issues; rerun then.
# A 300k-team-step look at three of its levels (MA2DBT and MAPPO, not MAT; the reduced action space on the jamming
# levels), from other commands: recon MAPPO 0.71 vs MA2DBT 0.49 (docs/results/escort_recon_team_attention.md), jam3
# 0.05 for both, jam6 MAPPO 0.08 vs MA2DBT 0.06 (docs/results/escort_jam_team_attention.md).
name: thesis_fig6_6_levels
paper: >-
  Paper budget: 2,500,000 team-steps per run (thesis 6.3.2), episodes of 1000 steps, 16 envs, batch 256.
  This spec's budget: 4,096 team-steps per run (0.16%; --scale 610 gives the thesis'), estimated at about
  50 minutes for the 36 runs with --workers 2 here (MAT on the escort: about 27 team-steps/s,
  docs/results/train_speed.md, plus the evaluations).
algos: [ma2dbt, mat, mappo]
envs:
  - {id: EscortEnv-v0, label: recon, kwargs: {level: recon}}
  - {id: EscortEnv-v0, label: jam3, kwargs: {level: jam3}}
  - {id: EscortEnv-v0, label: jam6, kwargs: {level: jam6}}
  - {id: EscortEnv-v0, label: full, kwargs: {level: full}}
seeds: [0, 1, 2]
budget: 4096
eval_every: 1024
eval_episodes: 5
curve_episodes: 1
deterministic: true
metric: return
