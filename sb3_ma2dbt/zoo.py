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
"""

from __future__ import annotations

import argparse
import contextlib
import difflib
import importlib
import importlib.resources
import inspect
import os
import sys
import time
from collections import OrderedDict
from collections.abc import Callable, Iterator, Sequence
from pathlib import Path
from typing import Any

import gymnasium as gym
import yaml
from stable_baselines3.common.base_class import BaseAlgorithm
from stable_baselines3.common.vec_env import DummyVecEnv, SubprocVecEnv, VecEnv, VecMonitor
from torch import nn

import envs
from sb3_ma2dbt import registry
from sb3_ma2dbt.common.callbacks import TeamEvalCallback
from sb3_ma2dbt.common.extras import missing_extra

try:
    import optuna
    from huggingface_sb3 import EnvironmentName
    from rl_zoo3 import exp_manager as zoo_exp_manager
    from rl_zoo3 import hyperparams_opt
    from rl_zoo3 import utils as zoo_utils
    from rl_zoo3.callbacks import TrialEvalCallback
    from rl_zoo3.exp_manager import ExperimentManager
except ModuleNotFoundError as error:  # the zoo extra: one line naming the pip install, not a traceback
    missing_extra("zoo", error)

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

#: RL Zoo name → ``"module:Class"`` of every algorithm of this package (from :mod:`sb3_ma2dbt.registry`).
ALGORITHMS: dict[str, str] = {name: entry.target for name, entry in registry.ALGORITHMS.items()}

#: Algorithms of :data:`ALGORITHMS` that failed to import, with the reason (filled by :func:`register`).
UNAVAILABLE: dict[str, str] = {}


def _config_dir() -> Path:
    """The repository's ``zoo_configs/``, installed as the package ``sb3_ma2dbt.zoo_configs`` (setup.py).

    The folder beside this very package comes first: a source tree (a git worktree, say) imported ahead of an
    editable install of another checkout reads its own configs, not the install's.
    """
    source = Path(__file__).resolve().parent.parent / "zoo_configs"
    if (source / "__init__.py").is_file():
        return source
    try:
        return Path(str(importlib.resources.files("sb3_ma2dbt.zoo_configs")))
    except ModuleNotFoundError:  # pragma: no cover - neither a source tree nor an install
        return source


#: The folder of ``<algo>.yml`` configs, found in a wheel install as in an editable one or a source tree.
CONFIG_DIR = _config_dir()

#: The env whose training and evaluation envs are the batched ``envs.escort.EscortVecEnv``.
ESCORT_ID = "EscortEnv-v0"

#: Keys of a config entry that the RL Zoo consumes itself (not passed to the algorithm).
ZOO_KEYS = frozenset(
    {
        "n_timesteps",
        "n_envs",
        "policy",
        "policy_kwargs",
        "env_kwargs",
        "normalize",
        "frame_stack",
        "env_wrapper",
        "vec_env_wrapper",
        "callback",
        "monitor_kwargs",
    }
)

#: Constructor arguments that rl_zoo3 sets from its command line; a config entry must not repeat them.
_COMMAND_LINE_ARGUMENTS = {"seed": "--seed", "verbose": "--verbose", "device": "--device", "tensorboard_log": "-tb"}

#: IPPO constructor arguments that describe an env the RL Zoo builds itself.
_IPPO_ENV_ARGUMENTS = {"n_copies": "n_envs", "num_cpus": "--vec-env subproc", "env_kwargs": "env_kwargs"}

#: Environment variable that makes :func:`run_zoo_command` re-raise instead of printing one line.
TRACEBACK_VARIABLE = "SB3_MA2DBT_TRACEBACK"


class ZooInputError(ValueError):
    """A bad command-line or config input, reported as one line."""


# ---------------------------------------------------------------------------------------------- registration
def _import_algorithm(name: str) -> type[BaseAlgorithm]:
    """Import the class of one entry of :data:`ALGORITHMS`.

    :param name: the RL Zoo name (``"ma2dbt"``, ...)
    :return: the algorithm class
    """
    return registry.resolve(ALGORITHMS[name])


def register() -> dict[str, type[BaseAlgorithm]]:
    """Add every importable algorithm of :data:`ALGORITHMS` to rl_zoo3 (``ALGOS``, samplers, converters).

    An algorithm whose module fails to import is left out and recorded in :data:`UNAVAILABLE`; the others
    are registered all the same. Calling this again is harmless.

    :return: name → class of the registered algorithms of this package
    """
    registered: dict[str, type[BaseAlgorithm]] = {}
    for name in ALGORITHMS:
        try:
            cls = _import_algorithm(name)
        except (ImportError, AttributeError) as error:
            UNAVAILABLE[name] = f"{type(error).__name__}: {error}"
            continue
        UNAVAILABLE.pop(name, None)
        registered[name] = cls
        zoo_utils.ALGOS[name] = cls
        hyperparams_opt.HYPERPARAMS_SAMPLER[name] = SAMPLERS[name]
        hyperparams_opt.HYPERPARAMS_CONVERTER[name] = CONVERTERS[name]
    # --eval-freq and the -optimize trials evaluate with the env's action masks (sb3_ma2dbt.common.callbacks);
    # for a model or an env without masks they evaluate exactly as rl_zoo3's own callbacks.
    zoo_exp_manager.EvalCallback = TeamEvalCallback
    zoo_exp_manager.TrialEvalCallback = TeamTrialEvalCallback
    return registered


class TeamTrialEvalCallback(TrialEvalCallback, TeamEvalCallback):
    """rl_zoo3's ``TrialEvalCallback`` (reports to Optuna, prunes) evaluating with action masks (``TeamEvalCallback``)."""


