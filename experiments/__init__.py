"""The paper's experiments as grid specs (``python -m sb3_ma2dbt.experiments run experiments/<name>.yml``).

Shipped in the wheel as the package ``sb3_ma2dbt.experiment_specs`` (``setup.py``), so that an installed
package runs them by name: ``python -m sb3_ma2dbt.experiments run fig5_go_together --out results``.
"""
