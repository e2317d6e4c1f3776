"""Saved training runs in rl_zoo3's layout, ``<folder>/<algo>/<env>_<n>/``: their model zips and env kwargs."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import yaml
from huggingface_sb3 import EnvironmentName
from rl_zoo3 import utils as zoo_utils

from sb3_ma2dbt.zoo.errors import ZooInputError

__all__ = ["find_model", "saved_env_kwargs"]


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
