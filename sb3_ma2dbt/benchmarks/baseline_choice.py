"""``python -m sb3_ma2dbt.benchmarks.baseline_choice``: which advantage baseline should MA2DBT default to?

Every baseline of :data:`sb3_ma2dbt.ma2dbt.baselines.BASELINES` (or those of ``--baselines``) trains MA2DBT with
the same settings, ``--seeds`` runs of ``--budget`` decisions each, and is evaluated with stochastic actions on
seeds separate from training.

* A toy env (default Go Together): :mod:`sb3_ma2dbt.benchmarks.toy_learning`'s settings (its section ``ma2dbt`` of
  ``zoo_configs/toy_learning.yml``; split view, k = 1), 20 evaluation episodes on seeds 10000–10019. Writes
  ``docs/results/baseline_choice.md``.
* ``--env EscortEnv-v0``: the escort mission at ``--level`` with episodes of ``--max-cycles`` steps,
  :data:`ESCORT_KWARGS` and :data:`ESCORT_N_ENVS` (the paper's actor and critic learning rates and minibatch, 8 env
  copies; section ``baseline_choice`` of ``zoo_configs/benchmarks.yml``, read and checked at import),
  ``--eval-episodes`` episodes on seeds 10000, 10001, …; the table adds the env's episode metrics
  (``success``, ``located_fraction``, ``jamming_efficiency``). Writes ``docs/results/baseline_choice_escort.md``.
"""

from __future__ import annotations

import argparse
import time
from typing import Any

import numpy as np
import torch as th
from stable_baselines3.common.env_util import make_vec_env

from sb3_ma2dbt.benchmarks.toy_learning import EVAL_SEEDS, evaluate, make_model, random_returns, settings
from sb3_ma2dbt.common.benchmark_settings import EntryFormat, Section, benchmark_settings, split_entry
from sb3_ma2dbt.common.evaluation import Actor, ModelActor, RandomActor, episode_means, play, sample_std
from sb3_ma2dbt.common.save_util import write_page
from sb3_ma2dbt.info import markdown
from sb3_ma2dbt.ma2dbt import MA2DBT
from sb3_ma2dbt.ma2dbt.baselines import BASELINES

#: What the benchmark reads of its escort entry: the RL Zoo keys n_envs, policy and policy_kwargs, and MA2DBT's
#: arguments (the baseline is each row's, the level and episode length are the command line's).
_ENTRY_FORMAT = EntryFormat(
    reader="the baseline-choice benchmark",
    zoo_keys=frozenset({"n_envs", "policy", "policy_kwargs"}),
    instead={
        "n_timesteps": "the budget is --budget",
        "env_kwargs": "the escort level and episode length are --level and --max-cycles",
    },
)
#: The section ``baseline_choice`` of ``zoo_configs/benchmarks.yml`` (MA2DBT on the escort env), read and checked at
#: import. The toy envs' settings are :mod:`sb3_ma2dbt.benchmarks.toy_learning`'s.
SETTINGS: dict[str, dict[str, dict[str, Any]]] = benchmark_settings(
    "baseline_choice", {"ma2dbt": Section(MA2DBT, ("EscortEnv-v0",), zoo_name="ma2dbt")}, _ENTRY_FORMAT
)
_ESCORT_ZOO, _ESCORT_ARGUMENTS = split_entry(SETTINGS["ma2dbt"]["EscortEnv-v0"])
#: MA2DBT's settings on the escort env: the paper's actor lr 1e-3, critic lr 1e-4 and minibatches of 256
#: team-steps (zoo_configs/ma2dbt.yml); the baseline is each row's.
ESCORT_KWARGS: dict[str, Any] = _ESCORT_ARGUMENTS
#: Env copies on the escort env: 8 instead of the paper's 16 (two cores).
ESCORT_N_ENVS: int = _ESCORT_ZOO["n_envs"]
#: The policy on the escort env.
ESCORT_POLICY: str = _ESCORT_ZOO["policy"]
#: Episode metrics reported per baseline on the escort env.
ESCORT_METRICS = ("success", "located_fraction", "jamming_efficiency")