def algorithm_for_class(class_path: str | None) -> str | None:
    """The registered name of the algorithm whose ``"module.ClassName"`` is ``class_path``.

    :param class_path: what a zip of this package records as ``algorithm_class``
    :return: the RL Zoo name, or None when no registered algorithm has that class
    """
    for name, cls in zoo_utils.ALGOS.items():
        if class_path == f"{cls.__module__}.{cls.__qualname__}":
            return name
    return None


def config_path(algo: str) -> Path:
    """The default config file of one of our algorithms.

    :param algo: the RL Zoo name
    :return: ``zoo_configs/<algo>.yml``
    """
    return CONFIG_DIR / f"{algo}.yml"


def check_algorithm(algo: str) -> None:
    """Raise :class:`ZooInputError` unless ``algo`` is registered in rl_zoo3.

    :param algo: the ``--algo`` value
    """
    if algo in zoo_utils.ALGOS:
        return
    if algo in UNAVAILABLE:
        raise ZooInputError(f"algorithm {algo!r} is not available here: its module failed to import ({UNAVAILABLE[algo]})")
    ours = [name for name in ALGORITHMS if name in zoo_utils.ALGOS]
    others = [name for name in zoo_utils.ALGOS if name not in ALGORITHMS]
    raise ZooInputError(
        f"unknown algorithm {algo!r}{_did_you_mean(algo, list(zoo_utils.ALGOS))}; this package's: {', '.join(ours)}; "
        f"rl_zoo3's: {', '.join(others)}"
    )


def check_env_id(env_id: str) -> None:
    """Raise :class:`ZooInputError` unless ``env_id`` is a registered gymnasium id.

    :param env_id: the ``--env`` value
    """
    if env_id not in gym.registry:
        raise ZooInputError(
            f"unknown env {env_id!r}{_did_you_mean(env_id, list(gym.registry))}; this package's envs: "
            f"{', '.join(envs.ENV_MODULES)}"
        )


def _did_you_mean(word: str, choices: Sequence[str]) -> str:
    """``" (did you mean 'x'?)"`` for the closest choice, or an empty string.

    :param word: the unknown word
    :param choices: the valid words
    :return: the hint
    """
    close = difflib.get_close_matches(word, list(choices), n=1)
    return f" (did you mean {close[0]!r}?)" if close else ""


# ---------------------------------------------------------------------------------------------- config checks
def accepted_arguments(function: Callable[..., Any]) -> set[str] | None:
    """The keyword arguments a class (its ``__init__`` along the MRO, while they pass ``**kwargs`` on) accepts.

    :param function: a class or a function
    :return: the argument names, or None when some ``**kwargs`` leads nowhere known (anything is accepted)
    """
    targets = [c.__init__ for c in inspect.getmro(function)] if inspect.isclass(function) else [function]
    names: set[str] = set()
    for target in targets:
        if target is object.__init__:
            return None
        parameters = inspect.signature(target).parameters.values()
        names.update(p.name for p in parameters if p.kind in (p.POSITIONAL_OR_KEYWORD, p.KEYWORD_ONLY))
        if not any(p.kind is p.VAR_KEYWORD for p in parameters):
            return names - {"self"}
    return None


