# Paper Fig. 6 (thesis 6.3.3, Fig. 6-7): agent-priority against action-priority decision order on the escort
# mission, with "a naive version of MA2DBT" (GAE advantages: the MA2DT preset, DeLighT blocks). The paper
# reads: agent priority converges to a slightly better policy, action priority has a larger spread early on.
#   python -m sb3_ma2dbt.experiments run experiments/fig6_decision_order.yml --out results --workers 2
#   python -m sb3_ma2dbt.experiments plot results/fig6_decision_order
# Not run yet: its budget becomes meaningful after the throughput and escort-learning issues; rerun then.
name: fig6_decision_order
paper: >-
  Paper budget: 5,000,000 team-steps per run (thesis 6.3.3), episodes of 1000 steps, 16 envs, batch 256.
  This spec's budget: 32,768 team-steps per run (0.66%; --scale 152.6 gives the paper's), estimated at about
  50 minutes for the 10 runs with --workers 2 here (about 100 team-steps/s of MA2DT on the escort,
  docs/results/train_speed.md, plus about 150 s of evaluation per run).
algos:
  - {algo: ma2dt, label: agent_priority, hyperparams: {policy_kwargs: {block: delight, decision_order: agent, split_actions: true, d_model: 64, n_blocks: 1}}}
  - {algo: ma2dt, label: action_priority, hyperparams: {policy_kwargs: {block: delight, decision_order: action, split_actions: true, d_model: 64, n_blocks: 1}}}
envs:
  - {id: EscortEnv-v0}
seeds: [0, 1, 2, 3, 4]
budget: 32768
eval_every: 8192
eval_episodes: 10
curve_episodes: 1
deterministic: true
metric: return
