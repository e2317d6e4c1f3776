"""This package's algorithms inside the RL Zoo (``rl_zoo3``): registration, config checks, tuning samplers.

The RL Zoo takes a custom algorithm through three plain dicts that its commands read when they run
(``docs/sb3_integration.md``, "The RL Zoo with a custom algorithm"):

* ``rl_zoo3.utils.ALGOS`` — name → class (``train``, ``enjoy`` and ``record_video`` build ``--algo``'s
  choices from it);
* ``rl_zoo3.hyperparams_opt.HYPERPARAMS_SAMPLER`` — name → ``sampler(trial, n_actions, n_envs, extra)``
  for ``-optimize``;
* ``rl_zoo3.hyperparams_opt.HYPERPARAMS_CONVERTER`` — name → ``converter(trial.params)``, which turns a
  stored trial back into hyperparameters (``--storage … --study-name … --trial-id N``).

:func:`register` fills them with :data:`ALGORITHMS` (each imported on its own, so one that fails to import
never hides the others; :data:`UNAVAILABLE` says why). :class:`ZooExperimentManager` is rl_zoo3's
``ExperimentManager`` with four changes:

1. the default config of our algorithms is ``zoo_configs/<algo>.yml`` (rl_zoo3's own hyperparameter files
   know nothing of them);
2. every config entry is checked: a key that is neither an RL Zoo key (:data:`ZOO_KEYS`) nor an argument
   of the algorithm, and a ``policy_kwargs`` key that the policy does not take, are errors that name the
   key, the entry and the closest valid key;
3. ``ippo`` trains over SuperSuit's VecEnv (one slot per agent), which rl_zoo3 cannot build — it always
   calls ``make_vec_env`` on a gym id. For ``ippo`` the training env is therefore
   :func:`~sb3_ma2dbt.common.supersuit_vec.make_supersuit_vec_env` over the very ParallelEnv that
   ``gymnasium.make(env_id, **env_kwargs)`` wraps (composite-action wrapper included); the evaluation
   env stays the team view, on which ``IPPO.predict`` acts agent by agent. IPPO's ``n_timesteps`` counts
   **agent**-steps (IPPO's own convention), ``n_envs`` is the number of env copies;
4. ``--trial-id 0`` loads trial 0 (rl_zoo3 tests the id for truth and silently ignores 0).

The command-line wrappers (``python -m sb3_ma2dbt.train``, ``.enjoy``) call :func:`run_zoo_command`, which
registers, checks ``--algo`` and ``--env`` up front and turns a bad input into one line on stderr and exit
status 1 (set ``SB3_MA2DBT_TRACEBACK=1`` for the full traceback).

One module per concern (every public name is importable from ``sb3_ma2dbt.zoo`` as well):

* :mod:`~sb3_ma2dbt.zoo.registration` — :func:`register`, :data:`ALGORITHMS`, :data:`CONFIG_DIR`, the checks of
  ``--algo`` and ``--env``;
* :mod:`~sb3_ma2dbt.zoo.config_checks` — the checks of a config entry (change 2);
* :mod:`~sb3_ma2dbt.zoo.exp_manager` — :class:`ZooExperimentManager` (changes 1, 3 and 4), :func:`build_model`;
* :mod:`~sb3_ma2dbt.zoo.runs` — saved runs: :func:`find_model`, :func:`saved_env_kwargs`;
* :mod:`~sb3_ma2dbt.zoo.errors` and :mod:`~sb3_ma2dbt.zoo.commands` — one-line errors and :func:`run_zoo_command`;
* :mod:`~sb3_ma2dbt.zoo.hyperparams_opt` — the ``-optimize`` samplers and the ``--trial-id`` converters.

The checks of an entry (:data:`ZOO_KEYS`, :func:`check_hyperparameters`, :func:`check_policy_kwargs`,
:class:`ZooInputError`, :data:`CONFIG_DIR`) are defined in :mod:`sb3_ma2dbt.common.config_checks`, and
:func:`load_benchmark_settings` (the benchmarks' and the main job's settings files of ``zoo_configs/``) in
:mod:`sb3_ma2dbt.common.benchmark_settings`: neither needs the zoo extra, so ``python -m sb3_ma2dbt`` runs without it.
"""

from __future__ import annotations

import importlib

from sb3_ma2dbt.common.extras import missing_extra

try:  # the zoo extra, checked before any submodule imports it: one line naming the pip install, not a traceback
    for _module in ("optuna", "huggingface_sb3", "rl_zoo3.callbacks", "rl_zoo3.exp_manager", "rl_zoo3.hyperparams_opt"):
        importlib.import_module(_module)
except ModuleNotFoundError as error:
    missing_extra("zoo", error)

# The order matters only for import cycles: each module imports the ones above it.
from sb3_ma2dbt.zoo.errors import (
    INPUT_ERRORS,
    TRACEBACK_VARIABLE,
    ZooInputError,
    report_errors,
)
from sb3_ma2dbt.zoo.hyperparams_opt import (
    CONVERTERS,
    SAMPLERS,
    convert_maddpg_params,
    convert_mappo_params,
    convert_transformer_params,
    make_transformer_sampler,
    sample_ma2dbt_params,
    sample_ma2dt_params,
    sample_maddpg_params,
    sample_mappo_params,
    sample_mat_params,
)
from sb3_ma2dbt.zoo.config_checks import (
    ZOO_KEYS,
    accepted_arguments,
    check_hyperparameters,
    check_policy_kwargs,
    parse_kwargs,
)
from sb3_ma2dbt.zoo.registration import (
    ALGORITHMS,
    CONFIG_DIR,
    UNAVAILABLE,
    algorithm_for_class,
    check_algorithm,
    check_env_id,
    config_path,
    register,
)
from sb3_ma2dbt.zoo.exp_manager import (
    ZooExperimentManager,
    build_model,
    prepare_rdb_storage,
)
from sb3_ma2dbt.zoo.runs import (
    find_model,
    saved_env_kwargs,
)
from sb3_ma2dbt.zoo.commands import (
    run_zoo_command,
)
from sb3_ma2dbt.common.benchmark_settings import load_benchmark_settings  # needs no zoo extra; here for the zoo's users

__all__ = [
    "ALGORITHMS",
    "CONFIG_DIR",
    "CONVERTERS",
    "INPUT_ERRORS",
    "SAMPLERS",
    "TRACEBACK_VARIABLE",
    "UNAVAILABLE",
    "ZOO_KEYS",
    "ZooExperimentManager",
    "ZooInputError",
    "accepted_arguments",
    "algorithm_for_class",
    "build_model",
    "check_algorithm",
    "check_env_id",
    "check_hyperparameters",
    "check_policy_kwargs",
    "config_path",
    "convert_maddpg_params",
    "convert_mappo_params",
    "convert_transformer_params",
    "find_model",
    "load_benchmark_settings",
    "make_transformer_sampler",
    "parse_kwargs",
    "prepare_rdb_storage",
    "register",
    "report_errors",
    "run_zoo_command",
    "sample_ma2dbt_params",
    "sample_ma2dt_params",
    "sample_maddpg_params",
    "sample_mappo_params",
    "sample_mat_params",
    "saved_env_kwargs",
]
