"""One run of a grid: build from the zoo config, train with a learning curve, evaluate, write atomically.

A run is the pure function of its :class:`RunTask` (same task, same files on CPU, but for the timings): the
model is built by :func:`sb3_ma2dbt.zoo.build_model` from ``zoo_configs/<algo>.yml`` with the spec's
overrides and seeded with the training seed (its env copies get ``seed``, ``seed + 1``, …); it trains for the
run's team-steps, evaluated every ``eval_every`` team-steps on ``curve_episodes`` held-out episodes
(:class:`LearningCurve`); then :func:`sb3_ma2dbt.evaluate.evaluate_actor` plays ``eval_episodes`` episodes on
the evaluation seeds ``1_000_000 + i`` with the env's action masks (whenever the model's ``predict`` takes
them) and records every column of the paper's Table 1 that the env reports.

The files of ``<algo>/<env>/seed_<seed>/``: ``model.zip``, ``curve.json`` and ``curve.csv`` (the learning
curve), then ``result.json`` (the final evaluation, the seeds, the settings, the versions), written last. A
run is written into a hidden sibling ``.seed_<seed>.tmp-<pid>-<id>/`` and renamed into place only when
complete, so a run is finished exactly when ``seed_<seed>/result.json`` exists and a killed run leaves
nothing but a hidden folder, which the next start removes (:func:`clean_stale`).
"""

from __future__ import annotations

import contextlib
import csv
import io
import json
import os
import shutil
import tempfile
import time
import uuid
from collections.abc import Sequence
from dataclasses import asdict, dataclass
from functools import cache
from pathlib import Path
from typing import TYPE_CHECKING, Any

import gymnasium as gym
import torch as th
import yaml
from gymnasium import spaces
from stable_baselines3.common.callbacks import BaseCallback

from sb3_ma2dbt import registry
from sb3_ma2dbt.common.evaluation import preserved_rng
from sb3_ma2dbt.common.save_util import TMP_MARK as _TMP_MARK
from sb3_ma2dbt.common.save_util import write_atomic
from sb3_ma2dbt.evaluate import EpisodeResult, ModelActor, PolicyResult, evaluate_actor
from sb3_ma2dbt.info import system_info
from sb3_ma2dbt.zoo import CONFIG_DIR, ZooInputError, build_model, check_hyperparameters, check_policy_kwargs, register

if TYPE_CHECKING:
    from sb3_ma2dbt.experiments.spec import AlgoSpec, EnvSpec, ExperimentSpec

__all__ = [
    "CURVE_CSV",
    "CURVE_JSON",
    "MODEL",
    "RESULT",
    "LearningCurve",
    "RunTask",
    "check_cell",
    "clean_stale",
    "commit",
    "config_file",
    "finished_results",
    "make_tasks",
    "preserved_rng",
    "read_files",
    "run_in_place",
    "run_to_files",
    "train_and_evaluate",
    "write_atomic",
    "write_summary",
]

RESULT = "result.json"
CURVE_JSON = "curve.json"
CURVE_CSV = "curve.csv"
MODEL = "model.zip"
SUMMARY = "summary.csv"
#: Action spaces SB3's PPO takes (its ``supported_action_spaces``).
_PPO_SPACES = (spaces.Box, spaces.Discrete, spaces.MultiDiscrete, spaces.MultiBinary)


@dataclass(frozen=True)
class RunTask:
    """Everything one run needs (picklable: it travels to worker processes and Ray tasks).

    :param experiment: the spec's name
    :param algo_label: the algorithm row's label (its folder)
    :param algo: the registered name
    :param env_label: the env column's label (its folder)
    :param env_id: the gymnasium id
    :param env_kwargs: the env kwargs of training and evaluation (the config entry's, updated by the spec's)
    :param seed: the training seed
    :param team_steps: team-steps of training (the budget × scale)
    :param eval_every: team-steps between learning-curve points
    :param eval_seeds: env seeds of the final evaluation
    :param curve_seeds: env seeds of each learning-curve point
    :param deterministic: most likely actions in the evaluations
    :param hyperparams: overrides passed to :func:`~sb3_ma2dbt.zoo.build_model` (``env_kwargs`` included)
    :param config: the zoo config file
    :param n_envs: env copies of training (their seeds are ``seed`` … ``seed + n_envs - 1``)
    :param unit: the algorithm's timesteps per team-step (IPPO: the number of agents; else 1)
    :param spec_budget: the spec's budget before ``--scale``
    :param scale: the ``--scale`` of this grid
    """

    experiment: str
    algo_label: str
    algo: str
    env_label: str
    env_id: str
    env_kwargs: dict[str, Any]
    seed: int
    team_steps: int
    eval_every: int
    eval_seeds: tuple[int, ...]
    curve_seeds: tuple[int, ...]
    deterministic: bool
    hyperparams: dict[str, Any]
    config: str
    n_envs: int
    unit: int
    spec_budget: int
    scale: float

    @property
    def relpath(self) -> Path:
        """``<algo label>/<env label>/seed_<seed>`` under the grid's folder."""
        return Path(self.algo_label, self.env_label, f"seed_{self.seed}")

    @property
    def training_env_seeds(self) -> list[int]:
        """The seeds of the training env copies."""
        return list(range(self.seed, self.seed + self.n_envs))


