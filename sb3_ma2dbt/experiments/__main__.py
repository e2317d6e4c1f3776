"""``python -m sb3_ma2dbt.experiments``: run a grid spec (resumable), or plot a grid's results.

Examples::

    python -m sb3_ma2dbt.experiments run experiments/fig5_go_together.yml --out results --workers 2
    python -m sb3_ma2dbt.experiments run experiments/fig5_go_together.yml --out results --scale 0.25
    python -m sb3_ma2dbt.experiments run experiments/escort_recon_algos.yml --out results --algos mappo
    python -m sb3_ma2dbt.experiments run SPEC.yml --out results --backend ray --ray-address auto
    python -m sb3_ma2dbt.experiments plot results/fig5_go_together
    python -m sb3_ma2dbt.experiments entropy results/fig8_baselines_toys

``run`` checks the whole spec first: an unknown key, algorithm, env, env kwarg or hyperparameter, a budget
≤ 0 or bad seeds is one line ``sb3-ma2dbt-experiments: error: …`` on stderr and exit status 2, before any
run starts. Killed at any moment and started again with the same command, it skips the finished runs
(those with ``result.json``), removes what the killed ones left, and completes the grid. Exit status 1
when a run failed (see ``DIR/<name>/failures.log``; running again retries it) or an extra is missing.
``--algos`` runs only some algorithms' runs (e.g. the cheap ones first); the same command without it later
finds them finished and runs the rest.
"""

from __future__ import annotations

import argparse
import os
import sys
from collections.abc import Sequence

from sb3_ma2dbt.common.extras import MissingExtraError
from sb3_ma2dbt.experiments.spec import SpecError

PROG = "sb3-ma2dbt-experiments"
#: Set it to see the traceback instead of one line.
TRACEBACK_VARIABLE = "SB3_MA2DBT_TRACEBACK"


def _parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="python -m sb3_ma2dbt.experiments", description=__doc__.split("\n\n")[0])
    commands = parser.add_subparsers(dest="command", required=True)
    run = commands.add_parser("run", help="run every unfinished run of a spec", description="Run a grid spec (resumable).")
    run.add_argument("spec", help="the YAML spec (experiments/*.yml)")
    run.add_argument("--out", required=True, help="output folder; the grid goes into OUT/<name>/")
    run.add_argument("--backend", choices=("local", "ray"), default="local", help="worker processes or Ray (default: local)")
    run.add_argument("--workers", type=int, default=None, help="parallel runs (local default 1; ray: cap on tasks in flight)")
    run.add_argument("--ray-address", default=None, help="Ray cluster address (default: start a local Ray)")
    run.add_argument("--scale", type=float, default=1.0, help="multiplies every budget (default 1.0: the spec's)")
    run.add_argument(
        "--algos", nargs="+", default=None, metavar="LABEL", help="run only these algorithms' runs (labels; default: all)"
    )
    run.add_argument("--dry-run", action="store_true", help="check the spec and list the runs, run nothing")
    run.add_argument("--no-progress", action="store_true", help="no progress bar")
    plot = commands.add_parser("plot", help="plot a grid's learning curves and aggregates", description="Plot a grid.")
    plot.add_argument("folder", help="the grid folder OUT/<name>")
    plot.add_argument("--metric", default=None, help="score column (default: the spec's metric, else return)")
    plot.add_argument("--reps", type=int, default=2000, help="bootstrap replications (default 2000)")
    entropy = commands.add_parser(
        "entropy", help="per-token entropy of each run's final policy", description="Entropy of a grid's policies."
    )
    entropy.add_argument("folder", help="the grid folder OUT/<name>")
    entropy.add_argument("--steps", type=int, default=200, help="decisions played per run (default 200)")
    entropy.add_argument("-o", "--out", default=None, help="also write the table to this Markdown file")
    return parser


def _run(args: argparse.Namespace) -> int:
    from pathlib import Path

    from sb3_ma2dbt.experiments.backends import select_algos
    from sb3_ma2dbt.experiments.runner import RESULT, make_tasks
    from sb3_ma2dbt.experiments.spec import load_spec

    spec = load_spec(args.spec)
    if args.dry_run:
        if not args.scale > 0:
            raise SpecError(f"--scale must be > 0, got {args.scale}")
        tasks = select_algos(make_tasks(spec, args.scale), args.algos)
        root = Path(args.out) / spec.name
        for task in tasks:
            state = "done" if (root / task.relpath / RESULT).is_file() else "todo"
            print(f"{state} {task.relpath} team_steps={task.team_steps} eval_every={task.eval_every}")
        print(f"{len(tasks)} runs")
        return 0
    from sb3_ma2dbt.experiments.backends import run_grid

    report = run_grid(
        spec, args.out, args.backend, args.workers, args.scale, args.ray_address, not args.no_progress, args.algos
    )
    print(
        f"{report.root}: {report.total} runs, {report.skipped} finished before, {len(report.finished)} now, "
        f"{len(report.failed)} failed"
    )
    for run, line in report.failed:
        print(f"failed: {run}: {line}", file=sys.stderr)
    return 1 if report.failed else 0


def _plot(args: argparse.Namespace) -> int:
    from sb3_ma2dbt.experiments.plot import plot_grid

    for path in plot_grid(args.folder, args.metric, args.reps):
        print(f"Wrote {path}")
    return 0


def _entropy(args: argparse.Namespace) -> int:
    from sb3_ma2dbt.common.save_util import write_page
    from sb3_ma2dbt.experiments.entropy import entropy_table, run_entropies

    table = entropy_table(run_entropies(args.folder, args.steps), args.steps)
    print(table, end="")
    if args.out:
        print(f"Wrote {write_page(args.out, table)}")
    return 0


def main(argv: Sequence[str] | None = None) -> None:
    """Parse the command line and run the subcommand.

    :param argv: the arguments (None: ``sys.argv[1:]``)
    """
    args = _parser().parse_args(sys.argv[1:] if argv is None else argv)
    try:
        status = {"run": _run, "plot": _plot, "entropy": _entropy}[args.command](args)
    except (SpecError, MissingExtraError) as error:
        if os.environ.get(TRACEBACK_VARIABLE):
            raise
        print(f"{PROG}: error: {' '.join(str(error).split())}", file=sys.stderr)
        raise SystemExit(2 if isinstance(error, SpecError) else 1) from None
    raise SystemExit(status)


if __name__ == "__main__":
    main()
