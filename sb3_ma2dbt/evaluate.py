"""``python -m sb3_ma2dbt.evaluate``: saved policies side by side on the paper's Table 1 metrics.

Each policy plays the same N seeded episodes (env seeds ``--seed``, ``--seed`` + 1, …; torch and numpy are
reseeded likewise at each episode, so stochastic actions are reproducible) on one env of the team view, and
gets one row of mean ± std over the episodes (the sample standard deviation, ``ddof = 1``, as on every benchmark
page: :func:`~sb3_ma2dbt.common.evaluation.sample_std`; ``nan`` for a single episode, which shows no spread) of:

* **decision time** — seconds per joint decision, measured around the policy's call (``model.predict`` with
  the env's action masks, or the scripted policy), one torch thread by default, after one untimed warm-up
  decision;
* every metric the env reports in ``info["episode_metrics"]`` at an episode's last step — for
  ``EscortEnv-v0`` the paper's Table 1 / thesis Table 6-2: located radars, reconnaissance results, scout
  efficiency, reconnaissance cooperation, blue guided fire, jamming efficiency and cooperation, access time
  and completion, success (its mean is the success rate), UAV losses;
* the **return** (sum of team rewards) and the **length** (joint decisions) of the episode — the only
  columns for envs without episode metrics.

Policies, several at once:

* ``--algo A [B …] -f logs [--exp-id N]`` — each algorithm's run ``logs/<algo>/<env>_<N>/<env>.zip``
  (N = 0: the latest), played on the env kwargs it was trained with (``config.yml`` / ``args.yml``),
  updated by ``--env-kwargs``;
* ``--zip P [Q …]`` — zips by path; the algorithm is read from the zip, and with ``--algo`` each zip must
  come from the named algorithm (one for all zips, or one per zip);
* ``--scripted`` — the escort env's scripted policy (:class:`envs.escort.ScriptedPolicy`), driven on the
  ParallelEnv inside the same team view, with the env kwargs the other rows share (else ``--env-kwargs``).

The actors and the episode loop are those of :mod:`sb3_ma2dbt.common.evaluation` (re-exported here), which the
benchmarks share.

A zip saved by another algorithm than the one named, a file that is no model zip, a folder without the run,
or a model whose spaces do not match the env is one line ``sb3-ma2dbt-evaluate: error: …`` and exit status 1.
The table is printed and written as ``<output>.md``, ``<output>.csv`` and ``<output>.json`` (the JSON also
keeps every episode's values, the seeds and the library versions), each file atomically.

Example::

    python -m sb3_ma2dbt.evaluate --env EscortEnv-v0 --algo ma2dbt mat mappo -f logs -n 20 --scripted
"""

from __future__ import annotations

import argparse
import csv
import io
import json
import sys
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
import torch as th
from stable_baselines3.common.base_class import BaseAlgorithm

from sb3_ma2dbt.common.evaluation import EpisodeResult, ModelActor, ScriptedActor, evaluate_actor, sample_std
from sb3_ma2dbt.common.extras import missing_extra
from sb3_ma2dbt.common.save_util import as_zip_path, saved_algorithm, write_atomic
from sb3_ma2dbt.info import system_info

try:
    from rl_zoo3 import utils as zoo_utils
except ModuleNotFoundError as error:
    missing_extra("zoo", error)
from sb3_ma2dbt.zoo import (
    ZooInputError,
    algorithm_for_class,
    check_algorithm,
    check_env_id,
    find_model,
    parse_kwargs,
    register,
    report_errors,
    saved_env_kwargs,
)

__all__ = [
    "ESCORT_METRICS",
    "EpisodeResult",
    "ModelActor",
    "PolicyResult",
    "ScriptedActor",
    "check_spaces",
    "evaluate_actor",
    "load_model",
    "main",
    "markdown_table",
    "write_tables",
]

