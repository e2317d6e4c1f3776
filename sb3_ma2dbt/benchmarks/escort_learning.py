"""``python -m sb3_ma2dbt.benchmarks.escort_learning``: MA2DBT's learning curves on the escort mission, per level.

For each complexity level of the escort env (``recon``, ``jam3``, ``jam6``, ``full``: thesis 6.3.2, see
``docs/escort_env.md``) and each training seed, MA2DBT trains for ``--budget`` team-steps on ``--n-envs``
copies (:class:`envs.escort.EscortVecEnv`, training seeds ``seed · 1000 + i``) and is evaluated every
``--eval-every`` team-steps on ``--eval-episodes`` episodes whose layouts come from evaluation seeds
``1_000_000 + j``, never used in training. Evaluation uses the env's action masks and reports both the
sampled policy (the one PPO trains) and the deterministic one (the most likely option per token). A uniformly
random policy (among the allowed options) and the scripted policy (``envs.escort.ScriptedPolicy``) play the
same evaluation episodes.

Hyperparameters are MA2DBT's constructor defaults unless ``--hyperparams key:value ...`` overrides them (the
page states what ran). Each (level, seed) run is a worker process with one torch thread (``--workers``) and
writes its final model ``<runs>/<level>/seed_<s>.zip`` and then ``<runs>/<level>/seed_<s>.json`` atomically
when it finishes, so an interrupted benchmark resumes where it stopped. SB3's training diagnostics of every
update (``train/approx_kl``, ``train/approx_kl_joint``, ``train/clip_fraction``, ``train/entropy_loss``, ...) go
to ``<runs>/<level>/seed_<s>_train/progress.csv``. The page (``docs/results/escort_learning.md``), its PNG per
level and the raw curves (``docs/results/escort_learning.json``) are rendered from those files
(``--render-only`` re-renders them). Seeds trained on other machines or in other sessions join a page with
``--records-from PAGE.json ...``: the earlier pages' records of this command's runs (their settings checked
against it) are written into the runs folder and count as finished, and the page names where each came from.

With ``--validation-episodes V``, every evaluation point also plays V episodes on *validation* seeds
``3_000_000 + j`` (disjoint from the training and the evaluation seeds), and the run keeps the point whose sampled
policy scores best there on the level's goal metric as ``<runs>/<level>/seed_<s>_best.zip``: the RL Zoo's
``best_model``, chosen without looking at the evaluation seeds. The page then reports, beside the final policy,
the chosen point's held-out evaluation (already on the curve), which is an unbiased estimate of the chosen
policy's score because the choice never saw those seeds. The validation episodes run in their own preserved
random state, so they do not change training: a run with them follows the same trajectory as one without.

With ``--curriculum STAGE ...`` (issue 14 item 3) a run trains through the escort levels in one action space
(:mod:`sb3_ma2dbt.common.curriculum`: every level seen through the full mission's sub-actions, the ones it does not
use masked), moving on after a stage's ``max_steps`` or once the rolling mean of a training-episode metric reaches
its ``threshold``; each stage is ``level[:key=value,...]`` with the keys of
:class:`~sb3_ma2dbt.common.curriculum.Stage` (``max_steps``, ``threshold``, ``metric``, ``window``, ``min_steps``),
e.g. ``--levels full --curriculum recon:max_steps=200000 jam3:max_steps=200000 jam6:max_steps=200000 full``. The
run is evaluated on the level of ``--levels`` (which must be the last stage's) all along, so its curve compares
with a run trained on that level alone at the same budget; each curve row names the level being trained, and an
interrupted run resumes in the stage it was in (the rolling mean of a threshold starts afresh).

Goals (issue 14, ≥ 3 seeds, held-out seeds): recon success ≥ 0.8 within 300k team-steps; jam3 and jam6
completion ≥ 80% of the scripted policy's; full completion ≥ 0.35 (the thesis' MA2DBT) at ≤ 2M team-steps.
"""

from __future__ import annotations

import argparse
import ast
import concurrent.futures as futures
import datetime
import json
import os
import pathlib
import platform
import shlex
import sys
import time
from collections import deque
from typing import Any

import numpy as np

from sb3_ma2dbt.common.save_util import write_atomic
from sb3_ma2dbt.common.schedules import LinearSchedule
from sb3_ma2dbt.common.workers import worker_pool

LEVELS = ("recon", "jam3", "jam6", "full")
#: First evaluation seed; training seeds are ``seed * 1000 + i`` (i < n_envs ≤ 1000), far below it.
EVAL_SEED = 1_000_000
#: First validation seed (``--validation-episodes``): beyond the evaluation seeds and the trained agents' 2,000,000.
VALIDATION_SEED = 3_000_000
#: Every metric recorded (``EscortEnv.episode_metrics()`` keys, plus the return), with its column name.
METRICS = {
    "success": "success",
    "completion": "completion",
    "located_radars": "located radars",
    "recon_results": "recon results",
    "scout_efficiency": "scout efficiency",
    "access_time": "access time (s)",
    "jamming_efficiency": "jamming efficiency",
    "uav_losses": "UAV losses",
    "episode_length": "episode length",
    "return": "return",
}
#: The columns shown per level (the others are in the JSON): what the level is about.
COLUMNS = {
    "recon": ("success", "located_radars", "recon_results", "scout_efficiency", "episode_length", "return"),
    "jam3": ("completion", "success", "access_time", "jamming_efficiency", "uav_losses", "return"),
    "jam6": ("completion", "success", "access_time", "jamming_efficiency", "uav_losses", "return"),
    "full": ("completion", "success", "located_radars", "jamming_efficiency", "uav_losses", "return"),
}
#: The metric each level's goal is about, and the goal (``None``: relative to the scripted policy).
GOALS: dict[str, tuple[str, float | None, int]] = {
    "recon": ("success", 0.8, 300_000),
    "jam3": ("completion", None, 2_000_000),
    "jam6": ("completion", None, 2_000_000),
    "full": ("completion", 0.35, 2_000_000),
}
SCRIPTED_SHARE = 0.8  # jam3 / jam6: completion ≥ 80% of the scripted policy's
DEFAULT_OUT = pathlib.Path("docs/results/escort_learning.md")


# ---------------------------------------------------------------------------------------------- evaluation
def evaluate(
    policy: Any,
    level: str,
    episodes: int,
    env_kwargs: dict[str, Any] | None = None,
    deterministic: bool = False,
    first_seed: int = EVAL_SEED,
    full_space: bool = False,
) -> dict[str, list[float]]:
    """Play one episode on each evaluation layout ``first_seed + j`` at once, with action masks.

    :param policy: a model, or ``"random"`` for the uniform policy among the allowed options
    :param level: the escort level
    :param episodes: episodes (one copy each)
    :param env_kwargs: further :class:`envs.escort.EscortEnv` arguments
    :param deterministic: the model's most likely option per token instead of sampling
    :param first_seed: the first layout's seed (:data:`EVAL_SEED`, or :data:`VALIDATION_SEED` to choose a checkpoint)
    :param full_space: see the level through the full mission's action space (a curriculum's model)
    :return: metric → one value per episode (seed order)
    """
    from envs.escort import EscortVecEnv
    from sb3_ma2dbt.common.curriculum import FullActionSpace
    from sb3_ma2dbt.common.evaluation import evaluate_batch, model_batch_act, random_batch_act

    venv = EscortVecEnv(episodes, seed=first_seed, level=level, **(env_kwargs or {}))
    if full_space:
        venv = FullActionSpace(venv)
    if policy == "random":
        act = random_batch_act(venv.nvec_agent, venv.n_agents, seed=first_seed)
    else:
        act = model_batch_act(policy, deterministic)
    results = evaluate_batch(act, venv)
    venv.close()
    return {key: [r[key] for r in results] for key in METRICS}