# ---------------------------------------------------------------------------------------------- checks and tasks
def config_file(algo: str) -> Path:
    """The zoo config of an algorithm a spec may name (SB3's ``ppo`` included).

    :param algo: the name
    :return: ``zoo_configs/<algo>.yml``
    """
    return CONFIG_DIR / f"{algo}.yml"


@cache
def _config_entries(path: str) -> dict[str, Any]:
    with open(path) as f:
        return yaml.safe_load(f) or {}


@cache
def _env_facts(env_id: str, kwargs_json: str) -> tuple[int, spaces.Space]:
    """``(n_agents, action space)`` of the team view, building it once (a bad kwarg raises here)."""
    env = gym.make(env_id, **json.loads(kwargs_json))
    try:
        shape = env.observation_space.shape or (1,)
        return (int(shape[0]) if len(shape) == 2 else 1), env.action_space
    finally:
        env.close()


def _cell_settings(algo: AlgoSpec, env: EnvSpec) -> tuple[Path, dict[str, Any], dict[str, Any]]:
    """``(config file, its entry for the env, the merged env kwargs)``; raises SpecError when there is no entry."""
    from sb3_ma2dbt.experiments.spec import SpecError

    path = config_file(algo.algo)
    entries = _config_entries(str(path)) if path.is_file() else {}
    if env.id not in entries:
        raise SpecError(f"{algo.label} cannot run on {env.id}: {path} has no entry for it")
    entry = dict(entries[env.id])
    return path, entry, {**(entry.get("env_kwargs") or {}), **env.kwargs}


def check_cell(spec: ExperimentSpec, algo: AlgoSpec, env: EnvSpec) -> None:
    """Check one (algorithm, env) cell as :func:`make_tasks` will build it.

    :param spec: the spec
    :param algo: the algorithm row
    :param env: the env column
    :raises SpecError: naming the spec, the cell and the problem
    """
    from sb3_ma2dbt.experiments.spec import EVAL_SEED_OFFSET, SpecError, _NOT_OVERRIDES

    where = f"{spec.path}: {algo.label} on {env.label}"
    try:
        _, entry, env_kwargs = _cell_settings(algo, env)
    except SpecError as error:
        raise SpecError(f"{spec.path}: {error}") from None
    register()
    cls = _algorithm_class(algo.algo)
    for key in algo.hyperparams:
        if key in _NOT_OVERRIDES:
            raise SpecError(f"{where}: hyperparams may not set {key!r}; it comes from {_NOT_OVERRIDES[key]}")
    try:
        check_hyperparameters(algo.algo, cls, algo.hyperparams, f"{where}: hyperparams")
        if "policy_kwargs" in algo.hyperparams:
            if not isinstance(algo.hyperparams["policy_kwargs"], dict):
                raise ZooInputError(f"{where}: hyperparams.policy_kwargs must be a mapping in a spec")
            policy = algo.hyperparams.get("policy", entry.get("policy", "MlpPolicy"))
            check_policy_kwargs(cls, {"policy": policy, "policy_kwargs": algo.hyperparams["policy_kwargs"]}, where)
    except ZooInputError as error:
        raise SpecError(str(error)) from None
    try:
        _, action_space = _env_facts(env.id, json.dumps(env_kwargs, sort_keys=True))
    except Exception as error:  # any failure to build the env is the spec's kwargs' fault, reported as one line
        message = " ".join(str(error).split())
        raise SpecError(
            f"{where}: {env.id} with kwargs {env_kwargs} does not build ({type(error).__name__}: {message})"
        ) from None
    if algo.algo == "ppo" and not isinstance(action_space, _PPO_SPACES):
        raise SpecError(f"{where}: SB3's PPO does not apply to {env.id}'s action space {action_space}")
    n_envs = int(algo.hyperparams.get("n_envs", entry.get("n_envs", 1)))
    if max(spec.seeds) + n_envs > EVAL_SEED_OFFSET:
        raise SpecError(
            f"{where}: seed {max(spec.seeds)} with {n_envs} env copies reaches the evaluation seeds ≥ {EVAL_SEED_OFFSET}"
        )