#: Column order and headers of the escort env's metrics (paper Table 1, thesis Table 6-2); any other metric
#: the env reports follows them, by name.
ESCORT_METRICS: dict[str, str] = {
    "located_radars": "located radars",
    "located_fraction": "located / all",
    "recon_results": "recon results",
    "scout_efficiency": "scout efficiency",
    "recon_cooperation": "recon cooperation",
    "blue_guided_fire": "blue guided fire",
    "jamming_efficiency": "jamming efficiency",
    "jamming_cooperation": "jamming cooperation",
    "access_time": "access time (s)",
    "completion": "completion",
    "success": "success rate",
    "uav_losses": "UAV losses",
    "episode_length": "env steps",
}
#: Metrics shown as percentages in the Markdown table.
PERCENT_METRICS = frozenset(
    {
        "located_fraction",
        "scout_efficiency",
        "recon_cooperation",
        "jamming_efficiency",
        "jamming_cooperation",
        "completion",
        "success",
    }
)
#: Headers of the columns measured here.
OWN_COLUMNS = {"decision_time": "decision time (ms)", "return": "return", "length": "decisions"}

PROG = "sb3-ma2dbt-evaluate"


# ---------------------------------------------------------------------------------------------- loading
def load_model(path: str | Path, algo: str | None = None, device: str = "cpu") -> tuple[str, BaseAlgorithm]:
    """Load a zip after checking which algorithm saved it.

    :param path: the zip
    :param algo: the algorithm it must come from (None: whichever registered one saved it)
    :param device: torch device
    :return: ``(algorithm name, model)``
    """
    register()  # a library call (not only the CLI) must know this package's algorithms; repeated calls are harmless
    zip_path = as_zip_path(str(path))
    if not Path(zip_path).is_file():
        raise ZooInputError(f"{path}: no such file")
    saved = saved_algorithm(zip_path)
    if saved is None:
        raise ZooInputError(f"{path} does not load: it is not a model zip of Stable-Baselines3 (no readable 'data' in it)")
    saved_algo = algorithm_for_class(saved)
    if algo is None:
        if saved_algo is None:
            raise ZooInputError(f"{path} was saved by {saved}, which is not a registered algorithm of this package")
        algo = saved_algo
    check_algorithm(algo)
    cls = zoo_utils.ALGOS[algo]
    if saved_algo != algo:
        hint = f"; pass --algo {saved_algo}" if saved_algo else ""
        raise ZooInputError(f"{path} was saved by {saved}, not by {algo} ({cls.__module__}.{cls.__qualname__}){hint}")
    return algo, cls.load(zip_path, device=device)


def check_spaces(label: str, model: BaseAlgorithm, env: gym.Env, env_id: str, env_kwargs: dict[str, Any]) -> None:
    """Raise :class:`ZooInputError` when the model was trained on other spaces than the env's.

    Team algorithms see the team observation and the joint action; IPPO one agent's row and sub-actions.

    :param label: the policy's name
    :param model: the model
    :param env: the team view
    :param env_id: its id
    :param env_kwargs: its kwargs
    """

    def sizes(space: Any) -> list[int]:
        """The sub-action sizes of a (Multi)Discrete space."""
        return [int(n) for n in np.asarray(getattr(space, "nvec", [getattr(space, "n", -1)])).reshape(-1)]

    model_shape, env_shape = tuple(model.observation_space.shape or ()), tuple(env.observation_space.shape or ())
    model_nvec, env_nvec = sizes(model.action_space), sizes(env.action_space)
    team = model_shape == env_shape and model_nvec == env_nvec
    agent = len(env_shape) == 2 and model_shape == env_shape[1:] and model_nvec * env_shape[0] == env_nvec
    if not (team or agent):
        raise ZooInputError(
            f"{label} was trained on observations of shape {model_shape} and actions {model_nvec}, but {env_id} with env "
            f"kwargs {env_kwargs} gives {env_shape} and {env_nvec}; pass the training env kwargs with --env-kwargs"
        )