def evaluate_scripted(level: str, episodes: int, env_kwargs: dict[str, Any] | None = None) -> dict[str, list[float]]:
    """The scripted policy on the same evaluation layouts as :func:`evaluate`.

    :param level: the escort level
    :param episodes: episodes
    :param env_kwargs: further env arguments
    :return: metric → one value per episode
    """
    import gymnasium as gym

    import envs  # noqa: F401  (registers the ids)
    from sb3_ma2dbt.evaluate import ScriptedActor, evaluate_actor

    env = gym.make("EscortEnv-v0", level=level, **(env_kwargs or {}))
    episodes_run = evaluate_actor(ScriptedActor(), env, [EVAL_SEED + j for j in range(episodes)])
    env.close()
    return {key: [e.values[key] for e in episodes_run] for key in METRICS}


# ---------------------------------------------------------------------------------------------- one run
def with_schedules(hyperparams: dict[str, Any]) -> dict[str, Any]:
    """The RL Zoo's ``"lin_<x>"`` for ``learning_rate`` / ``clip_range``: x times the remaining progress (1 → 0).

    :param hyperparams: MA2DBT arguments, as given
    :return: the same, with linear schedules as callables
    """
    out = dict(hyperparams)
    for key in ("learning_rate", "clip_range"):
        value = out.get(key)
        if isinstance(value, str):
            if not value.startswith("lin_"):
                raise ValueError(f"{key}: a number or 'lin_<x>', got {value!r}")
            out[key] = LinearSchedule(float(value[4:]))
    return out


def train_run(task: dict[str, Any]) -> dict[str, Any]:
    """Train one (level, seed) run with evaluations along the way (a worker process).

    :param task: ``level``, ``seed``, ``budget``, ``eval_every``, ``eval_episodes``, ``n_envs``, ``hyperparams``,
        ``env_kwargs``, optionally ``validation_episodes`` (keep the best point on the validation seeds) and
        ``curriculum`` (a list of :class:`~sb3_ma2dbt.common.curriculum.Stage` fields, the last stage on ``level``)
    :return: the run's record: its settings, one curve row per evaluation and, with validation, the chosen point
    """
    import torch as th
    from stable_baselines3.common.callbacks import BaseCallback
    from stable_baselines3.common.logger import configure
    from stable_baselines3.common.vec_env import VecMonitor

    from envs.escort import EscortVecEnv
    from sb3_ma2dbt import MA2DBT
    from sb3_ma2dbt.common.curriculum import CurriculumCallback, FullActionSpace, Stage

    th.set_num_threads(1)
    level, seed, episodes = task["level"], int(task["seed"]), int(task["eval_episodes"])
    validation = int(task.get("validation_episodes", 0))
    assert episodes <= VALIDATION_SEED - EVAL_SEED, "evaluation and validation seeds must not overlap"
    env_kwargs = dict(task["env_kwargs"])
    assert seed * 1000 + task["n_envs"] < EVAL_SEED, "training seeds must stay below the evaluation seeds"
    stages = [Stage(**fields) for fields in task.get("curriculum", [])]
    full_space = bool(stages)

    def make_env(train_level: str) -> Any:
        """The training envs of a level (in the full action space when the run is a curriculum)."""
        level_env = EscortVecEnv(task["n_envs"], seed=seed * 1000, level=train_level, **env_kwargs)
        return VecMonitor(FullActionSpace(level_env) if full_space else level_env)

    curriculum = CurriculumCallback(stages, make_env) if stages else None
    run_path = pathlib.Path(task["path"])
    checkpoint, partial_record = _checkpoint_paths(run_path)
    curve: list[dict[str, Any]] = []
    resumed_at: list[int] = []
    elapsed = 0.0
    saved_warm_start: dict[str, Any] = {}
    saved: dict[str, Any] = {}
    if checkpoint.exists() and partial_record.exists():
        saved = json.loads(partial_record.read_text())
    if curriculum is not None and saved.get("curriculum_state") and same_settings(saved, task):
        _restore_curriculum(curriculum, saved["curriculum_state"])  # resume in the stage the run was in
    venv = make_env(stages[curriculum.stage].level if curriculum is not None else level)
    if saved:
        if same_settings(saved, task):
            # An interrupted run goes on from its last evaluation point: weights, optimizer, value statistics
            # and team-step count from the checkpoint; the envs start fresh episodes, so the continuation is
            # not bit-identical to an uninterrupted run (the record says where it resumed).
            model = MA2DBT.load(checkpoint, env=venv, device="cpu")
            curve, resumed_at, elapsed = saved["curve"], [*saved.get("resumed_at", []), model.num_timesteps], saved["train_s"]
            saved_warm_start = saved.get("warm_start_result", {})
            print(f"[{level} seed {seed}] resuming at {model.num_timesteps:,} team-steps", flush=True)
            if validation and best_point(curve, level) == len(curve) - 1:
                # stopped after the record named this point best but maybe before its copy: make the copy now
                _copy_whole(checkpoint, _best_path(run_path))
    warm_start: dict[str, Any] = {}
    if not curve:
        model = MA2DBT("MlpPolicy", venv, seed=seed, device="cpu", **with_schedules(task["hyperparams"]))
        if task.get("warm_start"):
            warm_start = clone_scripted(model, level, seed, task["n_envs"], env_kwargs, **task["warm_start"])
            print(f"[{level} seed {seed}] warm start: {warm_start}", flush=True)
    # SB3's training diagnostics (approx_kl, clip_fraction, entropy, explained variance, ...) per update; a resumed
    # run logs beside the first part rather than over it
    train_log = run_path.with_name(f"{run_path.stem}_train")
    if resumed_at:
        train_log = train_log / f"resumed_at_{resumed_at[-1]}"
    model.set_logger(configure(str(train_log), ["csv"]))
    start = time.perf_counter() - elapsed

    def point() -> None:
        row: dict[str, Any] = {"team_steps": int(model.num_timesteps), "wall_s": time.perf_counter() - start}
        row.update(_evaluate_point(model, level, episodes, validation, env_kwargs, full_space))
        if curriculum is not None:
            row["stage"] = curriculum.stages[curriculum.stage].level  # the level being trained at this point
        curve.append(row)
        print(f"[{level} seed {seed}] {_point_text(row, level)}", flush=True)
        # The checkpoint, then the curve that names it: a run stopped here resumes from this point.
        _save_whole(model, checkpoint)
        progress = {**task, "curve": curve, "resumed_at": resumed_at, "train_s": time.perf_counter() - start}
        progress["warm_start_result"] = warm_start or saved_warm_start
        if curriculum is not None:
            progress["curriculum_state"] = _curriculum_state(curriculum)
        write_atomic(partial_record, json.dumps(progress, indent=1))
        if validation and best_point(curve, level) == len(curve) - 1:
            _copy_whole(checkpoint, _best_path(run_path))

    class Every(BaseCallback):
        def _on_step(self) -> bool:
            # A point inside the last rollout would see the policy before its final update: the final point is
            # taken after learn() instead, on the policy that is saved.
            if len(curve) * task["eval_every"] <= self.num_timesteps < task["budget"]:
                point()
            return True

    if not curve:
        point()  # the untrained policy
    callbacks = [Every()] if curriculum is None else [curriculum, Every()]  # a switch, then the evaluation
    model.learn(task["budget"] - model.num_timesteps, callback=callbacks, reset_num_timesteps=not resumed_at)
    if curve[-1]["team_steps"] != model.num_timesteps:
        point()
    _save_whole(model, run_path.with_suffix(".zip"))  # the final policy, before the JSON that marks the run done
    record = {**task, "curve": curve, "train_s": time.perf_counter() - start, "train_log": str(train_log / "progress.csv")}
    record["trained_on"] = _machine_text()
    if validation:
        chosen = best_point(curve, level)
        record["best"] = {"point": chosen, "team_steps": curve[chosen]["team_steps"], "zip": str(_best_path(run_path))}
    if curriculum is not None:
        record["curriculum_history"] = _curriculum_state(curriculum)["history"]
    return {**record, "resumed_at": resumed_at, "warm_start_result": warm_start or saved_warm_start}