def check_hyperparameters(algo: str, cls: type[BaseAlgorithm], hyperparams: dict[str, Any], where: str) -> None:
    """Raise :class:`ZooInputError` for a config key that neither the RL Zoo nor the algorithm takes.

    :param algo: the RL Zoo name
    :param cls: the algorithm class
    :param hyperparams: the entry (after ``-params`` overrides)
    :param where: ``"<file> entry <env id>"`` for the message
    """
    accepted = accepted_arguments(cls)
    for key in hyperparams:
        if key in _COMMAND_LINE_ARGUMENTS:
            raise ZooInputError(
                f"{where}: key {key!r} is set by the RL Zoo's {_COMMAND_LINE_ARGUMENTS[key]} flag, not the config"
            )
        if algo == "ippo" and key in _IPPO_ENV_ARGUMENTS and key not in ZOO_KEYS:
            raise ZooInputError(f"{where}: key {key!r} is not used by the RL Zoo's IPPO env; use {_IPPO_ENV_ARGUMENTS[key]}")
        if key in ZOO_KEYS or accepted is None or key in accepted:
            continue
        valid = sorted(ZOO_KEYS | (accepted - {"env", "policy_kwargs", "_init_setup_model"}))
        raise ZooInputError(f"{where}: unknown key {key!r} for {cls.__name__}{_did_you_mean(key, valid)}")


def check_policy_kwargs(cls: type[BaseAlgorithm], hyperparams: dict[str, Any], where: str) -> None:
    """Raise :class:`ZooInputError` for a ``policy_kwargs`` key the policy class does not take.

    :param cls: the algorithm class
    :param hyperparams: the preprocessed entry (``policy_kwargs`` already a dict)
    :param where: ``"<file> entry <env id>"`` for the message
    """
    policy_kwargs = hyperparams.get("policy_kwargs")
    if policy_kwargs is None:
        return
    if not isinstance(policy_kwargs, dict):
        raise ZooInputError(f"{where}: policy_kwargs must be a dict (or a string of one), got {policy_kwargs!r}")
    policy = hyperparams.get("policy", "MlpPolicy")
    if isinstance(policy, str):
        if policy not in cls.policy_aliases:
            raise ZooInputError(
                f"{where}: unknown policy {policy!r} for {cls.__name__}; choose one of {list(cls.policy_aliases)}"
            )
        policy = cls.policy_aliases[policy]
    accepted = accepted_arguments(policy)
    if accepted is None:
        return
    valid = sorted(accepted - {"observation_space", "action_space", "lr_schedule"})
    for key in policy_kwargs:
        if key not in valid:
            raise ZooInputError(f"{where}: unknown policy_kwargs key {key!r} for {policy.__name__}{_did_you_mean(key, valid)}")


def parse_kwargs(items: Sequence[str] | None) -> dict[str, Any]:
    """``["key:value", ...]`` → dict, each value read as YAML (``max_cycles:200``, ``level:jam3``, ``x:[1, 2]``).

    :param items: the command-line items (None: none)
    :return: the keyword arguments
    """
    kwargs: dict[str, Any] = {}
    for item in items or []:
        key, sep, value = item.partition(":")
        if not sep or not key:
            raise ZooInputError(f"expected key:value, got {item!r}")
        try:
            kwargs[key] = yaml.safe_load(value)
        except yaml.YAMLError as error:
            raise ZooInputError(f"cannot read the value of {key!r} ({value!r}): {error}") from error
    return kwargs


