"""Package layout (metadata, dependencies and extras are in setup.cfg).

``zoo_configs/`` stays the repository's top-level folder of RL Zoo hyperparameter files and ships inside the
wheel as the package ``sb3_ma2dbt.zoo_configs`` (YAML as package data), so the CLIs find it after a plain
``pip install .`` as well as in an editable install; ``experiments/`` (the paper's grid specs) likewise ships as
``sb3_ma2dbt.experiment_specs``.
"""

from setuptools import find_packages, setup

setup(
    packages=[
        *find_packages(include=["sb3_ma2dbt", "sb3_ma2dbt.*", "envs", "envs.*"]),
        "sb3_ma2dbt.zoo_configs",
        "sb3_ma2dbt.experiment_specs",
    ],
    package_dir={"sb3_ma2dbt.zoo_configs": "zoo_configs", "sb3_ma2dbt.experiment_specs": "experiments"},
)