def _evaluate_point(
    model: Any, level: str, episodes: int, validation: int, env_kwargs: dict[str, Any], full_space: bool
) -> dict[str, dict[str, float]]:
    """One evaluation point of a run: the sampled and deterministic policy on the held-out seeds, and the sampled
    one on the validation seeds when ``validation`` > 0, each in its own preserved random state (training goes on
    from its own, not the evaluation's).

    :param model: the model being trained
    :param level: the level evaluated
    :param episodes: held-out evaluation episodes
    :param validation: validation episodes (0: none)
    :param env_kwargs: the env's arguments
    :param full_space: see the level through the full action space (a curriculum's model)
    :return: ``sampled``, ``deterministic`` and maybe ``validation``: metric → mean over episodes
    """
    import torch as th

    from sb3_ma2dbt.common.evaluation import preserved_rng

    row = {}
    for mode, deterministic in (("sampled", False), ("deterministic", True)):
        with preserved_rng():
            th.manual_seed(EVAL_SEED)
            values = evaluate(model, level, episodes, env_kwargs, deterministic, full_space=full_space)
        row[mode] = {key: float(np.mean(v)) for key, v in values.items()}
    if validation:
        with preserved_rng():
            th.manual_seed(VALIDATION_SEED)
            values = evaluate(model, level, validation, env_kwargs, False, first_seed=VALIDATION_SEED, full_space=full_space)
        row["validation"] = {key: float(np.mean(v)) for key, v in values.items()}
    return row


def _point_text(row: dict[str, Any], level: str) -> str:
    """One evaluation point as the run prints it.

    :param row: the curve row
    :param level: the level evaluated
    :return: team-steps, wall time, the level's metrics, the stage trained and the validation score if any
    """
    shown = ", ".join(f"{key} {row['sampled'][key]:.2f}" for key in COLUMNS[level])
    if "stage" in row:
        shown += f" (training on {row['stage']})"
    if "validation" in row:
        key = GOALS[level][0]
        shown += f"; validation {key} {row['validation'][key]:.2f}"
    return f"{row['team_steps']:,} team-steps, {row['wall_s']:.0f} s: {shown}"


def _restore_curriculum(curriculum: Any, state: dict[str, Any]) -> None:
    """Put a curriculum back in the stage a stopped run was in (:func:`_curriculum_state`); its rolling mean of
    a threshold metric starts afresh.

    :param curriculum: a new :class:`~sb3_ma2dbt.common.curriculum.CurriculumCallback` of the run's stages
    :param state: the saved state
    """
    curriculum.stage, curriculum.stage_start = int(state["stage"]), int(state["stage_start"])
    curriculum.history = [(int(t), str(lv)) for t, lv in state["history"]]
    curriculum.recent = deque(maxlen=curriculum.stages[curriculum.stage].window)


def _curriculum_state(curriculum: Any) -> dict[str, Any]:
    """What a resumed curriculum run needs: the stage, where it started, every stage's start so far.

    :param curriculum: the run's :class:`~sb3_ma2dbt.common.curriculum.CurriculumCallback`
    :return: ``stage``, ``stage_start`` and ``history`` (``[team-steps, level]`` per stage started)
    """
    return {
        "stage": curriculum.stage,
        "stage_start": int(curriculum.stage_start),
        "history": [[int(t), lv] for t, lv in curriculum.history],
    }


def best_point(curve: list[dict[str, Any]], level: str) -> int:
    """The evaluation point to keep: the best validation score of the level's goal metric (sampled policy), the
    earliest of equal ones (the RL Zoo's ``best_model`` replaces only on a strict improvement).

    :param curve: the run's curve rows, each with ``validation``
    :param level: the level (its goal metric)
    :return: the row's index
    """
    key = GOALS[level][0]
    return int(np.argmax([row["validation"][key] for row in curve]))  # argmax: the first of equal maxima


def _best_path(run_path: pathlib.Path) -> pathlib.Path:
    """The best checkpoint of a run with validation: ``seed_<s>_best.zip`` beside its record."""
    return run_path.with_name(f"{run_path.stem}_best.zip")


def _copy_whole(source: pathlib.Path, dest: pathlib.Path) -> None:
    """Copy a file whole or not at all (a partial copy, then a rename).

    :param source: the file
    :param dest: where it goes
    """
    import shutil

    partial = dest.with_name(f".{dest.stem}.partial{dest.suffix}")
    shutil.copyfile(source, partial)
    os.replace(partial, dest)


def _save_whole(model: Any, path: pathlib.Path) -> None:
    """Save a model zip whole or not at all (a partial file, then a rename).

    :param model: the model
    :param path: the zip's path
    """
    path.parent.mkdir(parents=True, exist_ok=True)
    partial = path.with_name(f".{path.stem}.partial.zip")
    model.save(partial)
    os.replace(partial, path)


def same_settings(record: dict[str, Any], task: dict[str, Any]) -> bool:
    """Whether a stored run (finished or partial) was made with this task's settings (its path aside).

    :param record: the stored run
    :param task: the task
    :return: True when every setting, the warm start included, agrees
    """
    return not settings_differ(record, task)


def settings_differ(record: dict[str, Any], task: dict[str, Any]) -> list[str]:
    """The settings (the warm start included, the path aside) in which a stored run differs from a task.

    :param record: the stored run
    :param task: the task
    :return: their names, sorted (empty: the same settings)
    """
    return sorted(key for key in (set(task) | {"warm_start"}) - {"path"} if record.get(key) != task.get(key))


def clone_scripted(
    model: Any,
    level: str,
    seed: int,
    n_envs: int,
    env_kwargs: dict[str, Any],
    episodes: int,
    epochs: int = 10,
    dagger_rounds: int = 0,
    dagger_episodes: int = 0,
) -> dict[str, Any]:
    """Warm-start a run: behaviour cloning of the scripted policy on training-side seeds (issue 14, item 8).

    The scripted policy plays ``episodes`` episodes on seeds ``seed · 1000 + n_envs + j``: beside the run's env
    seeds (``seed · 1000 + i``, ``i < n_envs``), never an evaluation seed. The policy then clones them
    (:func:`sb3_ma2dbt.ma2dbt.behaviour_cloning.behaviour_clone`, at the run's batch size). With
    ``dagger_rounds``, the clone then plays ``dagger_episodes`` episodes per round on the next training-side
    seeds, the scripted policy labels every state it visits, and the clone is refit on all labels so far
    (:func:`sb3_ma2dbt.ma2dbt.behaviour_cloning.dagger`, ``epochs`` per round, the clone sampling).

    :param model: the fresh model
    :param level: the escort level
    :param seed: the run's training seed
    :param n_envs: the run's training envs
    :param env_kwargs: the env's further arguments
    :param episodes: demonstration episodes
    :param epochs: cloning epochs (of the first fit and of each DAgger round)
    :param dagger_rounds: DAgger rounds after the first fit (0: plain cloning)
    :param dagger_episodes: the clone's episodes per DAgger round
    :return: the demonstrations' size (after dropping the scripted decisions outside the masks, counted) and
        teacher success, the last epoch's nll and accuracy, and (with DAgger) each round's record
    """
    import gymnasium as gym

    import envs  # noqa: F401  (registers the ids)
    from sb3_ma2dbt.common.evaluation import ScriptedActor
    from sb3_ma2dbt.ma2dbt.behaviour_cloning import behaviour_clone, collect_demonstrations, dagger

    first = seed * 1000 + n_envs
    seeds = [first + j for j in range(episodes)]
    rounds = [[first + episodes + r * dagger_episodes + j for j in range(dagger_episodes)] for r in range(dagger_rounds)]
    last = rounds[-1][-1] if rounds and rounds[-1] else seeds[-1]
    assert last < (seed + 1) * 1000 and last < EVAL_SEED, "demonstration seeds must stay training seeds"
    env = gym.make("EscortEnv-v0", level=level, **env_kwargs)
    demos, dropped = collect_demonstrations(env, ScriptedActor(), seeds, model.gamma).within_masks(model.policy.nvec_agent)
    history = behaviour_clone(model, demos, epochs=epochs, batch_size=model.batch_size, seed=seed)
    extra: dict[str, Any] = {}
    if dagger_rounds:
        _, rounds_done = dagger(
            model,
            env,
            ScriptedActor(),
            demos,
            rounds,
            epochs=epochs,
            batch_size=model.batch_size,
            seed=seed,
            log=lambda r: print(f"[{level} seed {seed}] DAgger {r}", flush=True),
        )
        extra = {"dagger": rounds_done, "accuracy_before_dagger": history[-1]["accuracy"]}
        history = [{"nll": rounds_done[-1]["nll"], "accuracy": rounds_done[-1]["accuracy"]}]
    env.close()
    return {
        "episodes": episodes,
        "epochs": epochs,
        "team_steps": len(demos.actions),
        "dropped_outside_masks": dropped,
        "teacher_success": float(np.mean([m.get("success", 0.0) for m in demos.episode_metrics])),
        "nll": history[-1]["nll"],
        "accuracy": history[-1]["accuracy"],
        **extra,
    }


