"""The paper's experiments as resumable grids: YAML specs, one run per (algorithm, env, seed), plots.

* :mod:`~sb3_ma2dbt.experiments.spec` — the spec format and its checks (``load_spec``);
* :mod:`~sb3_ma2dbt.experiments.runner` — one run: build from ``zoo_configs/``, train with a learning curve,
  evaluate on held-out seeds with the env's masks, write atomically;
* :mod:`~sb3_ma2dbt.experiments.backends` — a grid on local worker processes or on Ray (``run_grid``);
* :mod:`~sb3_ma2dbt.experiments.plot` — learning curves and rliable's aggregates (``plot_grid``).

The command line is ``python -m sb3_ma2dbt.experiments run SPEC.yml --out DIR`` and
``python -m sb3_ma2dbt.experiments plot DIR/<name>``; the repository's ``experiments/`` folder holds the specs
of the paper's figures and tables.
"""

from sb3_ma2dbt.experiments.spec import EVAL_SEED_OFFSET, ExperimentSpec, SpecError, load_spec

__all__ = ["EVAL_SEED_OFFSET", "ExperimentSpec", "SpecError", "load_spec"]
