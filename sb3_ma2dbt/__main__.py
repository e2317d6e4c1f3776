"""``python -m sb3_ma2dbt``: train MA2DBT with a progress bar, then show what it learned on held-out seeds.

The default is the escort mission's reconnaissance level (``EscortEnv-v0``, ``level="recon"``: find and
cross-locate the radars that cover the release point; thesis 6.3.2): MA2DBT trains on ``--n-envs`` batched
copies, then the trained policy (sampled and deterministic), a uniformly random policy (among the allowed
options) and the scripted policy each play one episode on the same held-out evaluation seeds (1,000,000 and
up, never used in training), with action masks. The table shows the located radars, the success rate (every
covering radar located) and the return, each as the mean ± the sample std (ddof = 1) over the episodes.

``--level`` picks another escort level (``jam3``, ``jam6``, ``full``); ``--env`` another registered env, where
the trained policy's return is compared with the random policy's.
"""

from __future__ import annotations

import argparse
import time
from typing import Any

import gymnasium as gym
import numpy as np
import torch as th
from stable_baselines3.common.env_util import make_vec_env
from stable_baselines3.common.vec_env import VecEnv, VecMonitor

import envs
from sb3_ma2dbt import MA2DBT
from sb3_ma2dbt.common.benchmark_settings import EntryFormat, Section, benchmark_settings, split_entry
from sb3_ma2dbt.common.evaluation import evaluate_batch, model_batch_act, random_batch_act, sample_std

ESCORT_ID = "EscortEnv-v0"
#: First evaluation seed (training seeds are ``seed · 1000 + i``, far below).
EVAL_SEED = 1_000_000
#: What the main job reads of its entry: the RL Zoo keys n_envs (the default of ``--n-envs``), policy and
#: policy_kwargs, and MA2DBT's arguments.
_ENTRY_FORMAT = EntryFormat(
    reader="the main job",
    zoo_keys=frozenset({"n_envs", "policy", "policy_kwargs"}),
    instead={"n_timesteps": "the budget is --timesteps", "env_kwargs": "the escort level is --level"},
)
#: The section ``main_job`` of ``zoo_configs/benchmarks.yml`` (one entry, ``ma2dbt`` on ``EscortEnv-v0``), read and
#: checked at import; its settings train on any ``--env``.
SETTINGS: dict[str, dict[str, dict[str, Any]]] = benchmark_settings(
    "main_job", {"ma2dbt": Section(MA2DBT, (ESCORT_ID,), zoo_name="ma2dbt")}, _ENTRY_FORMAT
)
_ZOO_SETTINGS, _ARGUMENTS = split_entry(SETTINGS["ma2dbt"][ESCORT_ID])
#: MA2DBT's arguments of the main job (its defaults otherwise), from ``zoo_configs/benchmarks.yml``; why these:
#: ``docs/performance.md``, "The main job's settings"; what they learn on the escort levels:
#: ``docs/results/escort_learning.md``.
MAIN_JOB_SETTINGS: dict[str, Any] = _ARGUMENTS
#: The policy of the main job's entry.
MAIN_JOB_POLICY: str = _ZOO_SETTINGS["policy"]
#: Env copies of the main job's entry: the default of ``--n-envs``.
MAIN_JOB_N_ENVS: int = _ZOO_SETTINGS["n_envs"]
#: Columns of the escort table per level: (metric key, header).
ESCORT_COLUMNS = {
    "recon": [("located_radars", "located radars"), ("success", "success"), ("return", "return")],
    "jam3": [("completion", "completion"), ("jamming_efficiency", "jamming eff."), ("return", "return")],
    "jam6": [("completion", "completion"), ("jamming_efficiency", "jamming eff."), ("return", "return")],
    "full": [("located_radars", "located radars"), ("completion", "completion"), ("return", "return")],
}


def _escort_venv(copies: int, seed: int, level: str) -> VecEnv:
    from envs.escort import EscortVecEnv

    return EscortVecEnv(copies, seed=seed, level=level)


def _scripted(level: str, episodes: int) -> list[dict[str, float]]:
    from sb3_ma2dbt.common.evaluation import ScriptedActor, evaluate_actor

    env = gym.make(ESCORT_ID, level=level)
    results = evaluate_actor(ScriptedActor(), env, [EVAL_SEED + j for j in range(episodes)])
    env.close()
    return [r.values for r in results]


