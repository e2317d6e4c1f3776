"""``python -m sb3_ma2dbt.benchmarks.coordination``: MA2DBT vs independent heads on the coordination game.

The coordination game (``envs/coordination.py``) chains climbing games over sub-actions within and across
agents; its optimum is 1 per step. Rows: MA2DBT with DeLighT and vanilla blocks, and SB3 PPO with
independent MultiDiscrete heads over the flattened team observation (the "independent-heads policy" of
issue 2). Same budget, same envs, same evaluation (deterministic, 20 episodes on seeds 10_000…10_019,
separate from the training seeds). Writes ``docs/results/coordination.md``. The rows' hyperparameters: the section
``coordination`` of ``zoo_configs/benchmarks.yml`` (:data:`SETTINGS`, read and checked at import).
"""

from __future__ import annotations

import argparse
import time
from typing import Any

import numpy as np
import torch as th
from stable_baselines3 import PPO
from stable_baselines3.common.base_class import BaseAlgorithm
from stable_baselines3.common.env_util import make_vec_env

from sb3_ma2dbt import MA2DBT
from sb3_ma2dbt.common.benchmark_settings import EntryFormat, Section, benchmark_settings, split_entry
from sb3_ma2dbt.common.evaluation import ModelActor, play, sample_std
from sb3_ma2dbt.common.save_util import write_page
from sb3_ma2dbt.info import markdown

EVAL_SEEDS = range(10_000, 10_020)
ENV_ID = "CoordinationGame-v0"
#: Row of the table → the class it trains (SB3's PPO: independent MultiDiscrete heads).
ALGORITHMS: dict[str, type[BaseAlgorithm]] = {"ma2dbt-delight": MA2DBT, "ma2dbt-vanilla": MA2DBT, "ppo": PPO}
#: What the benchmark reads of an entry: n_envs (DummyVecEnv copies), policy, policy_kwargs and the arguments.
_ENTRY_FORMAT = EntryFormat(
    reader="the coordination benchmark",
    zoo_keys=frozenset({"n_envs", "policy", "policy_kwargs"}),
    instead={"n_timesteps": "the budget is --budget", "env_kwargs": "the game's kwargs are the command line's"},
    section_kind="row",
)
#: The section ``coordination`` of ``zoo_configs/benchmarks.yml``: row → ``CoordinationGame-v0`` → entry.
SETTINGS: dict[str, dict[str, dict[str, Any]]] = benchmark_settings(
    "coordination", {row: Section(cls, (ENV_ID,)) for row, cls in ALGORITHMS.items()}, _ENTRY_FORMAT
)


def make_model(algo: str, env_kwargs: dict, seed: int) -> BaseAlgorithm:
    """An untrained model of one row on its entry's DummyVecEnv copies (4) of ``CoordinationGame-v0``.

    :param algo: a row of :data:`SETTINGS` (``"ma2dbt-delight"``, ``"ma2dbt-vanilla"`` or ``"ppo"``)
    :param env_kwargs: kwargs of ``CoordinationGame-v0``
    :param seed: training seed
    :return: the model
    """
    zoo, kwargs = split_entry(SETTINGS[algo][ENV_ID])
    venv = make_vec_env(ENV_ID, n_envs=zoo["n_envs"], seed=seed, env_kwargs=env_kwargs)
    return ALGORITHMS[algo](zoo["policy"], venv, seed=seed, device="cpu", **kwargs)


def train(algo: str, env_kwargs: dict, budget: int, seed: int) -> BaseAlgorithm:
    """Train one model (:func:`make_model`) for ``budget`` team-steps.

    :param algo: ``"ma2dbt-delight"``, ``"ma2dbt-vanilla"`` or ``"ppo"``
    :param env_kwargs: kwargs of ``CoordinationGame-v0``
    :param budget: team-steps
    :param seed: training seed
    :return: the model
    """
    return make_model(algo, env_kwargs, seed).learn(budget)