def _checkpoint_paths(run_path: pathlib.Path) -> tuple[pathlib.Path, pathlib.Path]:
    """Where an unfinished run keeps its last checkpoint and its curve so far.

    :param run_path: the finished run's JSON path
    :return: the checkpoint zip and the partial record
    """
    return run_path.with_name(f"{run_path.stem}.checkpoint.zip"), run_path.with_name(f"{run_path.stem}.progress.json")


def _run_and_store(task: dict[str, Any]) -> str:
    record = train_run(task)
    path = pathlib.Path(task["path"])
    path.parent.mkdir(parents=True, exist_ok=True)
    write_atomic(path, json.dumps(record, indent=1))
    for leftover in _checkpoint_paths(path):  # the run is whole: its resume point is no longer needed
        leftover.unlink(missing_ok=True)
    return task["path"]


# ---------------------------------------------------------------------------------------------- the page
def t_interval(values: list[float] | np.ndarray) -> tuple[float, float]:
    """Mean over seeds and the half-width of its 95% Student-t interval (nan for one seed).

    :param values: one value per seed
    :return: mean, half-width
    """
    from sb3_ma2dbt.common.evaluation import t_interval as interval

    mean, _, half = interval(list(values))
    return mean, half


def _curves(records: list[dict[str, Any]], mode: str, key: str) -> tuple[np.ndarray, np.ndarray]:
    """Team-steps and ``(seeds, points)`` values, on the evaluation points every run has."""
    length = min(len(r["curve"]) for r in records)
    steps = np.array([row["team_steps"] for row in records[0]["curve"][:length]])
    values = np.array([[row[mode][key] for row in r["curve"][:length]] for r in records])
    return steps, values