# ---------------------------------------------------------------------------------------------- episodes
@dataclass
class PolicyResult:
    """One row: the policy, where it came from, and its episodes."""

    label: str
    algo: str
    path: str | None
    env_kwargs: dict[str, Any]
    episodes: list[EpisodeResult] = field(default_factory=list)

    def keys(self) -> list[str]:
        """The columns of this row in table order."""
        present = {key for episode in self.episodes for key in episode.values}
        metric_keys = [k for k in ESCORT_METRICS if k in present]
        metric_keys += sorted(present - set(ESCORT_METRICS) - set(OWN_COLUMNS))
        return ["decision_time", *metric_keys, "return", "length"]

    def summary(self) -> dict[str, dict[str, float]]:
        """Mean and sample standard deviation over episodes (:func:`~sb3_ma2dbt.common.evaluation.sample_std`,
        ``ddof=1``) of every column.

        :return: column → ``{"mean": …, "std": …}``; ``std`` is nan for a column of one episode
        """
        out = {}
        for key in self.keys():
            values = np.array([e.values[key] for e in self.episodes if key in e.values], dtype=np.float64)
            out[key] = {"mean": float(values.mean()), "std": sample_std(values)}
        return out


# ---------------------------------------------------------------------------------------------- tables
def _format(key: str, mean: float, std: float) -> str:
    """``mean ± std`` of one cell, in the column's unit.

    :param key: the column
    :param mean: the mean
    :param std: the standard deviation (nan, written ``nan`` as on the benchmark pages: one episode)
    :return: the cell
    """
    if key == "decision_time":
        return f"{mean * 1e3:.3g} ± {std * 1e3:.2g}"
    if key in PERCENT_METRICS:
        return f"{mean * 100:.1f}% ± " + (f"{std * 100:.1f}%" if np.isfinite(std) else "nan")
    return f"{mean:.4g} ± {std:.3g}"


def _columns(results: Sequence[PolicyResult]) -> list[str]:
    """The union of the rows' columns, in table order.

    :param results: the rows
    :return: the columns
    """
    columns: list[str] = []
    for result in results:
        columns += [key for key in result.keys() if key not in columns]
    metric = [k for k in columns if k not in OWN_COLUMNS]
    return ["decision_time", *metric, "return", "length"]


def _header(key: str) -> str:
    """The Markdown header of a column.

    :param key: the column
    :return: the header
    """
    return OWN_COLUMNS.get(key) or ESCORT_METRICS.get(key) or key.replace("_", " ")


