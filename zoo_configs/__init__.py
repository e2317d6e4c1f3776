"""RL Zoo hyperparameter files of sb3_ma2dbt's algorithms, one ``<algo>.yml`` each (the package ``sb3_ma2dbt.zoo_configs``)."""