def plot_level(level: str, records: list[dict[str, Any]], refs: dict[str, dict[str, list[float]]], path: pathlib.Path) -> None:
    """One PNG per level: each seed, the mean over seeds and (3+ seeds) its 95% t-interval, random and scripted.

    :param level: the level
    :param records: its runs
    :param refs: ``random`` / ``scripted`` evaluations
    :param path: the PNG
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    keys = [*COLUMNS[level][:3], "return"]
    fig, axes = plt.subplots(1, len(keys), figsize=(4.2 * len(keys), 3.4))
    for ax, key in zip(axes, keys):
        for mode, color in (("sampled", "C0"), ("deterministic", "C2")):
            steps, values = _curves(records, mode, key)
            mean = values.mean(0)
            ax.plot(steps, mean, color=color, linewidth=2, label=f"MA2DBT ({mode}), mean")
            for seed_values in values:  # every seed, thin
                ax.plot(steps, seed_values, color=color, linewidth=0.7, alpha=0.4)
            if len(values) >= 3:  # a t-interval over two seeds is too wide to show anything
                half = np.array([t_interval(values[:, i])[1] for i in range(values.shape[1])])
                ax.fill_between(steps, mean - half, mean + half, color=color, alpha=0.15)
        for name, color in (("random", "C7"), ("scripted", "C3")):
            ax.axhline(float(np.mean(refs[name][key])), color=color, linestyle="--", label=name)
        ax.set_title(f"{level}: {METRICS[key]}")
        if key in ("success", "completion"):
            ax.set_ylim(-0.05, 1.05)
        ax.set_xlabel("team-steps")
    axes[0].legend(fontsize=7)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=90)
    plt.close(fig)


def _cell(values: list[float] | np.ndarray) -> str:
    mean, half = t_interval(values)
    return f"{mean:.2f} ± {half:.2f}" if np.isfinite(half) else f"{mean:.2f}"


def _goal_line(
    level: str,
    finals: dict[str, list[float]],
    refs: dict[str, dict[str, list[float]]],
    budget: int,
    measured_what: str = "sampled policy",
    at: str = "at",
) -> str:
    """The goal's verdict sentence for one set of per-seed values.

    :param level: the level
    :param finals: metric → one value per seed
    :param refs: ``random`` / ``scripted`` evaluations (the relative goals)
    :param budget: the team-steps the values were reached at (or within)
    :param measured_what: what the values are, in words
    :param at: ``"at"`` (the values are at ``budget``) or ``"within"`` (chosen points up to it)
    :return: the sentence
    """
    key, target, goal_budget = GOALS[level]
    mean, half = t_interval(finals[key])
    if target is None:
        target = SCRIPTED_SHARE * float(np.mean(refs["scripted"][key]))
        what = f"{key} ≥ {SCRIPTED_SHARE:.0%} of the scripted policy's = {target:.2f}"
    else:
        what = f"{key} ≥ {target:.2f}"
    budget_note = "" if budget <= 1.01 * goal_budget else f" (this run's budget {budget:,} exceeds the goal's {goal_budget:,})"
    if not np.isfinite(half):
        verdict = f"not decided with one seed (goal {'reached' if mean >= target else 'not reached'} by its mean)"
    elif mean - half >= target:
        verdict = "**met** (the whole interval is above the goal)"
    elif mean + half < target and budget < 0.99 * goal_budget:
        # a shorter run cannot miss a goal "within" the goal's budget: it has not reached it yet
        verdict = (
            f"**not reached** at {budget / goal_budget:.0%} of the goal's budget, {target - mean:.2f} below it (the whole "
            "interval is below the goal)"
        )
    elif mean + half < target:
        verdict = f"**missed** by {target - mean:.2f} (the whole interval is below the goal)"
    else:
        verdict = f"not decided: the interval [{mean - half:.2f}, {mean + half:.2f}] contains the goal"
    spread = f" ± {half:.2f}" if np.isfinite(half) else " (one seed: no interval)"
    measured = f"Measured ({measured_what}) {mean:.2f}{spread} {at} {budget:,}"
    return f"Goal: {what} within {goal_budget:,} team-steps{budget_note}. {measured}: {verdict}."


def _best_text(
    level: str, runs: list[dict[str, Any]], refs: dict[str, dict[str, list[float]]], budget: int
) -> tuple[str, str, str]:
    """The page's row for the checkpoints chosen on the validation seeds, and their goal sentence.

    :param level: the level
    :param runs: its finished runs (every curve row with ``validation``)
    :param refs: ``random`` / ``scripted`` evaluations
    :param budget: the runs' budget (every chosen point is within it)
    :return: a table row, a paragraph and the goal sentence
    """
    goal_key = GOALS[level][0]
    chosen = [best_point(r["curve"], level) for r in runs]
    held = {key: [r["curve"][i]["sampled"][key] for r, i in zip(runs, chosen)] for key in METRICS}
    cells = [_cell(held[key]) for key in COLUMNS[level]]
    steps = "/".join(f"{r['curve'][i]['team_steps'] // 1000}k" for r, i in zip(runs, chosen))
    rows = [(r["seed"], r["curve"][i]) for r, i in zip(runs, chosen)]
    per_seed = "; ".join(
        f"seed {seed}: {row['team_steps']:,} team-steps, validation {row['validation'][goal_key]:.2f}, "
        f"held-out {row['sampled'][goal_key]:.2f}"
        for seed, row in rows
    )
    episodes = runs[0]["validation_episodes"]
    paragraph = (
        f"Best checkpoint per seed, chosen on {episodes} validation episodes (seeds {VALIDATION_SEED:,} + j, disjoint "
        f"from the training and the evaluation seeds) by the sampled policy's {METRICS[goal_key]}, the first of equal "
        f"scores; its held-out numbers are the curve's evaluation at that point, which the choice never saw "
        f"(`seed_<s>_best.zip` in the runs folder): {per_seed}."
    )
    row = f"| MA2DBT, sampled, best on validation | {steps} | " + " | ".join(cells) + " |"
    goal = _goal_line(level, held, refs, budget, "the best checkpoint on validation seeds, held-out evaluation", "within")
    return row, paragraph, goal


def _curriculum_text(runs: list[dict[str, Any]]) -> str:
    """The page's words for a curriculum, or nothing.

    :param runs: one level's finished runs
    :return: the sentence part
    """
    stages = runs[0].get("curriculum")
    if not stages:
        return ""
    switches = "; ".join(
        f"seed {r['seed']}: " + ", ".join(f"{lv} from {t:,}" for t, lv in r.get("curriculum_history", [])) for r in runs
    )
    return (
        f"; **curriculum** `{' '.join(_stage_text(stage) for stage in stages)}` in the full mission's action space "
        f"(the curve evaluates level `{runs[0]['level']}` throughout); stages started at ({switches})"
    )


def _warm_start_text(runs: list[dict[str, Any]]) -> str:
    """The page's words for a warm start (beyond the paper), or nothing.

    :param runs: one level's finished runs
    :return: the sentence part
    """
    results = [r.get("warm_start_result") or {} for r in runs]
    if not any(results):
        return ""
    first = next(r for r in results if r)
    accuracy = ", ".join(f"{r.get('accuracy', float('nan')):.2f}" for r in results)
    dagger = ""
    if first.get("dagger"):
        rounds = first["dagger"]
        played = "; ".join(
            f"seed {run['seed']}: " + ", ".join(f"{d.get('played_completion', float('nan')):.2f}" for d in r.get("dagger", []))
            for run, r in zip(runs, results)
        )
        dagger = (
            f", then {len(rounds)} DAgger rounds of {rounds[0]['episodes']} episodes played by the clone on further "
            f"training-side seeds, every state labelled by the scripted policy ({rounds[-1]['aggregate']:,} labels in "
            f"all for seed {runs[0]['seed']}), each round refit for {first['epochs']} epochs on all labels so far "
            f"(the clone's completion in its DAgger episodes, round by round: {played})"
        )
    return (
        f"; **warm start (beyond the paper)**: behaviour cloning of {first['episodes']} scripted episodes "
        f"({first['team_steps']:,} team-steps for seed {runs[0]['seed']}, training-side seeds, teacher success "
        f"{first['teacher_success']:.2f}), {first['epochs']} epochs{dagger}, token accuracy after cloning per seed "
        f"{accuracy}; team-step 0 of the curves is the cloned policy, and the budget counts PPO's team-steps only"
    )


def _cpu_model() -> str:
    try:
        for line in pathlib.Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine()


def _machine_text() -> str:
    """Where and when this process runs, as a run's record keeps it (``trained_on``).

    :return: e.g. ``"Intel(R) Xeon(R) Processor, 2 cores, 2026-12-21"``
    """
    return f"{_cpu_model()}, {os.cpu_count()} cores, {datetime.date.today()}"


def _imported_text(runs: list[dict[str, Any]]) -> str:
    """The sentence naming the runs a page imported from earlier pages (``--records-from``), or ``""``.

    :param runs: the level's records
    :return: which seeds came from which page, and where they were trained where the record says so
    """
    imported = [r for r in runs if r.get("imported_from")]
    if not imported:
        return ""
    parts = [
        f"seed {r['seed']} from {r['imported_from']} (trained on {r.get('trained_on', 'a machine its record does not name')})"
        for r in imported
    ]
    return (
        f" Imported records (`--records-from`: trained by an earlier run of this command, on another machine or in "
        f"another session, with the same settings; their zips and training logs are not in this runs folder): "
        f"{'; '.join(parts)}."
    )


def render(
    records: list[dict[str, Any]],
    refs: dict[str, dict[str, dict[str, list[float]]]],
    argv: list[str],
    out: pathlib.Path,
    note: str = "",
) -> str:
    """The results page (and its PNGs beside ``out``).

    :param records: every finished run
    :param refs: level → ``random`` / ``scripted`` evaluations
    :param argv: the command line that produced the runs
    :param out: the page's path
    :param note: a paragraph about these runs (printed under the title)
    :return: the page
    """
    import sb3_ma2dbt

    levels = [lv for lv in LEVELS if any(r["level"] == lv for r in records)]
    lines = [
        "# MA2DBT learning the escort mission, per complexity level",
        "",
        "Produced by `python -m sb3_ma2dbt.benchmarks.escort_learning` "
        f"(this page: `python -m sb3_ma2dbt.benchmarks.escort_learning {shlex.join(argv)}`).",  # pasteable: quoted
        "",
        f"Machine: {_cpu_model()}, {os.cpu_count()} cores, no GPU; Python "
        f"{platform.python_version()}, sb3_ma2dbt {sb3_ma2dbt.__version__}; date {datetime.date.today()}. "
        "Each run: one worker process, one torch thread.",
        "",
        *([note, ""] if note else []),
        "Evaluation: one episode per evaluation seed (1,000,000 + j, never a training seed), action masks on; "
        "*sampled* = the stochastic policy PPO trains, *deterministic* = the most likely option per token. "
        "Entries: mean over training seeds ± the half-width of the 95% t-interval; each seed's value is the mean "
        "over its evaluation episodes. Random (uniform among allowed options) and scripted play the same seeds.",
        "",
    ]
    for level in levels:
        runs = sorted((r for r in records if r["level"] == level), key=lambda r: r["seed"])
        first = runs[0]
        budget = min(r["curve"][-1]["team_steps"] for r in runs)
        seeds = [r["seed"] for r in runs]
        lines += [
            f"## Level `{level}`",
            "",
            f"![{level}]({out.stem}_{level}.png)",
            "",
            f"Training seeds {seeds}, {first['n_envs']} envs, budget {budget:,} team-steps per run, "
            f"{first['eval_episodes']} evaluation episodes; env kwargs {first['env_kwargs']}; hyperparameters: "
            f"MA2DBT defaults + `{first['hyperparams']}`{_warm_start_text(runs)}{_curriculum_text(runs)}. "
            f"Training took {np.mean([r['train_s'] for r in runs]) / 60:.0f} min "
            f"per run (wall clock, evaluations included).{_imported_text(runs)}",
            "",
            "| policy | team-steps | " + " | ".join(METRICS[key] for key in COLUMNS[level]) + " |",
            "|---|---:|" + "---:|" * len(COLUMNS[level]),
        ]
        for mode in ("sampled", "deterministic"):
            steps, _ = _curves(runs, mode, "success")
            for i in sorted({0, len(steps) // 2, len(steps) - 1}):
                cells = [_cell(_curves(runs, mode, key)[1][:, i]) for key in COLUMNS[level]]
                lines.append(f"| MA2DBT, {mode} | {steps[i]:,} | " + " | ".join(cells) + " |")
        for name in ("random", "scripted"):
            cells = [f"{np.mean(refs[level][name][key]):.2f}" for key in COLUMNS[level]]
            lines.append(f"| {name} (mean over episodes) | – | " + " | ".join(cells) + " |")
        finals = {key: list(_curves(runs, "sampled", key)[1][:, -1]) for key in METRICS}
        goal_key = GOALS[level][0]
        steps, values = _curves(runs, "sampled", goal_key)
        per_seed = ", ".join(
            f"seed {r['seed']}: {v[-1]:.2f} (peak {v.max():.2f} at {steps[int(v.argmax())]:,})" for r, v in zip(runs, values)
        )
        goals = [_goal_line(level, finals, refs[level], budget)]
        best_paragraph = []
        if all("validation" in row for r in runs for row in r["curve"]):
            best_row, best_sentence, best_goal = _best_text(level, runs, refs[level], budget)
            lines.insert(len(lines) - 2, best_row)  # in the table, before the random and scripted rows
            best_paragraph = [best_sentence, ""]
            goals.append(best_goal)
        lines += ["", f"Per seed, {METRICS[goal_key]} of the sampled policy at the end of training: {per_seed}.", ""]
        lines += best_paragraph
        for goal in goals:
            if any(r.get("warm_start") for r in runs):
                goal += (
                    " These runs were warm-started from scripted demonstrations (beyond the paper): the goal is about"
                    " learning from scratch, so this verdict does not decide it."
                )
            lines += [goal, ""]
        plot_level(level, runs, refs[level], out.parent / f"{out.stem}_{level}.png")
    return "\n".join(lines) + "\n"


# ---------------------------------------------------------------------------------------------- CLI
def parse_hyperparams(items: list[str]) -> dict[str, Any]:
    """``["key:value", ...]`` → MA2DBT keyword arguments, each value a Python literal, ``dict(...)`` of literals or
    ``lin_<x>`` (a linear schedule, see :func:`with_schedules`).

    :param items: the command-line items
    :return: the keyword arguments
    :raises ValueError: for an item without ``:`` or a value that is not a literal
    """
    out: dict[str, Any] = {}
    for item in items:
        key, sep, value = item.partition(":")
        if not sep or not key:
            raise ValueError(f"expected key:value, got {item!r}")
        if value.startswith("lin_"):  # the RL Zoo's linear schedule, as written there
            out[key] = value
            continue
        try:
            tree = ast.parse(value, mode="eval").body
            if isinstance(tree, ast.Call) and isinstance(tree.func, ast.Name) and tree.func.id == "dict" and not tree.args:
                out[key] = {kw.arg: ast.literal_eval(kw.value) for kw in tree.keywords}
            else:
                out[key] = ast.literal_eval(tree)
        except (SyntaxError, ValueError) as error:
            raise ValueError(f"the value of {key!r} ({value!r}) is not a Python literal: {error}") from None
    return out


def parse_stage(text: str) -> dict[str, Any]:
    """One ``--curriculum`` stage, ``level[:key=value,...]`` → the fields of a
    :class:`~sb3_ma2dbt.common.curriculum.Stage` (checked by building one).

    :param text: e.g. ``"recon:threshold=0.8,window=32"`` or ``"full"``
    :return: ``{"level": ..., key: value, ...}`` (values as python literals; numbers, strings)
    :raises ValueError: an unknown level or key, a value that is not a literal, or one the stage refuses
    """
    import dataclasses

    from sb3_ma2dbt.common.curriculum import Stage

    level, _, rest = text.partition(":")
    fields: dict[str, Any] = {"level": level}
    known = {f.name for f in dataclasses.fields(Stage)} - {"level"}
    for item in filter(None, rest.split(",")):
        key, sep, value = item.partition("=")
        if not sep:
            raise ValueError(f"--curriculum {text!r}: {item!r} is not key=value")
        if key not in known:
            raise ValueError(f"--curriculum {text!r}: unknown key {key!r}; the keys are {sorted(known)}")
        try:
            fields[key] = ast.literal_eval(value)
        except (ValueError, SyntaxError):
            fields[key] = value  # a bare word: the metric's name
    try:
        Stage(**fields)
    except (TypeError, ValueError) as error:
        raise ValueError(f"--curriculum {text!r}: {error}") from None
    return fields


def _stage_text(fields: dict[str, Any]) -> str:
    """A stage as ``--curriculum`` takes it (the inverse of :func:`parse_stage`)."""
    rest = ",".join(f"{k}={v}" for k, v in fields.items() if k != "level")
    return fields["level"] + (f":{rest}" if rest else "")


def check_env_kwargs(env_kwargs: dict[str, Any]) -> dict[str, Any]:
    """The ``--env-kwargs``, checked before anything trains: each must be an :class:`envs.escort.EscortEnv`
    argument, and ``level`` / ``max_cycles`` have their own options.

    :param env_kwargs: parsed ``key:value`` items
    :return: the same dict
    :raises ValueError: naming the offending key, or the env's complaint about the values
    """
    for key in ("level", "max_cycles"):
        if key in env_kwargs:
            option = "--levels" if key == "level" else "--max-cycles"
            raise ValueError(f"--env-kwargs: give {key!r} with {option}")
    from envs.escort import EscortEnv

    try:
        EscortEnv(**env_kwargs).close()
    except (TypeError, ValueError) as error:
        raise ValueError(f"--env-kwargs: {error}") from None
    return env_kwargs


def _dict_text(value: dict[str, Any]) -> str:
    """``{"a": 1}`` → ``"dict(a=1)"``: a dict of literals as the command line and the RL Zoo's configs write it."""
    return "dict(" + ", ".join(f"{k}={v!r}" for k, v in value.items()) + ")"


