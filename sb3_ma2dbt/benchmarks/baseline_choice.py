"""``python -m sb3_ma2dbt.benchmarks.baseline_choice``: which advantage baseline should MA2DBT default to?

Every baseline of :data:`sb3_ma2dbt.common.baselines.BASELINES` trains MA2DBT with the same settings
(:mod:`sb3_ma2dbt.benchmarks.toy_learning`'s, split view, k = 1) on Go Together, ``--seeds`` runs of ``--budget``
decisions each; evaluation: stochastic actions, 20 episodes on seeds 10000–10019 (separate from training).
Writes ``docs/results/baseline_choice.md``.
"""

from __future__ import annotations

import argparse
import pathlib
import time

import numpy as np
import torch as th

from sb3_ma2dbt.benchmarks.toy_learning import evaluate, make_model, random_returns
from sb3_ma2dbt.common.baselines import BASELINES
from sb3_ma2dbt.info import markdown


def main(argv: list[str] | None = None) -> None:
    """Train every baseline × seed, print the table and write the page.

    :param argv: command-line arguments
    """
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--env", default="GoTogether-v0")
    parser.add_argument("--budget", type=int, default=8192)
    parser.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    parser.add_argument("--out", default="docs/results/baseline_choice.md")
    args = parser.parse_args(argv)
    th.set_num_threads(1)
    rows = []
    for baseline in BASELINES:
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
        lines.append(f"| {baseline} | {np.mean(scores):.2f} ± {np.std(scores):.2f} | {per_seed} | {np.mean(seconds):.0f} |")
    lines.append(f"| (random policy) | {random:.2f} | | |")
    table = "\n".join(lines)
    print(table)
    seeds = " ".join(map(str, args.seeds))
    page = f"""# Choosing MA2DBT's default baseline

Command: `python -m sb3_ma2dbt.benchmarks.baseline_choice --env {args.env} --budget {args.budget} --seeds {seeds}`

MA2DBT with each advantage baseline on `{args.env}` (k = 1, split view), {args.budget} decisions per run with the
settings of `sb3_ma2dbt/benchmarks/toy_learning.py` (8 env copies, n_steps 64, batch 128, 10 epochs, lr 2e-4,
d_model 32; critic lr 1e-4, λ 0.8, τ 0.01); training seeds {args.seeds}; evaluation: mean return of 20 stochastic
episodes on seeds 10000–10019.

{table}

## Machine

{markdown()}
"""
    out = pathlib.Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(page)
    print(f"wrote {out}")


if __name__ == "__main__":
    main()
