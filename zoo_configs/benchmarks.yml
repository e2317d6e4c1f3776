# Hyperparameters of the main job (python -m sb3_ma2dbt) and of three benchmarks of sb3_ma2dbt/benchmarks/, one
# top-level section each: main_job, baseline_choice, baselines, coordination. Not an RL Zoo file of one algorithm
# (those are <algo>.yml, with the paper's settings): in each benchmark section one section per algorithm or per row
# of the benchmark's table, in it one entry per env id in the RL Zoo's format. Keys of an entry: policy, n_envs
# (env copies; where the benchmark reads it), policy_kwargs (a mapping) and the algorithm's own arguments. Each
# module reads and checks its section when it is imported (sb3_ma2dbt/common/benchmark_settings.py): an unknown
# key, section or env is an error naming the file, the entry and the key.
# Not here, because they are a measurement protocol (the same settings for every algorithm on purpose, or a sweep)
# or a command line: the budgets, seeds and env kwargs of each benchmark (its command line), the settings of
# benchmarks/train_speed.py, benchmarks/threads.py and the tiny test kwargs of sb3_ma2dbt/registry.py, and
# benchmarks/escort_learning.py's hyperparameters (its --hyperparams, printed on its page). The toy benchmark's
# settings are zoo_configs/toy_learning.yml.

# python -m sb3_ma2dbt: MA2DBT's defaults otherwise. Why these: docs/performance.md, "The main job's settings";
# what they learn on the escort levels: docs/results/escort_learning.md. n_envs is the default of --n-envs; the
# same settings train on any other --env.
main_job:
  ma2dbt:
    EscortEnv-v0:
      n_envs: 8
      policy: MlpPolicy
      n_steps: 128
      learning_rate: !!float 1e-3
      n_epochs: 5
      gamma: 0.995

# python -m sb3_ma2dbt.benchmarks.baseline_choice --env EscortEnv-v0 (docs/results/baseline_choice_escort.md):
# the paper's actor lr 1e-3, critic lr 1e-4 and minibatches of 256 team-steps (zoo_configs/ma2dbt.yml), 8 env copies
# instead of 16 (two cores); the baseline is each row's. On a toy env it reads zoo_configs/toy_learning.yml.
baseline_choice:
  ma2dbt:
    EscortEnv-v0:
      n_envs: 8
      policy: MlpPolicy
      n_steps: 64
      batch_size: 256
      learning_rate: !!float 1e-3
      critic_learning_rate: !!float 1e-4

# python -m sb3_ma2dbt.benchmarks.baselines (docs/results/baselines.md): one section per row of the table, each
# trained on one env. MA2DBT, MAT, MAPPO and IPPO share PPO's settings (per rollout 256 team-steps, one minibatch
# of 256 team-steps); "MAT" is MA2DBT with vanilla blocks and the product view, not the MAT preset. The transformer
# rows are pinned to the counterfactual baseline the page was produced with. Settings that scale with the run are
# in sb3_ma2dbt/benchmarks/baselines.py: IPPO's minibatch (256 · n_agents agent-steps) and MADDPG's learning start.
baselines:
  MA2DBT:
    GoTogether-v0: &ma2dbt
      <<: &ppo_common
        policy: MlpPolicy
        n_steps: 256
        n_epochs: 10
        learning_rate: !!float 5e-4
        ent_coef: 0.01
        gamma: 0.99
      baseline: counterfactual
      batch_size: 256
    FireFighter-v0: *ma2dbt
  MAT:
    GoTogether-v0: &mat
      <<: *ma2dbt
      policy_kwargs: {block: vanilla, split_actions: false}
    FireFighter-v0: *mat
  MAPPO:
    GoTogether-v0: &mappo
      <<: *ppo_common
      batch_size: 256
    FireFighter-v0: *mappo
  IPPO:
    GoTogether-v0: &ippo
      <<: *ppo_common
      n_copies: 1
    FireFighter-v0: *ippo
  # openai/maddpg's settings (MADDPG's defaults) except the minibatch and an update every 10 steps.
  MADDPG:
    GoTogether-v0: &maddpg
      policy: MlpPolicy
      train_freq: 10
      batch_size: 256
    FireFighter-v0: *maddpg

# python -m sb3_ma2dbt.benchmarks.coordination (docs/results/coordination.md): MA2DBT with DeLighT and with vanilla
# blocks (baseline gae, its defaults otherwise) and SB3's PPO with independent MultiDiscrete heads, on 4 env copies.
coordination:
  ma2dbt-delight:
    CoordinationGame-v0:
      n_envs: 4
      policy: MlpPolicy
      n_steps: 16
      batch_size: 64
      n_epochs: 10
      policy_kwargs: {block: delight, d_model: 32}
  ma2dbt-vanilla:
    CoordinationGame-v0:
      n_envs: 4
      policy: MlpPolicy
      n_steps: 16
      batch_size: 64
      n_epochs: 10
      policy_kwargs: {block: vanilla, d_model: 32}
  ppo:
    CoordinationGame-v0:
      n_envs: 4
      policy: MlpPolicy
      n_steps: 16
      batch_size: 64
      n_epochs: 10
      ent_coef: 0.01
      learning_rate: !!float 5e-4