def format_hyperparams(hyperparams: dict[str, Any]) -> list[str]:
    """The inverse of :func:`parse_hyperparams`: ``key:value`` items that parse back to ``hyperparams``.

    :param hyperparams: MA2DBT keyword arguments (literals, ``dict`` of literals, ``lin_<x>`` strings)
    :return: the command-line items
    """
    items = []
    for key, value in hyperparams.items():
        if isinstance(value, dict):
            text = _dict_text(value)
        elif isinstance(value, str) and value.startswith("lin_"):
            text = value
        else:
            text = repr(value)
        items.append(f"{key}:{text}")
    return items


def run_command(record: dict[str, Any], runs: str | os.PathLike[str]) -> str:
    """The command that trains one stored run again (its level and seed alone; the same settings).

    :param record: the stored run
    :param runs: its ``--runs`` folder
    :return: a shell command line
    """
    args = ["python", "-m", "sb3_ma2dbt.benchmarks.escort_learning", "--levels", record["level"]]
    args += ["--seeds", str(record["seed"]), "--budget", str(record["budget"]), "--eval-every", str(record["eval_every"])]
    args += ["--eval-episodes", str(record["eval_episodes"]), "--n-envs", str(record["n_envs"])]
    args += ["--max-cycles", str(record["env_kwargs"]["max_cycles"]), "--runs", str(runs)]
    if record.get("validation_episodes"):
        args += ["--validation-episodes", str(record["validation_episodes"])]
    extra = {k: v for k, v in record["env_kwargs"].items() if k != "max_cycles"}
    if extra:
        args += ["--env-kwargs", *format_hyperparams(extra)]
    if record["hyperparams"]:
        args += ["--hyperparams", *format_hyperparams(record["hyperparams"])]
    if record.get("curriculum"):
        args += ["--curriculum", *(_stage_text(stage) for stage in record["curriculum"])]
    warm = record.get("warm_start")
    if warm:
        args += ["--warm-start", str(warm["episodes"]), "--warm-start-epochs", str(warm["epochs"])]
        if warm.get("dagger_rounds"):
            args += ["--dagger-rounds", str(warm["dagger_rounds"]), "--dagger-episodes", str(warm["dagger_episodes"])]
    return " ".join(shlex.quote(a) for a in args)


