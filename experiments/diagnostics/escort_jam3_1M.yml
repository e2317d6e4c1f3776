# Diagnostic for docs/results/escort_jam_team_attention.md (not a paper figure): at 300k team-steps neither
# MA2DBT nor MAPPO leaves random's neighbourhood on jam3 (completion 0.05 for every row). Does MAPPO learn jam3
# with 3.3x the budget? MAPPO's row of experiments/escort_jam_algos.yml (the paper's settings, the reduced action
# space, the closing-potential reward) at 1M team-steps, 2 seeds, the sampled policy on 32 held-out layouts;
# MA2DBT's 1M run is docs/results/escort_learning_jam3_1M_reduced_agent_attention_state_value.md.
#   python -m sb3_ma2dbt.experiments run experiments/diagnostics/escort_jam3_1M.yml --out results --workers 2
#   python -m sb3_ma2dbt.experiments plot results/escort_jam3_1M
name: escort_jam3_1M
paper: >-
  Not a paper figure: escort_jam_algos' MAPPO jam3 row at 1,000,000 team-steps per run (40% of the thesis'
  2,500,000 per complexity level, half of the jam goals' 2M), about 16 minutes of training per run here.
  Run 2026-12-22 (AMD EPYC): final completion 0.02 and 0.06 (docs/results/escort_jam_team_attention.md).
algos:
  - mappo
envs:
  - {id: EscortEnv-v0, label: jam3, kwargs: {level: jam3, max_cycles: 1000, variant: reduced, closing_potential: true}}
seeds: [0, 1]
budget: 1000000
eval_every: 100000
eval_episodes: 32
curve_episodes: 8
deterministic: false
metric: completion