# ---------------------------------------------------------------------------------------------- experiment manager
class ZooExperimentManager(ExperimentManager):
    """rl_zoo3's ``ExperimentManager`` for this package's algorithms (see the module docstring).

    Every argument is rl_zoo3's; ``config`` defaults to ``zoo_configs/<algo>.yml`` for our algorithms.

    :param args: the parsed command line (saved as ``args.yml``)
    :param algo: the RL Zoo name
    :param env_id: the gymnasium id
    :param log_folder: root of ``<algo>/<env>_<n>/``
    :param kwargs: every other argument of rl_zoo3's ``ExperimentManager``
    """

    def __init__(
        self, args: argparse.Namespace, algo: str, env_id: str, log_folder: str, *posargs: Any, **kwargs: Any
    ) -> None:
        config = kwargs.get("config")
        if config is None and algo in ALGORITHMS:
            kwargs["config"] = str(config_path(algo))
        super().__init__(args, algo, env_id, log_folder, *posargs, **kwargs)
        if self.config.endswith((".yml", ".yaml", ".py")) and not Path(self.config).is_file():
            raise ZooInputError(f"config file {self.config} not found (pass -conf PATH)")

    def read_hyperparameters(self) -> tuple[dict[str, Any], dict[str, Any]]:
        """rl_zoo3's reading, then ``--trial-id 0`` and the key checks.

        :return: the entry and its sorted copy (saved as ``config.yml``)
        """
        hyperparams, saved = super().read_hyperparameters()
        if self.storage and self.study_name and self.trial_id == 0:
            # rl_zoo3 tests `self.trial_id` for truth: trial 0 would be skipped silently.
            hyperparams.update(self.load_trial(self.storage, self.study_name, 0))
            hyperparams.update(self.custom_hyperparams or {})
            saved = OrderedDict([(key, hyperparams[key]) for key in sorted(hyperparams)])
        check_hyperparameters(self.algo, zoo_utils.ALGOS[self.algo], hyperparams, self._where())
        if "n_timesteps" not in hyperparams and self.n_timesteps <= 0:
            raise ZooInputError(f"{self._where()}: no n_timesteps (add it, or pass -n)")
        return hyperparams, saved

    def _preprocess_hyperparams(self, hyperparams: dict[str, Any]) -> Any:
        """rl_zoo3's preprocessing (schedules, ``policy_kwargs`` strings, ...), then the policy_kwargs check."""
        try:
            result = super()._preprocess_hyperparams(hyperparams)
        except (SyntaxError, NameError) as error:
            raise ZooInputError(
                f"{self._where()}: a string value does not evaluate ({type(error).__name__}: {error})"
            ) from error
        check_policy_kwargs(zoo_utils.ALGOS[self.algo], result[0], self._where())
        return result

    def _where(self) -> str:
        """``"<config> entry <env id>"`` for messages."""
        return f"{self.config} entry {self.env_name.gym_id}"

    def create_envs(self, n_envs: int, eval_env: bool = False, no_log: bool = False) -> VecEnv:
        """rl_zoo3's envs; for ``ippo`` training, SuperSuit's VecEnv over the same ParallelEnv.

        :param n_envs: envs (for ``ippo``: copies of the team)
        :param eval_env: an evaluation env (the team view for every algorithm)
        :param no_log: do not write ``monitor.csv``
        :return: the VecEnv
        """
        if self.algo != "ippo" or eval_env:
            if self.env_name.gym_id == ESCORT_ID and self._plain_envs():
                return self._escort_vec_env(n_envs, eval_env=eval_env, no_log=no_log)
            return super().create_envs(n_envs, eval_env=eval_env, no_log=no_log)
        from sb3_ma2dbt.common.supersuit_vec import make_supersuit_vec_env

        # The ParallelEnv inside the team view, so that every env kwarg (composite wrapper included) applies.
        par_env = gym.make(self.env_name.gym_id, **self.env_kwargs).unwrapped.par_env  # type: ignore[attr-defined]
        num_cpus = n_envs if self.vec_env_class is SubprocVecEnv else 0
        venv = make_supersuit_vec_env(par_env, n_copies=n_envs, num_cpus=num_cpus, monitor=False)
        log_dir = None if no_log else self.save_path
        if log_dir is not None:
            os.makedirs(log_dir, exist_ok=True)
        venv = VecMonitor(venv, filename=None if log_dir is None else os.path.join(log_dir, "0"))
        return self._maybe_normalize(venv, eval_env=False)

    def _plain_envs(self) -> bool:
        """Whether the config asks for no env wrapper, VecEnv class or frame stacking of its own."""
        wrapped = self.env_wrapper is not None or self.vec_env_wrapper is not None or self.frame_stack is not None
        return not wrapped and self.vec_env_class is DummyVecEnv and not self.vec_env_kwargs

    def _escort_vec_env(self, n_envs: int, eval_env: bool, no_log: bool) -> VecEnv:
        """The escort env's batched VecEnv (``envs.escort.EscortVecEnv``: the same trajectories as rl_zoo3's
        ``make_vec_env`` of team views, stepped in one compiled call), under ``VecMonitor``.

        :param n_envs: env copies
        :param eval_env: an evaluation env (its own kwargs, no monitor file)
        :param no_log: do not write ``monitor.csv``
        :return: the VecEnv
        """
        from envs.escort import EscortVecEnv

        kwargs = self.eval_env_kwargs if eval_env else self.env_kwargs
        log_dir = None if eval_env or no_log else self.save_path
        if log_dir is not None:
            os.makedirs(log_dir, exist_ok=True)
        venv = EscortVecEnv(n_envs, seed=self.seed, **(kwargs or {}))
        venv = VecMonitor(venv, filename=None if log_dir is None else os.path.join(log_dir, "0"), **self.monitor_kwargs)
        return self._maybe_normalize(venv, eval_env)

    def hyperparameters_optimization(self) -> None:
        """rl_zoo3's ``-optimize``, after making sure an RDB storage has its tables (see :func:`prepare_rdb_storage`)."""
        if self.storage is not None and not self.storage.endswith(".log"):
            prepare_rdb_storage(self.storage)
        super().hyperparameters_optimization()