def _algorithm_class(algo: str) -> type:
    from rl_zoo3 import utils as zoo_utils

    return zoo_utils.ALGOS[algo]


def make_tasks(spec: ExperimentSpec, scale: float = 1.0) -> list[RunTask]:
    """Every run of a checked spec, in spec order (algorithm, env, seed).

    :param spec: the spec (from :func:`~sb3_ma2dbt.experiments.spec.load_spec`)
    :param scale: multiplies every budget and ``eval_every`` (so each learning curve keeps its points)
    :return: the tasks
    """
    from sb3_ma2dbt.experiments.spec import evaluation_seeds

    eval_seeds = tuple(evaluation_seeds(spec.eval_episodes))
    curve_seeds = tuple(evaluation_seeds(spec.curve_episodes))
    tasks = []
    for algo, env in spec.cells():
        path, entry, env_kwargs = _cell_settings(algo, env)
        n_agents, _ = _env_facts(env.id, json.dumps(env_kwargs, sort_keys=True))
        budget = env.budget or spec.budget
        team_steps = max(1, round(budget * scale))
        eval_every = max(1, round(spec.eval_every * scale * budget / spec.budget))
        unit = 1 if algo.algo not in registry.ALGORITHMS or registry.algorithm(algo.algo).team_view else n_agents
        for seed in spec.seeds:
            tasks.append(
                RunTask(
                    experiment=spec.name,
                    algo_label=algo.label,
                    algo=algo.algo,
                    env_label=env.label,
                    env_id=env.id,
                    env_kwargs=env_kwargs,
                    seed=seed,
                    team_steps=team_steps,
                    eval_every=eval_every,
                    eval_seeds=eval_seeds,
                    curve_seeds=curve_seeds,
                    deterministic=spec.deterministic,
                    hyperparams={**algo.hyperparams, "env_kwargs": env_kwargs},
                    config=str(path),
                    n_envs=int(algo.hyperparams.get("n_envs", entry.get("n_envs", 1))),
                    unit=unit,
                    spec_budget=budget,
                    scale=scale,
                )
            )
    return tasks


# ---------------------------------------------------------------------------------------------- evaluation
def _evaluate(model: Any, env: gym.Env, seeds: Sequence[int], deterministic: bool) -> tuple[list[EpisodeResult], bool]:
    """Episodes on ``seeds`` with the env's masks where the model takes them; ``(episodes, masked)``."""
    actor = ModelActor(model, deterministic=deterministic)
    with preserved_rng():
        episodes = evaluate_actor(actor, env, seeds)
    return episodes, bool(actor.takes_masks and getattr(env.unwrapped, "provides_action_masks", False))


def _summary(episodes: list[EpisodeResult]) -> dict[str, dict[str, float]]:
    return PolicyResult("", "", None, {}, episodes).summary()