def markdown_table(
    env_id: str, results: Sequence[PolicyResult], seeds: Sequence[int], deterministic: bool, threads: int
) -> str:
    """The results as a Markdown table with a line that says how they were measured.

    :param env_id: the env
    :param results: the rows
    :param seeds: the episode seeds
    :param deterministic: whether the actions were deterministic
    :param threads: torch threads during the measurement
    :return: the Markdown
    """
    columns = _columns(results)
    lines = [
        f"{env_id}: {len(seeds)} episodes per policy (env seeds {seeds[0]}–{seeds[-1]}), "
        f"{'deterministic' if deterministic else 'stochastic'} actions, {threads} torch thread(s); "
        "mean ± sample std (ddof = 1; nan for one episode) over episodes.",
        "",
        "| policy | " + " | ".join(_header(k) for k in columns) + " |",
        "|---|" + "---|" * len(columns),
    ]
    for result in results:
        summary = result.summary()
        cells = [_format(k, summary[k]["mean"], summary[k]["std"]) if k in summary else "–" for k in columns]
        lines.append(f"| {result.label} | " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def write_tables(
    prefix: str | Path,
    env_id: str,
    results: Sequence[PolicyResult],
    seeds: Sequence[int],
    deterministic: bool,
    threads: int,
) -> list[Path]:
    """Write ``<prefix>.md``, ``<prefix>.csv`` and ``<prefix>.json``.

    :param prefix: the path without suffix
    :param env_id: the env
    :param results: the rows
    :param seeds: the episode seeds
    :param deterministic: whether the actions were deterministic
    :param threads: torch threads during the measurement
    :return: the three paths
    """
    prefix = Path(prefix)
    prefix.parent.mkdir(parents=True, exist_ok=True)
    md, csv_path, json_path = (prefix.with_name(prefix.name + suffix) for suffix in (".md", ".csv", ".json"))
    write_atomic(md, markdown_table(env_id, results, seeds, deterministic, threads))
    columns = _columns(results)
    table = io.StringIO(newline="")
    writer = csv.writer(table)
    writer.writerow(["policy", "algo", "path", "episodes", *(f"{k}_{s}" for k in columns for s in ("mean", "std"))])
    for result in results:
        summary = result.summary()
        stats = [summary[k][s] if k in summary else "" for k in columns for s in ("mean", "std")]
        writer.writerow([result.label, result.algo, result.path or "", len(result.episodes), *stats])
    write_atomic(csv_path, table.getvalue().encode())
    document = {
        "env": env_id,
        "episodes": len(seeds),
        "seeds": [int(s) for s in seeds],
        "deterministic": deterministic,
        "torch_threads": threads,
        "units": {"decision_time": "s per joint decision", "length": "joint decisions", "access_time": "s"},
        "system": system_info(),
        "rows": [
            {
                "policy": r.label,
                "algo": r.algo,
                "path": r.path,
                "env_kwargs": r.env_kwargs,
                "summary": r.summary(),
                "per_episode": [{"seed": e.seed, **e.values} for e in r.episodes],
            }
            for r in results
        ],
    }
    write_atomic(json_path, json.dumps(document, indent=2, default=str) + "\n")
    return [md, csv_path, json_path]


# ---------------------------------------------------------------------------------------------- command line
def _parser() -> argparse.ArgumentParser:
    """The command line's parser."""
    parser = argparse.ArgumentParser(prog="python -m sb3_ma2dbt.evaluate", description=__doc__.split("\n\n")[0])
    parser.add_argument("--env", default="EscortEnv-v0", help="env id (default: EscortEnv-v0)")
    parser.add_argument(
        "--algo", nargs="+", default=[], help="algorithms whose runs in -f to evaluate (with --zip: the zips' algorithms)"
    )
    parser.add_argument("-f", "--folder", default="logs", help="log folder of the runs (default: logs)")
    parser.add_argument("--exp-id", type=int, default=0, help="run number <env>_<N> (default 0: each algorithm's latest)")
    parser.add_argument("--load-best", action="store_true", help="the runs' best_model.zip instead of the final model")
    parser.add_argument("--load-checkpoint", type=int, default=None, help="the runs' rl_model_<N>_steps.zip instead")
    parser.add_argument("--zip", nargs="+", default=[], metavar="PATH", help="model zips to evaluate")
    parser.add_argument("--scripted", action="store_true", help="add the escort env's scripted policy")
    parser.add_argument("-n", "--n-episodes", type=int, default=10, help="episodes per policy (default 10)")
    parser.add_argument("--seed", type=int, default=10_000, help="first episode seed (default 10000)")
    parser.add_argument("--stochastic", action="store_true", help="sample actions instead of the most likely ones")
    parser.add_argument("--env-kwargs", nargs="+", metavar="KEY:VALUE", help="env kwargs (values read as YAML)")
    parser.add_argument("-o", "--output", default=None, help="output path without suffix (default: <folder>/evaluation_<env>)")
    parser.add_argument("--num-threads", type=int, default=1, help="torch threads (default 1)")
    parser.add_argument("--device", default="cpu", help="torch device (default cpu)")
    return parser


def _policies(args: argparse.Namespace, cli_kwargs: dict[str, Any]) -> list[tuple[PolicyResult, Any]]:
    """The rows to evaluate (without episodes) and their actors, in command-line order.

    :param args: the parsed command line
    :param cli_kwargs: ``--env-kwargs``
    :return: ``(row, actor)`` pairs
    """
    rows: list[tuple[PolicyResult, Any]] = []
    deterministic = not args.stochastic
    if args.zip:
        if args.algo and len(args.algo) not in (1, len(args.zip)):
            raise ZooInputError(f"--algo names {len(args.algo)} algorithms for {len(args.zip)} zips; give one, or one per zip")
        expected = args.algo * len(args.zip) if len(args.algo) == 1 else args.algo or [None] * len(args.zip)
        for path, algo in zip(args.zip, expected):
            name, model = load_model(path, algo, args.device)
            rows.append((PolicyResult(f"{name} {path}", name, str(path), dict(cli_kwargs)), ModelActor(model, deterministic)))
    else:
        for algo in args.algo:
            check_algorithm(algo)
            path, run = find_model(args.folder, algo, args.env, args.exp_id, args.load_best, args.load_checkpoint)
            name, model = load_model(path, algo, args.device)
            env_kwargs = {**saved_env_kwargs(run, args.env), **cli_kwargs}
            rows.append((PolicyResult(f"{name} {Path(run).name}", name, path, env_kwargs), ModelActor(model, deterministic)))
    if args.scripted:
        if args.env != "EscortEnv-v0":
            raise ZooInputError(f"--scripted: the scripted policy exists for EscortEnv-v0 only, not {args.env}")
        # The scripted policy plays on the env the runs were evaluated on when they agree (their configs'
        # env kwargs, e.g. max_cycles), else on --env-kwargs alone.
        shared = {json.dumps(r.env_kwargs, sort_keys=True, default=str): r.env_kwargs for r, _ in rows}
        scripted_kwargs = dict(next(iter(shared.values()))) if len(shared) == 1 else dict(cli_kwargs)
        rows.append((PolicyResult("scripted", "scripted", None, scripted_kwargs), ScriptedActor()))
    if not rows:
        raise ZooInputError("nothing to evaluate: pass --algo (runs in -f), --zip PATH ... or --scripted")
    return rows


def run(args: argparse.Namespace) -> list[PolicyResult]:
    """Evaluate every policy of the command line and write the tables.

    :param args: the parsed command line
    :return: the rows
    """
    register()
    check_env_id(args.env)
    if args.n_episodes < 1:
        raise ZooInputError(f"-n must be ≥ 1, got {args.n_episodes}")
    th.set_num_threads(args.num_threads)
    cli_kwargs = parse_kwargs(args.env_kwargs)
    seeds = list(range(args.seed, args.seed + args.n_episodes))
    results = []
    for result, actor in _policies(args, cli_kwargs):
        env = gym.make(args.env, **result.env_kwargs)
        if isinstance(actor, ModelActor):
            check_spaces(result.label, actor.model, env, args.env, result.env_kwargs)
        print(f"Evaluating {result.label} on {args.env} {result.env_kwargs or ''} over {len(seeds)} episodes", flush=True)
        result.episodes = evaluate_actor(actor, env, seeds)
        env.close()
        results.append(result)
    kwargs_used = {json.dumps(r.env_kwargs, sort_keys=True, default=str) for r in results}
    if len(kwargs_used) > 1:
        print(f"Note: the rows ran on different env kwargs: {sorted(kwargs_used)}", flush=True)
    threads = th.get_num_threads()
    print()
    print(markdown_table(args.env, results, seeds, not args.stochastic, threads))
    prefix = args.output or str(Path(args.folder) / f"evaluation_{args.env}")
    for path in write_tables(prefix, args.env, results, seeds, not args.stochastic, threads):
        print(f"Wrote {path}")
    return results


def main(argv: Sequence[str] | None = None) -> None:
    """Parse the command line and evaluate.

    :param argv: the arguments (None: ``sys.argv[1:]``)
    """
    args = _parser().parse_args(sys.argv[1:] if argv is None else argv)
    report_errors(PROG, lambda: run(args))


if __name__ == "__main__":
    main()