def prepare_rdb_storage(url: str, attempts: int = 5) -> None:
    """Create Optuna's tables in an RDB storage, retrying when another worker creates them at the same moment.

    Workers started together on an empty database race on the schema (seen with ``sqlite:///``: "table studies
    already exists", or a duplicate alembic version row, in one of two workers); once the tables exist, joining
    the study is safe.

    :param url: the RDB URL (``sqlite:///…``, ``postgresql://…``)
    :param attempts: tries before the error is passed on
    """
    import sqlalchemy.exc

    for attempt in range(attempts):
        try:
            optuna.storages.RDBStorage(url)
            return
        except (sqlalchemy.exc.OperationalError, sqlalchemy.exc.IntegrityError):
            if attempt == attempts - 1:
                raise
            time.sleep(0.2 * (attempt + 1))


def build_model(
    algo: str,
    env_id: str,
    config: str | Path | None = None,
    n_envs: int | None = None,
    hyperparams: dict[str, Any] | None = None,
    seed: int = 0,
) -> BaseAlgorithm:
    """Build the model of one config entry the way ``python -m sb3_ma2dbt.train`` does, without training.

    :param algo: the RL Zoo name (registered)
    :param env_id: the entry's env id
    :param config: the config file (None: ``zoo_configs/<algo>.yml``)
    :param n_envs: override the entry's ``n_envs`` (None: keep it)
    :param hyperparams: overrides, like ``-params``
    :param seed: the model's seed
    :return: the model (its env attached)
    """
    register()
    check_algorithm(algo)
    manager = ZooExperimentManager(
        argparse.Namespace(),
        algo,
        env_id,
        log_folder=os.devnull,
        hyperparams=hyperparams,
        config=None if config is None else str(config),
        log_interval=-1,
        verbose=0,
        seed=seed,
    )
    entry, _ = manager.read_hyperparameters()
    entry, manager.env_wrapper, _, manager.vec_env_wrapper = manager._preprocess_hyperparams(entry)
    env = manager.create_envs(n_envs or manager.n_envs, no_log=True)
    return zoo_utils.ALGOS[algo](env=env, seed=seed, verbose=0, device="cpu", **entry)


# ---------------------------------------------------------------------------------------------- saved runs
def find_model(
    folder: str | Path,
    algo: str,
    env_id: str,
    exp_id: int = 0,
    load_best: bool = False,
    load_checkpoint: int | None = None,
) -> tuple[str, str]:
    """The zip of a training run, ``<folder>/<algo>/<env>_<exp_id>/<env>.zip`` (rl_zoo3's layout).

    :param folder: the log folder (``-f``)
    :param algo: the RL Zoo name
    :param env_id: the env id
    :param exp_id: the run number (0: the latest)
    :param load_best: the ``best_model.zip`` of the evaluation callback instead
    :param load_checkpoint: the checkpoint ``rl_model_<N>_steps.zip`` instead
    :return: ``(model path, run folder)``
    """
    env_name = EnvironmentName(env_id)
    runs = Path(folder) / algo
    if exp_id == 0:
        exp_id = zoo_utils.get_latest_run_id(str(runs), env_name)
        if exp_id == 0:
            raise ZooInputError(
                f"no run of {algo} on {env_id} in {runs}/ (no {env_id}_<n>/ folder); train one with python -m sb3_ma2dbt.train"
            )
    run = runs / f"{env_id}_{exp_id}"
    if not run.is_dir():
        raise ZooInputError(f"no run {run}/ (runs of {algo} on {env_id}: {sorted(p.name for p in runs.glob(env_id + '_*'))})")
    if load_best:
        path = run / "best_model.zip"
    elif load_checkpoint is not None:
        path = run / f"rl_model_{load_checkpoint}_steps.zip"
    else:
        path = run / f"{env_id}.zip"
    if not path.is_file():
        raise ZooInputError(f"run {run}/ has no model {path.name}")
    return str(path), str(run)


def saved_env_kwargs(run: str | Path, env_id: str) -> dict[str, Any]:
    """The env kwargs a run was trained with: its ``config.yml`` entry, replaced by ``--env-kwargs`` of ``args.yml``.

    :param run: the run folder (``<folder>/<algo>/<env>_<n>``)
    :param env_id: the env id
    :return: the keyword arguments (empty when the run records none)
    """
    stats = Path(run) / env_id
    hyperparams, _ = zoo_utils.get_saved_hyperparams(str(stats))
    env_kwargs = dict(hyperparams.get("env_kwargs") or {})
    args_file = stats / "args.yml"
    if args_file.is_file():
        # rl_zoo3 writes args.yml with python tags (an OrderedDict); it reads them back the same way in enjoy.
        with open(args_file) as f:
            args = yaml.load(f, Loader=yaml.UnsafeLoader)
        if args.get("env_kwargs") is not None:
            env_kwargs = dict(args["env_kwargs"])
    return env_kwargs


# ---------------------------------------------------------------------------------------------- command lines
@contextlib.contextmanager
def _patched(target: Any, name: str, value: Any) -> Iterator[None]:
    """Set ``target.name = value`` for the duration of the block.

    :param target: a module or object
    :param name: the attribute
    :param value: its temporary value
    """
    before = getattr(target, name)
    setattr(target, name, value)
    try:
        yield
    finally:
        setattr(target, name, before)


