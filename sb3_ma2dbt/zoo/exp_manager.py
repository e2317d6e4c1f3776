"""rl_zoo3's ``ExperimentManager`` for this package's algorithms (:class:`ZooExperimentManager`, see
:mod:`sb3_ma2dbt.zoo`), the model of one config entry without training (:func:`build_model`) and a race-free
Optuna RDB storage (:func:`prepare_rdb_storage`)."""

from __future__ import annotations

import argparse
import os
import time
from collections import OrderedDict
from pathlib import Path
from typing import Any

import gymnasium as gym
import optuna
from rl_zoo3 import utils as zoo_utils
from rl_zoo3.exp_manager import ExperimentManager
from stable_baselines3.common.base_class import BaseAlgorithm
from stable_baselines3.common.vec_env import DummyVecEnv, SubprocVecEnv, VecEnv, VecMonitor

from sb3_ma2dbt.zoo.config_checks import check_hyperparameters, check_policy_kwargs
from sb3_ma2dbt.zoo.errors import ZooInputError
from sb3_ma2dbt.zoo.registration import ALGORITHMS, check_algorithm, config_path, register

__all__ = ["ESCORT_ID", "ZooExperimentManager", "build_model", "prepare_rdb_storage"]

#: The env whose training and evaluation envs are the batched ``envs.escort.EscortVecEnv``.
ESCORT_ID = "EscortEnv-v0"


class ZooExperimentManager(ExperimentManager):
    """rl_zoo3's ``ExperimentManager`` for this package's algorithms (its four changes: :mod:`sb3_ma2dbt.zoo`).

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