class LearningCurve(BaseCallback):
    """Evaluate the model every ``every`` team-steps (and before and after training) on held-out seeds.

    :param eval_env: the team view to evaluate on (its own env, never a training copy)
    :param seeds: the env seeds of each point's episodes
    :param every: team-steps between points
    :param unit: the model's timesteps per team-step (IPPO: agents)
    :param deterministic: most likely actions
    """

    def __init__(self, eval_env: gym.Env, seeds: Sequence[int], every: int, unit: int = 1, deterministic: bool = True) -> None:
        super().__init__(verbose=0)
        self.eval_env = eval_env
        self.seeds = list(seeds)
        self.every = every
        self.unit = unit
        self.deterministic = deterministic
        self.points: list[dict[str, Any]] = []
        self.masked = False
        self._next = 0

    def _team_steps(self) -> int:
        return self.num_timesteps // self.unit

    def _record(self) -> None:
        episodes, self.masked = _evaluate(self.model, self.eval_env, self.seeds, self.deterministic)
        team_steps = self._team_steps()
        self.points.append(
            {
                "team_steps": team_steps,
                "episodes": len(episodes),
                "summary": _summary(episodes),
                "per_episode": [{"seed": e.seed, **e.values} for e in episodes],
            }
        )
        self._next = (team_steps // self.every + 1) * self.every

    def _on_training_start(self) -> None:
        self._record()

    def _on_step(self) -> bool:
        if self._team_steps() >= self._next:
            self._record()
        return True

    def _on_training_end(self) -> None:
        if self.points[-1]["team_steps"] < self._team_steps():
            self._record()


# ---------------------------------------------------------------------------------------------- files
def _write_curve(folder: Path, points: list[dict[str, Any]]) -> None:
    (folder / CURVE_JSON).write_text(json.dumps({"points": points}, indent=1) + "\n")
    columns = sorted({key for p in points for key in p["summary"]})
    with open(folder / CURVE_CSV, "w", newline="") as f:
        writer = csv.writer(f)
        writer.writerow(["team_steps", "episodes", *(f"{c}_{s}" for c in columns for s in ("mean", "std"))])
        for p in points:
            stats = [p["summary"].get(c, {}).get(s, "") for c in columns for s in ("mean", "std")]
            writer.writerow([p["team_steps"], p["episodes"], *stats])


def train_and_evaluate(task: RunTask, folder: Path) -> dict[str, Any]:
    """Train and evaluate one run, writing its files into ``folder`` (``result.json`` last).

    :param task: the run
    :param folder: an empty or missing folder
    :return: the content of ``result.json``
    """
    assert not set(task.training_env_seeds) & set(task.eval_seeds), "training and evaluation seeds overlap"
    assert not set(task.training_env_seeds) & set(task.curve_seeds), "training and learning-curve seeds overlap"
    th.set_num_threads(1)
    folder.mkdir(parents=True, exist_ok=True)
    start = time.perf_counter()
    with contextlib.redirect_stdout(io.StringIO()):  # rl_zoo3 prints the config entry
        model = build_model(task.algo, task.env_id, config=task.config, hyperparams=dict(task.hyperparams), seed=task.seed)
    eval_env = gym.make(task.env_id, **task.env_kwargs)
    curve = LearningCurve(eval_env, task.curve_seeds, task.eval_every, task.unit, task.deterministic)
    model.learn(task.team_steps * task.unit, callback=curve)
    train_seconds = time.perf_counter() - start
    model.save(folder / MODEL)
    _write_curve(folder, curve.points)
    start = time.perf_counter()
    episodes, masked = _evaluate(model, eval_env, task.eval_seeds, task.deterministic)
    eval_seconds = time.perf_counter() - start
    eval_env.close()
    model.get_env().close()
    result = {
        "experiment": task.experiment,
        "algo": task.algo_label,
        "algorithm": task.algo,
        "env": task.env_label,
        "env_id": task.env_id,
        "env_kwargs": task.env_kwargs,
        "seed": task.seed,
        "training_env_seeds": task.training_env_seeds,
        "evaluation_seeds": list(task.eval_seeds),
        "curve_seeds": list(task.curve_seeds),
        "deterministic": task.deterministic,
        "masked": masked,
        "budget": {
            "spec_team_steps": task.spec_budget,
            "scale": task.scale,
            "team_steps": task.team_steps,
            "trained_team_steps": model.num_timesteps // task.unit,
            "eval_every": task.eval_every,
        },
        "config": Path(task.config).name,
        "hyperparams": {k: v for k, v in task.hyperparams.items() if k != "env_kwargs"},
        "summary": _summary(episodes),
        "per_episode": [{"seed": e.seed, **e.values} for e in episodes],
        "train_seconds": train_seconds,
        "eval_seconds": eval_seconds,
        "torch_threads": th.get_num_threads(),
        "files": {"model": MODEL, "curve": CURVE_JSON},
        "system": system_info(),
        "task": asdict(task),
    }
    write_atomic(folder / RESULT, json.dumps(result, indent=1, default=str) + "\n")
    return result


def _staging(final: Path) -> Path:
    return final.with_name(f".{final.name}{_TMP_MARK}{os.getpid()}-{uuid.uuid4().hex[:8]}")


def commit(staged: Path, final: Path) -> bool:
    """Rename a complete staged run into place.

    :param staged: the hidden folder holding every file of the run, ``result.json`` included
    :param final: ``seed_<seed>/``
    :return: False when ``final`` was finished meanwhile (the staged copy is dropped)
    """
    if (final / RESULT).is_file():
        shutil.rmtree(staged)
        return False
    if final.exists():  # never made by a runner: a run folder without result.json is incomplete
        shutil.rmtree(final)
    os.replace(staged, final)
    return True


def run_in_place(task: RunTask, root: str) -> dict[str, Any]:
    """Run one task under the grid folder ``root`` (a local worker process): stage beside it, then rename.

    :param task: the run
    :param root: ``DIR/<name>``
    :return: its result (read back when it was finished already)
    """
    final = Path(root) / task.relpath
    if (final / RESULT).is_file():
        return json.loads((final / RESULT).read_text())
    final.parent.mkdir(parents=True, exist_ok=True)
    staged = _staging(final)
    try:
        result = train_and_evaluate(task, staged)
    except BaseException:
        shutil.rmtree(staged, ignore_errors=True)
        raise
    commit(staged, final)
    return result


def run_to_files(task: RunTask) -> dict[str, bytes]:
    """Run one task in a private temporary folder and return its files (a Ray task on any node).

    :param task: the run
    :return: file name → content
    """
    with tempfile.TemporaryDirectory(prefix="sb3_ma2dbt_run_") as tmp:
        folder = Path(tmp) / "run"
        train_and_evaluate(task, folder)
        return read_files(folder)


def read_files(folder: Path) -> dict[str, bytes]:
    """Every file of a run folder.

    :param folder: the folder
    :return: file name → content
    """
    return {p.name: p.read_bytes() for p in sorted(folder.iterdir()) if p.is_file()}


def write_files(root: Path, task: RunTask, files: dict[str, bytes]) -> bool:
    """Write the files of a run (from :func:`run_to_files`) into place atomically.

    :param root: ``DIR/<name>``
    :param task: the run
    :param files: file name → content (``result.json`` among them)
    :return: False when the run was finished meanwhile
    """
    final = root / task.relpath
    final.parent.mkdir(parents=True, exist_ok=True)
    staged = _staging(final)
    staged.mkdir()
    for name, content in files.items():
        if name != RESULT:
            (staged / name).write_bytes(content)
    write_atomic(staged / RESULT, files[RESULT].decode())  # last
    return commit(staged, final)


def clean_stale(root: Path) -> list[Path]:
    """Remove what killed runs left: hidden staging folders and files, and run folders without ``result.json``.

    Call it only while no runner works in ``root`` (the grid lock).

    :param root: ``DIR/<name>``
    :return: the removed paths
    """
    removed = []
    for path in [*root.glob(f".*{_TMP_MARK}*"), *root.glob(f"*/*/.*{_TMP_MARK}*"), *root.glob("*/*/seed_*")]:
        if path.name.startswith("seed_") and (path / RESULT).is_file():
            continue
        if path.is_dir():
            shutil.rmtree(path)
        else:
            path.unlink()
        removed.append(path)
    return removed


def finished_results(root: Path) -> list[dict[str, Any]]:
    """The ``result.json`` of every finished run under ``root``, in path order.

    :param root: ``DIR/<name>``
    :return: the results
    """
    return [json.loads(p.read_text()) for p in sorted(root.glob(f"*/*/seed_*/{RESULT}"))]


def write_summary(root: Path) -> Path:
    """Rebuild ``summary.csv`` (one row per finished run) from the ``result.json`` files, atomically.

    :param root: ``DIR/<name>``
    :return: the file
    """
    results = finished_results(root)
    columns: list[str] = []
    for result in results:
        columns += [key for key in result["summary"] if key not in columns]
    out = io.StringIO()
    writer = csv.writer(out)
    head = ["algo", "algorithm", "env", "env_id", "seed", "team_steps", "trained_team_steps", "episodes", "deterministic"]
    writer.writerow([*head, "masked", *(f"{c}_{s}" for c in columns for s in ("mean", "std")), "train_seconds"])
    for r in results:
        stats = [r["summary"].get(c, {}).get(s, "") for c in columns for s in ("mean", "std")]
        budget = r["budget"]
        row = [r["algo"], r["algorithm"], r["env"], r["env_id"], r["seed"], budget["team_steps"], budget["trained_team_steps"]]
        writer.writerow([*row, len(r["per_episode"]), r["deterministic"], r["masked"], *stats, f"{r['train_seconds']:.1f}"])
    path = root / SUMMARY
    write_atomic(path, out.getvalue())
    return path