def _one_line(error: BaseException) -> str:
    """``"Type: message"`` on one line.

    :param error: the exception
    :return: the line
    """
    message = " ".join(str(error).split()) or "(no message)"
    # rl_zoo3 and our algorithms say what is wrong in ValueError / AssertionError messages; other types name themselves.
    return message if type(error) in (ZooInputError, ValueError, AssertionError) else f"{type(error).__name__}: {message}"


#: Exceptions that a bad input raises (bugs raise them too: ``SB3_MA2DBT_TRACEBACK=1`` shows the traceback).
INPUT_ERRORS = (
    ValueError,
    TypeError,
    KeyError,
    AssertionError,
    OSError,
    ImportError,
    gym.error.Error,
    optuna.exceptions.OptunaError,
)


def report_errors(prog: str, function: Callable[[], Any]) -> Any:
    """Run ``function``; a bad input becomes one line ``"<prog>: error: …"`` on stderr and exit status 1.

    :param prog: the program name for the message
    :param function: what to run
    :return: what ``function`` returns
    """
    try:
        return function()
    except INPUT_ERRORS as error:
        if os.environ.get(TRACEBACK_VARIABLE):
            raise
        print(f"{prog}: error: {_one_line(error)}", file=sys.stderr)
        raise SystemExit(1) from None


#: Spellings of one rl_zoo3 flag (``-f`` is ``--log-folder`` in train, ``--folder`` in enjoy).
_ALIASES = {"-f": ("-f", "--folder", "--log-folder")}


def run_zoo_command(
    prog: str, command: Callable[[], Any], argv: Sequence[str], defaults: dict[str, str], train: bool = False
) -> None:
    """Run an rl_zoo3 command (``rl_zoo3.train.train``, ``rl_zoo3.enjoy.enjoy``) with our algorithms registered.

    :param prog: program name for messages and ``sys.argv[0]``
    :param command: the rl_zoo3 function (it parses ``sys.argv``)
    :param argv: the arguments
    :param defaults: flag → value added when the flag is absent (``{"--algo": "ma2dbt", ...}``)
    :param train: use :class:`ZooExperimentManager` (``rl_zoo3.train``'s experiment manager)
    """
    register()
    peek = argparse.ArgumentParser(add_help=False)
    for flag in {"--algo", "--env", *defaults}:
        peek.add_argument(*_ALIASES.get(flag, (flag,)), dest=flag)
    given = vars(peek.parse_known_args(argv)[0])
    argv = list(argv)
    for flag, value in defaults.items():
        if given.get(flag) is None and "-h" not in argv and "--help" not in argv:
            argv += [flag, value]
            given[flag] = value

    def run() -> None:
        if given["--algo"] is not None:
            check_algorithm(given["--algo"])
        if given["--env"] is not None:
            check_env_id(given["--env"])
        with contextlib.ExitStack() as stack:
            stack.enter_context(_patched(sys, "argv", [prog, *argv]))
            if train:
                import rl_zoo3.train

                stack.enter_context(_patched(rl_zoo3.train, "ExperimentManager", ZooExperimentManager))
            command()

    report_errors(prog, run)


# ---------------------------------------------------------------------------------------------- tuning samplers
_ACTIVATIONS: dict[str, type[nn.Module]] = {"tanh": nn.Tanh, "relu": nn.ReLU}
_MLP_SIZES: dict[str, list[int]] = {"small": [64, 64], "medium": [128, 128], "large": [256, 256]}
#: Sampled names that belong in the transformer policy's ``policy_kwargs``.
_TRANSFORMER_POLICY_KEYS = ("block", "d_model", "n_blocks", "n_head", "decision_order")


def _convert_common(sampled: dict[str, Any]) -> dict[str, Any]:
    """``one_minus_*`` → γ / λ and ``*_pow`` → powers of two (the RL Zoo's conventions).

    :param sampled: a trial's parameters
    :return: a copy with the converted values
    """
    hyperparams = dict(sampled)
    for name in ("gamma", "gae_lambda"):
        if f"one_minus_{name}" in hyperparams:
            hyperparams[name] = 1.0 - hyperparams.pop(f"one_minus_{name}")
    for name in ("batch_size", "n_steps"):
        if f"{name}_pow" in hyperparams:
            hyperparams[name] = 2 ** int(hyperparams.pop(f"{name}_pow"))
    return hyperparams