def export_run(record_path: str | os.PathLike[str], folder: str | os.PathLike[str], best: bool = False) -> pathlib.Path:
    """Copy a finished run into the RL Zoo's layout, ``<folder>/ma2dbt/EscortEnv-v0_<n>/`` (the next free ``n``).

    The run folder gets the model ``EscortEnv-v0.zip`` and, in ``EscortEnv-v0/``, the ``config.yml`` that
    ``python -m sb3_ma2dbt.evaluate`` reads the env kwargs from (the hyperparameters, the budget, the env kwargs;
    the level only when it is not the env id's default ``full``), ``command.txt`` (the command that trains the run
    again, then this export) and ``escort_learning.json`` (the run's record and learning curve). Every file is
    written atomically; the model is saved again with schedules that load anywhere (:func:`_save_loadable`).

    :param record_path: the run's ``<runs>/<level>/seed_<s>.json`` (its zip beside it)
    :param folder: the trained-agents folder (``-f`` of ``evaluate``)
    :param best: export the point chosen on the validation seeds (``seed_<s>_best.zip``) instead of the final policy
    :return: the new run folder
    :raises FileNotFoundError: without the record or its zip
    :raises ValueError: ``best`` for a run made without ``--validation-episodes``
    """
    from collections import OrderedDict

    import yaml
    from rl_zoo3 import utils as zoo_utils

    record_path = pathlib.Path(record_path)
    model = _best_path(record_path) if best else record_path.with_suffix(".zip")
    for path in (record_path, model):
        if not path.is_file():
            raise FileNotFoundError(f"{path}: no such file (a finished escort_learning run has its .json and its .zip)")
    record = json.loads(record_path.read_text())
    if best and "best" not in record:
        raise ValueError(f"{record_path}: this run chose no best point (it ran without --validation-episodes)")
    env_id = "EscortEnv-v0"
    algo = pathlib.Path(folder) / "ma2dbt"
    algo.mkdir(parents=True, exist_ok=True)
    run = algo / f"{env_id}_{zoo_utils.get_latest_run_id(str(algo), env_id) + 1}"
    (run / env_id).mkdir(parents=True)
    env_kwargs = dict(record["env_kwargs"])
    if record["level"] != "full":
        env_kwargs["level"] = record["level"]
    config: dict[str, Any] = {"env_kwargs": env_kwargs, "n_envs": record["n_envs"], "n_timesteps": record["budget"]}
    for key, value in record["hyperparams"].items():
        config[key] = _dict_text(value) if isinstance(value, dict) else value  # as the zoo's configs write them
    config["policy"] = "MlpPolicy"
    runs = record_path.parent.parent
    export = ["python", "-m", "sb3_ma2dbt.benchmarks.escort_learning", "--runs", str(runs), "--levels", record["level"]]
    export += ["--seeds", str(record["seed"]), "--export", str(folder), *(["--export-best"] if best else [])]
    command = run_command(record, runs) + "\n" + " ".join(shlex.quote(a) for a in export)
    write_atomic(run / env_id / "config.yml", yaml.dump(OrderedDict(sorted(config.items()))))
    write_atomic(run / env_id / "command.txt", command + "\n")
    write_atomic(run / env_id / "escort_learning.json", json.dumps(record, indent=1))
    _save_loadable(model, record["hyperparams"], run / f"{env_id}.zip")
    return run


def _save_loadable(source: pathlib.Path, hyperparams: dict[str, Any], dest: pathlib.Path) -> None:
    """Save the model of ``source`` at ``dest`` (atomically) with schedules that load in any process.

    A run trained in a benchmark worker before the schedules moved to :mod:`sb3_ma2dbt.common.schedules` pickled
    its linear schedule as ``__mp_main__.LinearSchedule``, which no other process can load (SB3 warns and drops
    the learning rate). The schedules are rebuilt from the run's hyperparameters instead; the weights and every
    other saved attribute stay as they were.

    :param source: the run's zip
    :param hyperparams: the run's hyperparameters (``lin_<x>`` strings as given)
    :param dest: the exported zip
    """
    from stable_baselines3.common.utils import FloatSchedule

    from sb3_ma2dbt import MA2DBT

    settings = with_schedules(hyperparams)
    custom: dict[str, Any] = {}
    if callable(settings.get("learning_rate")):
        custom.update(learning_rate=settings["learning_rate"], lr_schedule=FloatSchedule(settings["learning_rate"]))
    if callable(settings.get("clip_range")):
        custom["clip_range"] = FloatSchedule(settings["clip_range"])
    model = MA2DBT.load(source, device="cpu", custom_objects=custom)
    tmp = dest.with_name(f".{dest.stem}.partial-{os.getpid()}.zip")
    try:
        model.save(tmp)
        os.replace(tmp, dest)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise


def _parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="python -m sb3_ma2dbt.benchmarks.escort_learning",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    parser.add_argument("--levels", nargs="+", default=["recon"], choices=LEVELS)
    parser.add_argument("--seeds", nargs="+", type=int, default=[0, 1, 2], help="training seeds")
    parser.add_argument("--budget", type=int, default=100_000, help="team-steps per run")
    parser.add_argument("--eval-every", type=int, default=20_000, help="team-steps between evaluations")
    parser.add_argument("--eval-episodes", type=int, default=16, help="evaluation episodes (seeds 1,000,000 + j)")
    parser.add_argument(
        "--validation-episodes",
        type=int,
        default=0,
        help="also play this many episodes on validation seeds (3,000,000 + j) at every evaluation point and keep the "
        "best point as <runs>/<level>/seed_<s>_best.zip (the page reports its held-out evaluation); 0: off",
    )
    parser.add_argument("--n-envs", type=int, default=8, help="training envs per run")
    parser.add_argument("--max-cycles", type=int, default=1000, help="episode length (the thesis' 1000)")
    parser.add_argument("--hyperparams", nargs="*", default=[], help="MA2DBT arguments key:value (python literals)")
    parser.add_argument(
        "--env-kwargs",
        nargs="*",
        default=[],
        help="further EscortEnv arguments key:value (python literals), e.g. reward_loss:0.5; for training, the "
        "evaluations and the reference policies alike (level: --levels, max_cycles: --max-cycles)",
    )
    parser.add_argument("--workers", type=int, default=2, help="runs at once (one process and one thread each)")
    parser.add_argument("--runs", default="logs/escort_learning", help="folder of the finished runs (resumable)")
    parser.add_argument("--out", default=str(DEFAULT_OUT), help="the page (PNGs and the raw JSON beside it)")
    parser.add_argument("--render-only", action="store_true", help="render the page from the finished runs")
    parser.add_argument(
        "--records-from",
        nargs="+",
        default=[],
        metavar="PAGE_JSON",
        help="earlier pages' JSON files whose runs of --levels and --seeds count as finished (trained on another "
        "machine or in another session): each record this runs folder lacks is written into it, when its settings "
        "are this command's (else one error naming them); the page names the imported runs",
    )
    parser.add_argument(
        "--warm-start",
        type=int,
        default=0,
        metavar="EPISODES",
        help="beyond the paper: first clone this many scripted episodes (training-side seeds); 0: none",
    )
    parser.add_argument("--warm-start-epochs", type=int, default=10, help="behaviour-cloning epochs")
    parser.add_argument(
        "--dagger-rounds",
        type=int,
        default=0,
        help="after cloning, DAgger rounds (the clone plays, the scripted policy labels)",
    )
    parser.add_argument("--dagger-episodes", type=int, default=16, help="the clone's episodes per DAgger round")
    parser.add_argument(
        "--curriculum",
        nargs="+",
        default=None,
        metavar="STAGE",
        help="train through these stages, level[:key=value,...] (Stage's max_steps, threshold, metric, window, "
        "min_steps), in the full mission's action space; the last stage's level is the one of --levels, on which "
        "the run is evaluated. E.g. recon:max_steps=200000 jam3:max_steps=200000 full",
    )
    parser.add_argument("--note", default="", help="a paragraph about the runs, printed on the page")
    parser.add_argument(
        "--export",
        metavar="FOLDER",
        default=None,
        help="copy the finished runs of --levels and --seeds into FOLDER in the RL Zoo's layout (ma2dbt/EscortEnv-v0_<n>/, "
        "for python -m sb3_ma2dbt.evaluate -f FOLDER) and stop: no training, no page",
    )
    parser.add_argument(
        "--export-best",
        action="store_true",
        help="with --export: the point each run chose on its validation seeds (--validation-episodes), not its final policy",
    )
    return parser


def page_argv(argv: list[str]) -> list[str]:
    """The command line a page shows: what made its numbers, less ``--note``, ``--render-only`` and ``--records-from``.

    The page's command trains every run from scratch on a machine without the runs folder: the imported records'
    pages are named on the page instead.

    :param argv: the command's arguments
    :return: them, less the note, the re-render flag and the imported pages
    """
    shown = [a for i, a in enumerate(argv) if a != "--note" and (i == 0 or argv[i - 1] != "--note")]
    shown = [a for a in shown if not a.startswith(("--note=", "--records-from=")) and a != "--render-only"]
    if "--records-from" in shown:  # the flag and its files, up to the next option
        start = shown.index("--records-from")
        end = next((i for i in range(start + 1, len(shown)) if shown[i].startswith("--")), len(shown))
        shown = shown[:start] + shown[end:]
    return shown


