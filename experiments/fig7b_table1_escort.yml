# Paper Fig. 7b and Table 1: every algorithm on the escort mission, and the Table 1 metrics of its final
# policy (decision time, located radars, reconnaissance results, scout efficiency, guided fire, jamming
# efficiency, access time and completion, success rate). Each run's result.json holds these metrics over
# eval_episodes episodes on the evaluation seeds 1,000,000 + i (masks on). Table 1 beside the scripted policy:
#   python -m sb3_ma2dbt.experiments run experiments/fig7b_table1_escort.yml --out results --workers 2
#   python -m sb3_ma2dbt.experiments plot results/fig7b_table1_escort
#   python -m sb3_ma2dbt.evaluate --env EscortEnv-v0 --env-kwargs max_cycles:1000 -n 20 --scripted \
#     --zip results/fig7b_table1_escort/{ma2dbt,ma2dt,ma2t,mat,mappo,maddpg}/EscortEnv-v0/seed_0/model.zip
# MADDPG learns from 1,024 team-steps with one gradient step per 16 team-steps (its openai settings start at
# 25,600, beyond this budget; ours, to fit it).
# Not run yet: its budget becomes meaningful after the throughput and escort-learning issues; rerun then.
name: fig7b_table1_escort
paper: >-
  Paper budget: 5,000,000 team-steps per run (thesis 6.3, Table 6-2), episodes of 1000 steps, 16 envs.
  This spec's budget: 16,384 team-steps per run (0.33%; --scale 305 gives the paper's), estimated at about
  an hour for the 18 runs with --workers 2 here (docs/results/train_speed.md: MA2DBT about 100 team-steps/s,
  MAT 27, MAPPO 366, MADDPG 1238; plus the evaluations).
algos: [ma2dbt, ma2dt, ma2t, mat, mappo, maddpg]
envs:
  - {id: EscortEnv-v0}
seeds: [0, 1, 2]
budget: 16384
eval_every: 4096
eval_episodes: 10
curve_episodes: 1
deterministic: true
metric: return
hyperparams:
  maddpg: {learning_starts: 1024, train_freq: 10, gradient_steps: 10}