def convert_transformer_params(sampled: dict[str, Any]) -> dict[str, Any]:
    """A trial of :func:`make_transformer_sampler` → hyperparameters of MA2DBT / MA2DT / MA2T / MAT.

    :param sampled: the trial's parameters
    :return: constructor arguments (the policy's in ``policy_kwargs``)
    """
    hyperparams = _convert_common(sampled)
    policy_kwargs = {key: hyperparams.pop(key) for key in _TRANSFORMER_POLICY_KEYS if key in hyperparams}
    if policy_kwargs:
        hyperparams["policy_kwargs"] = policy_kwargs
    return hyperparams


def _sample_team_ppo(trial: optuna.Trial, n_envs: int) -> dict[str, Any]:
    """The PPO part shared by the team samplers (rollout, minibatch, γ, λ, lr, ε, epochs, entropy, clipping).

    :param trial: the Optuna trial
    :param n_envs: parallel envs (a minibatch never exceeds one rollout)
    :return: raw trial parameters
    """
    n_steps_pow = trial.suggest_int("n_steps_pow", 5, 10)
    batch_size_pow = trial.suggest_int("batch_size_pow", 5, 9)
    # Keep a minibatch within one rollout (n_steps · n_envs team-steps).
    max_pow = (2**n_steps_pow * max(1, n_envs)).bit_length() - 1
    params = {
        "n_steps_pow": n_steps_pow,
        "batch_size_pow": min(batch_size_pow, max_pow),
        "one_minus_gamma": trial.suggest_float("one_minus_gamma", 5e-4, 0.05, log=True),
        "one_minus_gae_lambda": trial.suggest_float("one_minus_gae_lambda", 1e-3, 0.2, log=True),
        "learning_rate": trial.suggest_float("learning_rate", 1e-5, 3e-3, log=True),
        "clip_range": trial.suggest_categorical("clip_range", [0.05, 0.1, 0.2, 0.3]),
        "n_epochs": trial.suggest_categorical("n_epochs", [3, 5, 10, 15]),
        "ent_coef": trial.suggest_float("ent_coef", 1e-5, 0.05, log=True),
        "max_grad_norm": trial.suggest_categorical("max_grad_norm", [0.5, 1.0, 5.0, 10.0]),
    }
    trial.set_user_attr("n_steps", 2**n_steps_pow)
    trial.set_user_attr("batch_size", 2 ** params["batch_size_pow"])
    trial.set_user_attr("gamma", 1.0 - params["one_minus_gamma"])
    return params


def make_transformer_sampler(
    tune_baseline: bool, tune_block: bool, tune_order: bool
) -> Callable[[optuna.Trial, int, int, dict[str, Any]], dict[str, Any]]:
    """A ``-optimize`` sampler of the transformer algorithms' own hyperparameters.

    Always: the PPO part (rollout length, minibatch, γ, λ, actor lr, ε, epochs, entropy, gradient clipping),
    the width ``d_model`` (32/64/128), ``n_blocks`` (1–3) and ``n_head`` (1/2/4, vanilla blocks). MA2DBT also
    tunes the ``baseline`` (every form of ``BASELINES``), the ``critic_learning_rate``, the ``block`` (DeLighT
    or vanilla) and the ``decision_order`` (agent or action priority); a preset keeps what defines its row.

    :param tune_baseline: sample the advantage baseline and the critic's learning rate
    :param tune_block: sample the block type
    :param tune_order: sample the decision order (meaningless for MAT's one token per agent)
    :return: ``sampler(trial, n_actions, n_envs, additional_args) -> hyperparameters``
    """
    from sb3_ma2dbt.ma2dbt.baselines import BASELINES
    from sb3_ma2dbt.ma2dbt.policies import DECISION_ORDERS

    def sample(trial: optuna.Trial, n_actions: int, n_envs: int, additional_args: dict[str, Any]) -> dict[str, Any]:
        params = _sample_team_ppo(trial, n_envs)
        params["d_model"] = trial.suggest_categorical("d_model", [32, 64, 128])
        params["n_blocks"] = trial.suggest_int("n_blocks", 1, 3)
        params["n_head"] = trial.suggest_categorical("n_head", [1, 2, 4])
        if tune_baseline:
            params["baseline"] = trial.suggest_categorical("baseline", list(BASELINES))
            params["critic_learning_rate"] = trial.suggest_float("critic_learning_rate", 1e-5, 1e-3, log=True)
        if tune_block:
            params["block"] = trial.suggest_categorical("block", ["delight", "vanilla"])
        if tune_order:
            params["decision_order"] = trial.suggest_categorical("decision_order", list(DECISION_ORDERS))
        return convert_transformer_params(params)

    return sample