def _unfinished(every: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """The runs of the command that are not finished with these settings (a finished one with others trains again).

    :param every: every (level, seed) task of the command (:func:`_every_task`)
    :return: the tasks to train
    """
    tasks = []
    for task in every:
        path = pathlib.Path(task["path"])
        if path.exists():
            if same_settings(json.loads(path.read_text()), task):
                continue
            print(f"{path}: settings differ from this command; training again")
        tasks.append(task)
    return tasks


def import_records(pages: list[str], tasks: list[dict[str, Any]], runs: pathlib.Path) -> list[pathlib.Path]:
    """Write the finished runs that earlier pages recorded into the runs folder, where it has none (``--records-from``).

    A page's JSON holds every run's whole record (settings, curve, chosen point); written as
    ``<runs>/<level>/seed_<s>.json`` it counts as finished, so that seeds trained on several machines or in several
    sessions render as one page. A record is imported only when its settings are the command's task for that
    level and seed; a page that records the run with other settings, or two pages that record it differently, are
    refused. The runs folder's own record of a run is kept.

    :param pages: the pages' JSON files
    :param tasks: every (level, seed) task of the command (:func:`_every_task`)
    :param runs: the runs folder
    :return: the records written
    :raises ValueError: naming the page, the run and the settings that differ
    """
    wanted = {(t["level"], int(t["seed"])): t for t in tasks}
    chosen: dict[tuple[str, int], tuple[str, dict[str, Any]]] = {}
    for page in pages:
        try:
            records = json.loads(pathlib.Path(page).read_text())["runs"]
        except (OSError, ValueError, KeyError, TypeError) as error:
            raise ValueError(f"--records-from {page}: not an escort_learning page's JSON ({error})") from error
        for record in records:
            key = (record.get("level"), int(record.get("seed", -1)))
            if key not in wanted:
                continue
            task = wanted[key]
            differ = settings_differ(record, task)
            if differ:
                shown = ", ".join(f"{k}: {record.get(k)!r} there, {task.get(k)!r} here" for k in differ)
                raise ValueError(f"--records-from {page}: run ({key[0]}, seed {key[1]}) has other settings ({shown})")
            if key in chosen and chosen[key][1]["curve"] != record["curve"]:
                first = chosen[key][0]
                raise ValueError(f"--records-from: {first} and {page} record run ({key[0]}, seed {key[1]}) differently")
            chosen.setdefault(key, (page, record))
    written = []
    for key, (page, record) in sorted(chosen.items()):
        path = pathlib.Path(wanted[key]["path"])
        if path.exists():
            continue  # this folder's own run
        record = relocated(record, runs)
        record["imported_from"] = record.get("imported_from", page)  # the page that first recorded it
        path.parent.mkdir(parents=True, exist_ok=True)
        write_atomic(path, json.dumps({**record, "path": str(path)}, indent=1))
        written.append(path)
    return written


def _every_task(
    args: argparse.Namespace, hyperparams: dict[str, Any], env_kwargs: dict[str, Any], curriculum: list[dict[str, Any]]
) -> list[dict[str, Any]]:
    """Every (level, seed) run of the command with its settings, finished or not.

    :param args: the parsed command line
    :param hyperparams: MA2DBT's arguments
    :param env_kwargs: the env's arguments
    :param curriculum: the stages (empty: none)
    :return: one task per (level, seed)
    """
    tasks = []
    for level in args.levels:
        for seed in args.seeds:
            path = pathlib.Path(args.runs) / level / f"seed_{seed}.json"
            task = {
                "level": level,
                "seed": seed,
                "budget": args.budget,
                "eval_every": args.eval_every,
                "eval_episodes": args.eval_episodes,
                "n_envs": args.n_envs,
                "hyperparams": hyperparams,
                "env_kwargs": env_kwargs,
                "path": str(path),
            }
            if args.validation_episodes:  # absent when off, so runs from before the option keep their settings
                task["validation_episodes"] = args.validation_episodes
            if curriculum:  # likewise absent without a curriculum
                task["curriculum"] = curriculum
            if args.warm_start:
                task["warm_start"] = {"episodes": args.warm_start, "epochs": args.warm_start_epochs}
                if args.dagger_rounds:
                    task["warm_start"].update(dagger_rounds=args.dagger_rounds, dagger_episodes=args.dagger_episodes)
            tasks.append(task)
    return tasks


def relocated(record: dict[str, Any], runs: pathlib.Path) -> dict[str, Any]:
    """A run's record with its file names under ``runs`` as this command names the folder.

    A record names its files (``path``, ``train_log``, ``best.zip``) as the training command named the runs folder,
    often an absolute path on the machine that trained it; the page's JSON should name them as the page's command
    does (relative to the repository, so that anyone's ``--render-only`` finds them), also after the folder moved.

    :param record: the record as stored (``<runs>/<level>/seed_<s>.json``)
    :param runs: the runs folder as given on this command line
    :return: a copy whose file names start with ``runs`` (names outside the stored folder are kept)
    """
    stored = pathlib.Path(record["path"]).parent.parent

    def move(name: str) -> str:
        try:
            return str(runs / pathlib.Path(name).relative_to(stored))
        except ValueError:
            return name

    record = {**record, "path": move(record["path"])}
    if "train_log" in record:
        record["train_log"] = move(record["train_log"])
    if "best" in record:
        record["best"] = {**record["best"], "zip": move(record["best"]["zip"])}
    return record


def main(argv: list[str] | None = None) -> None:
    """Train what is missing, then write the page.

    :param argv: command-line arguments (None: ``sys.argv``)
    """
    argv = list(sys.argv[1:] if argv is None else argv)
    parser = _parser()
    args = parser.parse_args(argv)
    try:
        hyperparams = parse_hyperparams(args.hyperparams)
        env_kwargs = {"max_cycles": args.max_cycles, **check_env_kwargs(parse_hyperparams(args.env_kwargs))}
        curriculum = [parse_stage(text) for text in args.curriculum] if args.curriculum else []
    except ValueError as error:
        parser.error(str(error))
    if curriculum:
        if args.levels != [curriculum[-1]["level"]]:
            parser.error(
                f"--curriculum ends on {curriculum[-1]['level']!r}: pass --levels {curriculum[-1]['level']} (the level "
                f"its runs are evaluated on), not {' '.join(args.levels)}"
            )
        if args.warm_start:
            parser.error("--curriculum and --warm-start do not go together (the clone would learn one level's actions)")
    runs = pathlib.Path(args.runs)
    if args.export is not None:
        for level in args.levels:
            for seed in args.seeds:
                record = runs / level / f"seed_{seed}.json"
                try:
                    print(f"{record} -> {export_run(record, args.export, best=args.export_best)}")
                except (FileNotFoundError, ValueError) as error:
                    parser.error(str(error))
        return
    every = _every_task(args, hyperparams, env_kwargs, curriculum)
    if args.records_from:
        try:
            for path in import_records(args.records_from, every, runs):
                print(f"imported {path}")
        except ValueError as error:
            parser.error(str(error))
    tasks = _unfinished(every)
    if tasks and not args.render_only:
        print(f"training {len(tasks)} runs with {args.workers} workers ...", flush=True)
        with worker_pool(args.workers) as pool:
            for finished in futures.as_completed([pool.submit(_run_and_store, t) for t in tasks]):
                print("finished", finished.result(), flush=True)
    records = []
    for level in args.levels:
        for seed in args.seeds:
            path = runs / level / f"seed_{seed}.json"
            if path.exists():
                records.append(relocated(json.loads(path.read_text()), runs))
    if not records:
        raise SystemExit("no finished runs to render")
    refs = {}
    for level in sorted({r["level"] for r in records}):
        episodes, kwargs = records[0]["eval_episodes"], records[0]["env_kwargs"]
        refs[level] = {
            "random": evaluate("random", level, episodes, kwargs),
            "scripted": evaluate_scripted(level, episodes, kwargs),
        }
    out = pathlib.Path(args.out)
    shown = page_argv(argv)
    page = render(records, refs, shown, out, note=args.note)
    out.parent.mkdir(parents=True, exist_ok=True)
    write_atomic(out, page)
    write_atomic(out.with_suffix(".json"), json.dumps({"runs": records, "references": refs}, indent=1))
    print(page)


if __name__ == "__main__":
    main()