def run_escort(args: argparse.Namespace) -> None:
    """Every baseline × seed on the escort env; print the table and write the page.

    :param args: the parsed command line
    """
    env_kwargs = {"level": args.level, "max_cycles": args.max_cycles}
    keys = ("return", *ESCORT_METRICS)
    eval_seeds = range(10_000, 10_000 + args.eval_episodes)

    def scores(actor: Actor) -> dict[str, float]:
        """The actor's mean return and metrics over the evaluation episodes."""
        return episode_means(play(actor, "EscortEnv-v0", eval_seeds, env_kwargs), keys)

    rows = []
    for baseline in args.baselines:
        per_seed, seconds = [], []
        for seed in args.seeds:
            start = time.perf_counter()
            venv = make_vec_env("EscortEnv-v0", n_envs=ESCORT_N_ENVS, seed=seed, env_kwargs=env_kwargs)
            model = MA2DBT(ESCORT_POLICY, venv, baseline=baseline, seed=seed, device="cpu", **ESCORT_KWARGS)
            model.learn(args.budget)
            seconds.append(time.perf_counter() - start)
            per_seed.append(scores(ModelActor(model, deterministic=False)))
            print(f"{baseline} seed {seed}: {per_seed[-1]} ({seconds[-1]:.0f} s)", flush=True)
        rows.append((baseline, per_seed, seconds))
    random = scores(RandomActor(12_345))
    head = " | ".join(f"{k} (mean ± std over seeds)" for k in keys)
    lines = [f"| baseline | {head} | returns per seed | train s (mean) |", "|---|" + "---|" * (len(keys) + 2)]
    for baseline, per_seed, seconds in rows:
        columns = {k: [s[k] for s in per_seed] for k in keys}
        cells = " | ".join(f"{np.mean(v):.3f} ± {sample_std(v):.3f}" for v in columns.values())
        returns = ", ".join(f"{s['return']:.2f}" for s in per_seed)
        lines.append(f"| {baseline} | {cells} | {returns} | {np.mean(seconds):.0f} |")
    lines.append("| (random policy) | " + " | ".join(f"{random[k]:.3f}" for k in keys) + " | | |")
    table = "\n".join(lines)
    print(table)
    seeds = " ".join(map(str, args.seeds))
    command = (
        f"python -m sb3_ma2dbt.benchmarks.baseline_choice --env EscortEnv-v0 --level {args.level} "
        f"--max-cycles {args.max_cycles} --budget {args.budget} --seeds {seeds} --eval-episodes {args.eval_episodes} "
        f"--baselines {' '.join(args.baselines)}"
    )
    page = f"""# Choosing MA2DBT's default baseline: the escort env

Command: `{command}`

MA2DBT (DeLighT, split view, width 64, one block) with each advantage baseline on `EscortEnv-v0`
(level `{args.level}`, episodes of {args.max_cycles} steps, 6 UAVs, paper sub-actions), {args.budget} team-steps per
run, {ESCORT_N_ENVS} env copies, {ESCORT_KWARGS}; critic λ 0.8, τ 0.01; training seeds {args.seeds}.
Evaluation: {args.eval_episodes} episodes on seeds 10000–{10_000 + args.eval_episodes - 1} (not used in training),
stochastic actions with the env's masks; each cell is the mean over training seeds of a run's mean over episodes,
± the sample standard deviation (ddof = 1) over training seeds. The return is the team reward summed over an
episode. The random policy takes each sub-action uniformly among the options its mask allows (`RandomActor`, seed 12345).

{table}

## Machine

{markdown()}
"""
    out = write_page(args.out or "docs/results/baseline_choice_escort.md", page)
    print(f"wrote {out}")


def main(argv: list[str] | None = None) -> None:
    """Train every baseline × seed, print the table and write the page.

    :param argv: command-line arguments
    """
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--env", default="GoTogether-v0")
    parser.add_argument("--budget", type=int, default=8192)
    parser.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    parser.add_argument("--baselines", nargs="+", default=list(BASELINES), choices=list(BASELINES))
    parser.add_argument("--level", default="full", help="escort env only: the task level")
    parser.add_argument("--max-cycles", type=int, default=1000, help="escort env only: episode length")
    parser.add_argument("--eval-episodes", type=int, default=10, help="escort env only")
    parser.add_argument("--out", default=None, help="the page (default: docs/results/baseline_choice[_escort].md)")
    args = parser.parse_args(argv)
    th.set_num_threads(1)
    if args.env == "EscortEnv-v0":
        run_escort(args)
        return
    rows = []
    for baseline in args.baselines:
        scores, seconds = [], []
        for seed in args.seeds:
            start = time.perf_counter()
            model = make_model("ma2dbt", args.env, 1, seed, baseline=baseline).learn(args.budget)
            seconds.append(time.perf_counter() - start)
            scores.append(float(evaluate(model, args.env, 1).mean()))
            print(f"{baseline} seed {seed}: {scores[-1]:.2f} ({seconds[-1]:.0f} s)", flush=True)
        rows.append((baseline, scores, seconds))
    random = float(random_returns(args.env, 1).mean())
    lines = ["| baseline | return (mean ± std over seeds) | per seed | train s (mean) |", "|---|---|---|---|"]
    for baseline, scores, seconds in rows:
        per_seed = ", ".join(f"{s:.2f}" for s in scores)
        mean_std = f"{np.mean(scores):.2f} ± {sample_std(scores):.2f}"
        lines.append(f"| {baseline} | {mean_std} | {per_seed} | {np.mean(seconds):.0f} |")
    lines.append(f"| (random policy) | {random:.2f} | | |")
    table = "\n".join(lines)
    print(table)
    seeds = " ".join(map(str, args.seeds))
    toy_settings = {key: value for key, value in settings("ma2dbt", args.env, 1).items() if key != "baseline"}
    page = f"""# Choosing MA2DBT's default baseline

Command: `python -m sb3_ma2dbt.benchmarks.baseline_choice --env {args.env} --budget {args.budget} --seeds {seeds}`

MA2DBT with each advantage baseline on `{args.env}` (k = 1, split view), {args.budget} decisions per run with the
toy benchmark's settings (`zoo_configs/toy_learning.yml`, section `ma2dbt`: `{toy_settings}`, the baseline replaced;
MA2DBT's defaults otherwise: critic lr 1e-4, λ 0.8, τ 0.01); training seeds {args.seeds}; evaluation: mean return of
{len(EVAL_SEEDS)} stochastic episodes on seeds {EVAL_SEEDS[0]}–{EVAL_SEEDS[-1]}; ± is the sample standard deviation
(ddof = 1) over training seeds.

{table}

## Machine

{markdown()}
"""
    out = write_page(args.out or "docs/results/baseline_choice.md", page)
    print(f"wrote {out}")


if __name__ == "__main__":
    main()
