# MAPPO (and MA2DBT, through the escort-learning pages) on the escort's jamming levels, jam3 and jam6, at the
# budget of the recon goal (300k team-steps), in the thesis' reduced action space (thesis 3.2.3) with the
# closing-potential reward, i.e. the settings of MA2DBT's jam pages (docs/results/
# escort_learning_jam3_300k_reduced.md, escort_learning_jam6_300k_reduced.md). The question (issue 14): on recon
# MAPPO's per-UAV MLP actor led MA2DBT (0.71 vs 0.49); on the levels where UAVs must coordinate (jam three or six
# radars while the bomber passes), does it still, and does any learner reach the jam goals at this budget? MAPPO
# runs its zoo_configs/ entry for the escort (the paper's settings, not tuned here). The final evaluation and
# the curve use the sampled policy on 32 held-out layouts, masks on.
#   python -m sb3_ma2dbt.experiments run experiments/escort_jam_algos.yml --out results --workers 2
#   python -m sb3_ma2dbt.experiments plot results/escort_jam_algos
# Run (2026-12-22, AMD EPYC, 6-7 min per run): MAPPO, 3 seeds per level, final completion jam3 0.05, jam6 0.08
# (docs/results/escort_jam_team_attention.md, with MA2DBT's rows).
name: escort_jam_algos
paper: >-
  Paper budget: 2,500,000 team-steps per run for the complexity levels (thesis 6.3.2), episodes of 1000 steps,
  16 envs. This spec's budget: 300,000 team-steps per run (12%; --scale 8.33 gives the thesis'). About
  20 minutes for the 6 MAPPO runs with --workers 2 here (6-7 min per run, evaluations included).
algos:
  - mappo
envs:
  - {id: EscortEnv-v0, label: jam3, kwargs: {level: jam3, max_cycles: 1000, variant: reduced, closing_potential: true}}
  - {id: EscortEnv-v0, label: jam6, kwargs: {level: jam6, max_cycles: 1000, variant: reduced, closing_potential: true}}
seeds: [0, 1, 2]
budget: 300000
eval_every: 20000
eval_episodes: 32
curve_episodes: 8
deterministic: false
metric: completion