def _row(label: str, results: list[dict[str, float]], keys: list[tuple[str, str]]) -> str:
    cells = []
    for key, _ in keys:
        values = np.array([r[key] for r in results])
        cells.append(f"{values.mean():7.2f} ± {sample_std(values):5.2f}")
    return f"{label:<24}" + "".join(f"{c:>18}" for c in cells)


class _HelpFormatter(argparse.RawDescriptionHelpFormatter, argparse.ArgumentDefaultsHelpFormatter):
    """The module docstring as written, and every option's default in ``--help``."""


def main(argv: list[str] | None = None) -> None:
    """Parse the arguments, train, evaluate and print the result.

    :param argv: command-line arguments (None: ``sys.argv``)
    """
    parser = argparse.ArgumentParser(prog="python -m sb3_ma2dbt", description=__doc__, formatter_class=_HelpFormatter)
    parser.add_argument("--env", default=ESCORT_ID, help="registered env id")
    parser.add_argument("--level", default="recon", choices=list(ESCORT_COLUMNS), help="escort level (EscortEnv-v0)")
    parser.add_argument("--timesteps", type=int, default=20_000, help="training budget in team-steps")
    parser.add_argument("--n-envs", type=int, default=MAIN_JOB_N_ENVS, help="parallel training envs")
    parser.add_argument("--seed", type=int, default=0, help="training seed")
    parser.add_argument("--eval-episodes", type=int, default=16, help="evaluation episodes (seeds 1,000,000 and up)")
    parser.add_argument("--save", default=None, help="save the trained model to this zip")
    parser.add_argument(
        "--num-threads",
        type=int,
        default=1,
        help="torch threads (0 or less: torch's default, one per core); one thread keeps a busy machine from "
        "slowing training many times over (docs/results/threads.md)",
    )
    args = parser.parse_args(argv)
    if args.num_threads > 0:
        th.set_num_threads(args.num_threads)
    if args.env not in gym.registry:
        parser.error(f"unknown env id {args.env!r}; registered by this package: {sorted(envs.ENV_MODULES)}")
    escort = args.env == ESCORT_ID
    where = f"{args.env} (level {args.level!r})" if escort else args.env
    print(
        f"Training MA2DBT on {where} for {args.timesteps:,} team-steps "
        f"({args.n_envs} envs, seed {args.seed}, {th.get_num_threads()} torch threads; settings {MAIN_JOB_SETTINGS})"
    )
    if escort:
        train_env = _escort_venv(args.n_envs, args.seed * 1000, args.level)
    else:
        train_env = make_vec_env(args.env, n_envs=args.n_envs, seed=args.seed * 1000)
    model = MA2DBT(MAIN_JOB_POLICY, VecMonitor(train_env), seed=args.seed, **MAIN_JOB_SETTINGS)
    start = time.perf_counter()
    model.learn(args.timesteps, progress_bar=True)
    elapsed = time.perf_counter() - start
    if args.save:
        model.save(args.save)
    print(f"trained in {elapsed:.0f} s ({args.timesteps / elapsed:.0f} team-steps/s)")

    def venv() -> VecEnv:
        if escort:
            return _escort_venv(args.eval_episodes, EVAL_SEED, args.level)
        return make_vec_env(args.env, n_envs=args.eval_episodes, seed=EVAL_SEED)

    probe = venv()
    nvec, n_agents = probe.get_attr("nvec_agent")[0], probe.get_attr("n_agents")[0]
    rows = [
        ("MA2DBT (sampled)", evaluate_batch(model_batch_act(model, deterministic=False), venv())),
        ("MA2DBT (deterministic)", evaluate_batch(model_batch_act(model, deterministic=True), venv())),
        ("random", evaluate_batch(random_batch_act(nvec, n_agents, seed=EVAL_SEED), probe)),
    ]
    if escort:
        rows.append(("scripted", _scripted(args.level, args.eval_episodes)))
    keys = ESCORT_COLUMNS[args.level] if escort else [("return", "return")]
    print(f"\n{args.eval_episodes} held-out episodes (seeds {EVAL_SEED:,} ...), action masks on; mean ± std:")
    print(f"{'policy':<24}" + "".join(f"{header:>18}" for _, header in keys))
    for label, results in rows:
        print(_row(label, results, keys))


if __name__ == "__main__":
    main()
