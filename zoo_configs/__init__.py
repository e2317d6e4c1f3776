"""RL Zoo hyperparameter files (the package ``sb3_ma2dbt.zoo_configs``): one ``<algo>.yml`` per algorithm of
sb3_ma2dbt (and SB3's ``ppo.yml`` for the experiment grids), ``toy_learning.yml``, the settings of
``python -m sb3_ma2dbt.benchmarks.toy_learning``, and ``benchmarks.yml``, those of the main job (``python -m
sb3_ma2dbt``) and of the ``baseline_choice``, ``baselines`` and ``coordination`` benchmarks."""