def evaluate(model: BaseAlgorithm, env_kwargs: dict) -> float:
    """Mean reward per step of the deterministic policy over :data:`EVAL_SEEDS`.

    :param model: the trained model
    :param env_kwargs: kwargs of ``CoordinationGame-v0``
    :return: the mean over episodes of each episode's return divided by its length
    """
    results = play(ModelActor(model, deterministic=True), "CoordinationGame-v0", EVAL_SEEDS, env_kwargs)
    return float(np.mean([r.values["return"] / r.values["length"] for r in results]))


def main(argv: list[str] | None = None) -> None:
    """Run every algorithm × seed, print the table and write the page.

    :param argv: command-line arguments
    """
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--budget", type=int, default=20_000)
    parser.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    parser.add_argument("--n-agents", type=int, default=2)
    parser.add_argument("--n-sub", type=int, default=2)
    parser.add_argument("--n-contexts", type=int, default=3)
    parser.add_argument("--no-trap", action="store_true", help="only agreements pay (CoordinationGame trap=False)")
    parser.add_argument("--out", default="docs/results/coordination.md")
    args = parser.parse_args(argv)
    th.set_num_threads(1)
    env_kwargs = {"n_agents": args.n_agents, "n_sub": args.n_sub, "n_contexts": args.n_contexts, "trap": not args.no_trap}
    rows = []
    for algo in ALGORITHMS:
        scores, seconds = [], []
        for seed in args.seeds:
            start = time.perf_counter()
            model = train(algo, env_kwargs, args.budget, seed)
            seconds.append(time.perf_counter() - start)
            scores.append(evaluate(model, env_kwargs))
            print(f"{algo} seed {seed}: {scores[-1]:.3f} per step ({seconds[-1]:.0f} s)", flush=True)
        rows.append((algo, scores, seconds))
    lines = [
        "| algorithm | reward per step (mean ± std) | per seed | optimum reached (≥ 0.99) | train s (mean) |",
        "|---|---|---|---|---|",
    ]
    for algo, scores, seconds in rows:
        per_seed = ", ".join(f"{s:.3f}" for s in scores)
        hits = sum(s >= 0.99 for s in scores)
        mean_std = f"{np.mean(scores):.3f} ± {sample_std(scores):.3f}"
        lines.append(f"| {algo} | {mean_std} | {per_seed} | {hits}/{len(scores)} | {np.mean(seconds):.0f} |")
    table = "\n".join(lines)
    print(table)
    seeds = " ".join(map(str, args.seeds))
    command = (
        f"python -m sb3_ma2dbt.benchmarks.coordination --budget {args.budget} --seeds {seeds} "
        f"--n-agents {args.n_agents} --n-sub {args.n_sub} --n-contexts {args.n_contexts}"
        + (" --no-trap" if args.no_trap else "")
        + f" --out {args.out}"
    )
    game = (
        "only agreements pay (11, 7, 5 for all-0, all-1, all-2 on each edge; any deviation 0)"
        if args.no_trap
        else "a chain of climbing games; the independent learners' safe equilibrium is 5/11 ≈ 0.455"
    )
    page = f"""# Coordination game: MA2DBT vs independent heads

Command: `{command}`

`CoordinationGame-v0` with {args.n_agents} agents × {args.n_sub} sub-actions of 3 options, {args.n_contexts} context(s):
{game}; optimum 1.0 per step.
Budget {args.budget} team-steps per run on 4 DummyVecEnv copies, n_steps 16, batch 64, 10 epochs; training seeds
{args.seeds}; evaluation: deterministic, 20 episodes on seeds 10000–10019. PPO is SB3's `PPO("MlpPolicy")`
with independent MultiDiscrete heads over the flattened team observation (ent_coef 0.01, lr 5e-4).
MA2DBT: d_model 32, 1 block, default hyperparameters otherwise (baseline `gae`). ± is the sample standard
deviation (ddof = 1) over training seeds.

{table}

## Machine

{markdown()}
"""
    out = write_page(args.out, page)
    print(f"wrote {out}")


if __name__ == "__main__":
    main()
