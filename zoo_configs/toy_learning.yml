# Hyperparameters of the toy benchmark, python -m sb3_ma2dbt.benchmarks.toy_learning (docs/results/toy_envs.md;
# the slow tests of tests/test_toy_learning.py train with them too). Not an RL Zoo file of one algorithm
# (those are <algo>.yml, with the paper's settings): one section per algorithm the benchmark trains (ma2dbt,
# mat), in it one entry per env id in the RL Zoo's format. Keys of an entry: n_envs, policy, policy_kwargs (a
# mapping), normalize (false, true or a mapping of VecNormalize's arguments) and the algorithm's own arguments;
# `per_k` maps a k (primitive steps per decision) to keys that replace the entry's at that k. Every key is
# checked when the benchmark is imported (sb3_ma2dbt/zoo/config_checks.py): an unknown one is an error naming it.
# Not here, because they are the comparison's protocol, the same for every row (as a grid spec of experiments/
# holds them, not a zoo config): the budgets, the "clearly better than random" margins, the env kwargs and the
# k's themselves (CONFIGS and --ks in sb3_ma2dbt/benchmarks/toy_learning.py).
# How these values were chosen (training seed 0 only): docs/results/toy_envs_tuning.md.
ma2dbt:
  # The shared settings (MA2DBT's defaults otherwise): split view, the gae baseline, lr 2e-4 with 10 epochs.
  GoTogether-v0:
    <<: &ma2dbt
      n_envs: 8
      policy: MlpPolicy
      n_steps: 64
      batch_size: 128
      n_epochs: 10
      learning_rate: !!float 2e-4
      baseline: gae
      policy_kwargs: {d_model: 32}
    per_k:
      3: {learning_rate: !!float 1e-3}
  Cleaner-v0: &wide
    <<: *ma2dbt
    learning_rate: !!float 3e-4
    policy_kwargs: {d_model: 64}
  # Rewards of about -36 per step (returns in the thousands) are too large for the value head unscaled: SB3's
  # reward scaling, no observation normalisation (the evaluation sees the raw env). MA2DBT's critic baselines
  # cannot run on a VecNormalize (it hides the envs' reset_infos, where the critic reads the state), so this
  # goes with baseline gae.
  FireFighter-v0:
    <<: *ma2dbt
    learning_rate: !!float 3e-4
    normalize: &reward_scaling {norm_obs: false, norm_reward: true, gamma: 0.99}
  EmptyGoal-v0: *wide

mat:
  # The MAT preset's training settings (15 epochs, one minibatch per rollout, lr 5e-4), MA2DBT's rollout length.
  GoTogether-v0: &mat
    n_envs: 8
    policy: MlpPolicy
    n_steps: 64
  Cleaner-v0: *mat
  FireFighter-v0:
    <<: *mat
    normalize: *reward_scaling
  EmptyGoal-v0: *mat