def convert_mappo_params(sampled: dict[str, Any]) -> dict[str, Any]:
    """A trial of :func:`sample_mappo_params` → MAPPO's hyperparameters.

    :param sampled: the trial's parameters
    :return: constructor arguments
    """
    hyperparams = _convert_common(sampled)
    policy_kwargs: dict[str, Any] = {}
    if "net_arch" in hyperparams:
        policy_kwargs["net_arch"] = list(_MLP_SIZES[hyperparams.pop("net_arch")])
    if "activation_fn" in hyperparams:
        policy_kwargs["activation_fn"] = _ACTIVATIONS[hyperparams.pop("activation_fn")]
    if policy_kwargs:
        hyperparams["policy_kwargs"] = policy_kwargs
    return hyperparams


def sample_mappo_params(trial: optuna.Trial, n_actions: int, n_envs: int, additional_args: dict[str, Any]) -> dict[str, Any]:
    """``-optimize`` sampler of MAPPO: the PPO part, the value-clip range, the MLP sizes and activation.

    :param trial: the Optuna trial
    :param n_actions: unused (continuous actions only)
    :param n_envs: parallel envs
    :param additional_args: unused
    :return: hyperparameters
    """
    params = _sample_team_ppo(trial, n_envs)
    params["clip_range_vf"] = trial.suggest_categorical("clip_range_vf", [0.1, 0.2, 0.5])
    params["net_arch"] = trial.suggest_categorical("net_arch", list(_MLP_SIZES))
    params["activation_fn"] = trial.suggest_categorical("activation_fn", list(_ACTIVATIONS))
    return convert_mappo_params(params)


def convert_maddpg_params(sampled: dict[str, Any]) -> dict[str, Any]:
    """A trial of :func:`sample_maddpg_params` → MADDPG's hyperparameters.

    :param sampled: the trial's parameters
    :return: constructor arguments
    """
    hyperparams = _convert_common(sampled)
    policy_kwargs: dict[str, Any] = {}
    if "net_arch" in hyperparams:
        policy_kwargs["net_arch"] = list(_MLP_SIZES[hyperparams.pop("net_arch")])
    if "gumbel_tau" in hyperparams:
        policy_kwargs["gumbel_tau"] = hyperparams.pop("gumbel_tau")
    if policy_kwargs:
        hyperparams["policy_kwargs"] = policy_kwargs
    return hyperparams


def sample_maddpg_params(trial: optuna.Trial, n_actions: int, n_envs: int, additional_args: dict[str, Any]) -> dict[str, Any]:
    """``-optimize`` sampler of MADDPG: lr, minibatch, τ, γ, update frequency, MLP sizes, Gumbel temperature.

    :param trial: the Optuna trial
    :param n_actions: unused
    :param n_envs: unused
    :param additional_args: unused
    :return: hyperparameters
    """
    params = {
        "learning_rate": trial.suggest_float("learning_rate", 1e-4, 1e-2, log=True),
        "batch_size_pow": trial.suggest_int("batch_size_pow", 7, 10),
        "tau": trial.suggest_float("tau", 1e-3, 0.05, log=True),
        "one_minus_gamma": trial.suggest_float("one_minus_gamma", 5e-3, 0.1, log=True),
        "train_freq": trial.suggest_categorical("train_freq", [1, 10, 50, 100]),
        "max_grad_norm": trial.suggest_categorical("max_grad_norm", [0.5, 1.0, 5.0]),
        "net_arch": trial.suggest_categorical("net_arch", list(_MLP_SIZES)),
        "gumbel_tau": trial.suggest_categorical("gumbel_tau", [0.5, 1.0, 2.0]),
    }
    return convert_maddpg_params(params)


#: ``-optimize`` sampler of MA2DBT: the PPO part, the width and depth, the baseline, the block and the order.
sample_ma2dbt_params = make_transformer_sampler(tune_baseline=True, tune_block=True, tune_order=True)
#: ``-optimize`` sampler of MA2DT and MA2T (a preset keeps the baseline and the block that define its row).
sample_ma2dt_params = make_transformer_sampler(tune_baseline=False, tune_block=False, tune_order=True)
#: ``-optimize`` sampler of MAT (one token per agent: no decision order to tune).
sample_mat_params = make_transformer_sampler(tune_baseline=False, tune_block=False, tune_order=False)

#: ``-optimize`` sampler of each algorithm, as :mod:`sb3_ma2dbt.registry` names it (IPPO: the RL Zoo's PPO sampler).
SAMPLERS: dict[str, Callable[..., dict[str, Any]]] = {
    name: registry.resolve(entry.sampler) for name, entry in registry.ALGORITHMS.items()
}

#: Trial parameters → hyperparameters, for ``--trial-id`` (the inverse direction of each sampler's output).
CONVERTERS: dict[str, Callable[[dict[str, Any]], dict[str, Any]]] = {
    name: registry.resolve(entry.converter) for name, entry in registry.ALGORITHMS.items()
}
