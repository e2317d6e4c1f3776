"""``plot DIR/<name>``: learning curves per env and rliable's aggregate comparisons across seeds and envs.

Written into ``DIR/<name>/plots/``:

* ``curves_<env>.png`` (and all envs in ``curves.png``) — per algorithm, the mean over seeds of the
  score at each learning-curve point, with a 95% stratified-bootstrap interval of that mean (rliable's
  ``get_interval_estimates``; none with one seed);
* ``aggregate.png`` — IQM, mean and median of the normalised final scores over every run and env of each
  algorithm, with 95% stratified-bootstrap intervals (rliable, Agarwal et al. 2021);
* ``probability_of_improvement.png`` — P(X > Y) for each pair of algorithms over the envs both ran, with
  95% intervals (skipped for one algorithm);
* ``aggregate.md`` and ``aggregate.json`` — the same numbers as tables, the final score per env (mean ± the
  sample std over seeds, :func:`~sb3_ma2dbt.common.evaluation.sample_std`, and a 95% interval; with one seed
  the std is nan and there is no interval: ``nan`` and ``–`` in the Markdown, ``NaN`` in the JSON) and a
  verdict per pair: X better when the interval of P(X > Y) lies above 0.5, Y better when below, "can't tell"
  when it holds 0.5.

The score is the spec's ``metric`` (``--metric``; default ``return``), each run's mean over its evaluation
episodes. Scores are normalised per env to ``[0, 1]`` with the env's ``score_range`` in the spec, else with the
lowest and highest final score of that env in this grid (then the aggregates compare the algorithms of this
grid only).
"""

from __future__ import annotations

import json
import re
import warnings
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")  # files only; before pyplot (rliable imports it)
import matplotlib.pyplot as plt
import numpy as np
import yaml

from sb3_ma2dbt.common.evaluation import sample_std
from sb3_ma2dbt.common.extras import missing_extra
from sb3_ma2dbt.experiments.runner import CURVE_JSON, finished_results
from sb3_ma2dbt.experiments.spec import SpecError

try:
    from rliable import library as rly
    from rliable import metrics
    from rliable import plot_utils
except ModuleNotFoundError as error:
    missing_extra("experiments", error)

__all__ = ["AGGREGATES", "aggregate_scores", "plot_grid", "verdict"]

#: The aggregate metrics of ``aggregate.png``, in order.
AGGREGATES = ("IQM", "Mean", "Median")
_REPS = 2000  # bootstrap replications: intervals steady to about 0.01 at these sizes, a second per plot


def _aggregate(scores: np.ndarray) -> np.ndarray:
    return np.array([metrics.aggregate_iqm(scores), metrics.aggregate_mean(scores), metrics.aggregate_median(scores)])


def _estimates(scores: dict[str, Any], func: Any, reps: int) -> tuple[dict[str, Any], dict[str, Any]]:
    """rliable's ``get_interval_estimates``, the same at every call.

    rliable 1.2 draws its resampled runs from numpy's global generator (``np.random.choice`` in
    ``StratifiedBootstrap.update_indices``) whatever ``random_state`` it is given: the global generator is
    seeded for the call and restored after it.

    :param scores: name → score matrix (or a pair of matrices)
    :param func: the aggregate
    :param reps: bootstrap replications
    :return: ``(point estimates, 95% intervals)``
    """
    state = np.random.get_state()
    np.random.seed(0)
    try:
        return rly.get_interval_estimates(scores, func, reps=reps, random_state=np.random.RandomState(0))
    finally:
        np.random.set_state(state)


# rliable 1.2 passes arch's ``random_state``, which arch 7 deprecates (a FutureWarning at every call).
warnings.filterwarnings("ignore", message="random_state is deprecated", category=FutureWarning)


def verdict(low: float, high: float, x: str, y: str) -> str:
    """The reading of an interval of P(X > Y).

    :param low: its lower bound
    :param high: its upper bound
    :param x: X's name
    :param y: Y's name
    :return: ``"<x> better"``, ``"<y> better"`` or ``"can't tell"``
    """
    if low > 0.5:
        return f"{x} better"
    if high < 0.5:
        return f"{y} better"
    return "can't tell"


def _order(results: list[dict[str, Any]], spec: dict[str, Any], key: str, spec_key: str) -> list[str]:
    """Labels in spec order (then any others in the order found)."""
    listed = []
    for item in spec.get(spec_key) or []:
        if isinstance(item, str):
            listed.append(item)
        elif isinstance(item, dict):
            listed.append(item.get("label") or item.get("algo" if spec_key == "algos" else "id"))
    found = list(dict.fromkeys(r[key] for r in results))
    return [label for label in listed if label in found] + [label for label in found if label not in listed]


def _score(summary: dict[str, Any], metric: str, where: str) -> float:
    if metric not in summary:
        raise SpecError(f"{where}: no column {metric!r} in the evaluation (columns: {', '.join(summary)})")
    return float(summary[metric]["mean"])


def _curves(root: Path, runs: list[dict[str, Any]], metric: str) -> tuple[np.ndarray, np.ndarray]:
    """``(team-steps (P,), scores (seeds, P))`` of the runs of one algorithm on one env (cut to the shortest)."""
    curves = []
    for run in runs:
        folder = root / run["algo"] / run["env"] / f"seed_{run['seed']}"
        points = json.loads((folder / CURVE_JSON).read_text())["points"]
        curves.append([(p["team_steps"], _score(p["summary"], metric, str(folder))) for p in points])
    length = min(len(c) for c in curves)
    x = np.array([step for step, _ in curves[0][:length]], dtype=float)
    return x, np.array([[score for _, score in c[:length]] for c in curves])


def _safe(label: str) -> str:
    return re.sub(r"[^A-Za-z0-9._=-]", "_", label)


def _plot_curves(
    root: Path, results: list[dict[str, Any]], algos: list[str], env_names: list[str], metric: str, reps: int
) -> list[Path]:
    out = root / "plots"
    files = []
    columns = min(3, len(env_names))
    rows = -(-len(env_names) // columns)
    grid, axes = plt.subplots(rows, columns, figsize=(4.5 * columns, 3.4 * rows), squeeze=False)
    for index, env in enumerate(env_names):
        lines = []  # (color, label, x, mean, interval or None), computed once for both figures
        for color, algo in enumerate(algos):
            runs = [r for r in results if r["env"] == env and r["algo"] == algo]
            if not runs:
                continue
            x, scores = _curves(root, runs, metric)
            interval = None
            if len(runs) > 1:
                _, estimate = _estimates({algo: scores}, lambda s: s.mean(axis=0), reps)
                interval = estimate[algo]
            lines.append((f"C{color}", f"{algo} ({len(runs)} seed{'s' * (len(runs) > 1)})", x, scores.mean(axis=0), interval))
        single, ax_single = plt.subplots(figsize=(5.5, 3.8))
        for ax in (ax_single, axes[index // columns][index % columns]):
            for color, label, x, mean, interval in lines:
                ax.plot(x, mean, color=color, label=label)
                if interval is not None:
                    ax.fill_between(x, interval[0], interval[1], color=color, alpha=0.2, linewidth=0)
            ax.set_title(env, fontsize=10)
            ax.set_xlabel("team-steps")
            ax.set_ylabel(metric)
            ax.grid(alpha=0.3)
            ax.legend(fontsize=7)
        single.tight_layout()
        path = out / f"curves_{_safe(env)}.png"
        single.savefig(path, dpi=110)
        plt.close(single)
        files.append(path)
    for index in range(len(env_names), rows * columns):
        axes[index // columns][index % columns].set_visible(False)
    grid.suptitle(f"{root.name}: mean over seeds, 95% stratified-bootstrap interval", fontsize=11)
    grid.tight_layout()
    path = out / "curves.png"
    grid.savefig(path, dpi=110)
    plt.close(grid)
    return [path, *files]


def aggregate_scores(
    results: list[dict[str, Any]], algos: Sequence[str], env_names: Sequence[str], metric: str, ranges: dict[str, Any]
) -> tuple[dict[str, np.ndarray], dict[str, list[str]], dict[str, tuple[float, float]]]:
    """Normalised final scores per algorithm: ``(runs × envs)`` matrices over the seeds finished on all its envs.

    :param results: the finished runs
    :param algos: algorithm labels
    :param env_names: env labels
    :param metric: the score column
    :param ranges: env label → ``[low, high]`` from the spec (others: the grid's lowest and highest score)
    :return: ``(algo → matrix, algo → its envs, env → (low, high))``
    """
    finals = {(r["algo"], r["env"], r["seed"]): _score(r["summary"], metric, f"{r['algo']}/{r['env']}") for r in results}
    bounds: dict[str, tuple[float, float]] = {}
    for env in env_names:
        values = [v for (_, e, _), v in finals.items() if e == env]
        given = ranges.get(env)
        bounds[env] = (float(given[0]), float(given[1])) if given else (min(values), max(values))
    matrices, tasks = {}, {}
    for algo in algos:
        its_envs = [env for env in env_names if any(a == algo and e == env for a, e, _ in finals)]
        seeds = sorted(set.intersection(*({s for a, e, s in finals if a == algo and e == env} for env in its_envs)))
        if not seeds:
            continue
        matrix = np.zeros((len(seeds), len(its_envs)))
        for j, env in enumerate(its_envs):
            low, high = bounds[env]
            for i, seed in enumerate(seeds):
                matrix[i, j] = (finals[(algo, env, seed)] - low) / (high - low) if high > low else 0.0
        matrices[algo], tasks[algo] = matrix, its_envs
    return matrices, tasks, bounds


def _estimate(point: float, interval: np.ndarray) -> dict[str, Any]:
    return {"point": float(point), "ci95": [float(interval[0]), float(interval[1])]}


def _fmt(value: float) -> str:
    return f"{value:.4g}"


def plot_grid(root: str | Path, metric: str | None = None, reps: int = _REPS) -> list[Path]:
    """Write the plots and tables of a grid folder (see the module docstring).

    :param root: ``DIR/<name>``
    :param metric: the score column (None: the spec's ``metric``, else ``return``)
    :param reps: bootstrap replications
    :return: the files written
    """
    root = Path(root)
    results = finished_results(root)
    if not results:
        raise SpecError(f"{root}: no finished run (no <algo>/<env>/seed_<n>/result.json); run the grid first")
    spec_file = root / "spec.yml"
    spec = (yaml.safe_load(spec_file.read_text()) or {}) if spec_file.is_file() else {}
    metric = metric or spec.get("metric") or "return"
    algos = _order(results, spec, "algo", "algos")
    env_names = _order(results, spec, "env", "envs")
    ranges = {}
    for item in spec.get("envs") or []:
        if isinstance(item, dict) and item.get("score_range"):
            ranges[item.get("label") or item["id"]] = item["score_range"]
    (root / "plots").mkdir(exist_ok=True)
    files = _plot_curves(root, results, algos, env_names, metric, reps)

    matrices, tasks, bounds = aggregate_scores(results, algos, env_names, metric, ranges)
    points, intervals = _estimates(matrices, _aggregate, reps)
    figure, _ = plot_utils.plot_interval_estimates(
        points, intervals, metric_names=list(AGGREGATES), algorithms=list(matrices), xlabel="", row_height=0.5
    )
    figure.suptitle(f"normalised {metric}, 95% stratified-bootstrap intervals", y=1.12, fontsize=12)
    figure.savefig(root / "plots" / "aggregate.png", dpi=110, bbox_inches="tight")
    plt.close(figure)
    files.append(root / "plots" / "aggregate.png")

    pairs: dict[str, tuple[np.ndarray, np.ndarray]] = {}
    shared: dict[str, list[str]] = {}
    names = list(matrices)
    for i, x in enumerate(names):
        for y in names[i + 1 :]:
            common = [env for env in tasks[x] if env in tasks[y]]
            if common:
                pick = [tasks[x].index(e) for e in common], [tasks[y].index(e) for e in common]
                pairs[f"{x},{y}"] = (matrices[x][:, pick[0]], matrices[y][:, pick[1]])
                shared[f"{x},{y}"] = common
    poi, poi_intervals = {}, {}
    if pairs:
        poi, poi_intervals = _estimates(pairs, metrics.probability_of_improvement, reps)
        figure = plot_utils.plot_probability_of_improvement(poi, poi_intervals, figsize=(5, 0.5 + 0.45 * len(pairs)))
        figure = getattr(figure, "figure", figure)
        figure.savefig(root / "plots" / "probability_of_improvement.png", dpi=110, bbox_inches="tight")
        plt.close(figure)
        files.append(root / "plots" / "probability_of_improvement.png")

    files += _write_tables(
        root,
        results,
        algos,
        env_names,
        metric,
        bounds,
        (matrices, tasks, points, intervals),
        (poi, poi_intervals, shared),
        reps,
    )
    return files


def _final_rows(results: list[dict[str, Any]], algos: list[str], env_names: list[str], metric: str, reps: int) -> list[dict]:
    """The final score of every (algorithm, env) cell over its seeds: mean, sample std and a 95% bootstrap interval.

    :param results: the finished runs' ``result.json`` documents
    :param algos: the algorithms, in table order
    :param env_names: the envs, in table order
    :param metric: the score column
    :param reps: bootstrap replications
    :return: one row per cell that ran; ``std`` and ``ci95`` are nan for a single seed (no spread measured)
    """
    rows = []
    for algo in algos:
        for env in env_names:
            runs = sorted((r for r in results if r["algo"] == algo and r["env"] == env), key=lambda r: r["seed"])
            if not runs:
                continue
            values = np.array([_score(r["summary"], metric, env) for r in runs])
            low = high = float("nan")  # one seed: no spread, no interval
            if len(values) > 1:
                _, interval = _estimates({algo: values[:, None]}, lambda s: np.array([s.mean()]), reps)
                low, high = float(interval[algo][0][0]), float(interval[algo][1][0])
            rows.append(
                {
                    "algo": algo,
                    "env": env,
                    "seeds": [r["seed"] for r in runs],
                    "values": values.tolist(),
                    "mean": float(values.mean()),
                    "std": sample_std(values),
                    "ci95": [low, high],
                    "team_steps": runs[0]["budget"]["trained_team_steps"],
                }
            )
    return rows


def _write_tables(
    root: Path,
    results: list[dict[str, Any]],
    algos: list[str],
    env_names: list[str],
    metric: str,
    bounds: dict[str, tuple[float, float]],
    aggregate: tuple,
    improvement: tuple,
    reps: int,
) -> list[Path]:
    matrices, tasks, points, intervals = aggregate
    poi, poi_intervals, shared = improvement
    finals = _final_rows(results, algos, env_names, metric, reps)
    lines = [
        f"# {root.name}: final {metric}",
        "",
        f"Each run's score is its mean {metric} over its evaluation episodes; a cell is the mean ± the sample std "
        f"(ddof = 1) over seeds, [a 95% stratified-bootstrap interval of the mean] ({reps} replications), and the "
        "per-seed scores; one seed has no spread: std nan, no interval (–).",
        "",
        "| algo | env | team-steps | seeds | mean ± std | 95% interval | per seed |",
        "|---|---|---|---|---|---|---|",
    ]
    for row in finals:
        interval = f"[{_fmt(row['ci95'][0])}, {_fmt(row['ci95'][1])}]" if len(row["seeds"]) > 1 else "–"
        per_seed = ", ".join(_fmt(v) for v in row["values"])
        lines.append(
            f"| {row['algo']} | {row['env']} | {row['team_steps']:,} | {len(row['seeds'])} | {_fmt(row['mean'])} ± "
            f"{_fmt(row['std'])} | {interval} | {per_seed} |"
        )
    lines += [
        "",
        "## Aggregates over envs (rliable)",
        "",
        "Scores normalised per env to [0, 1]: "
        + "; ".join(f"{env} [{_fmt(low)}, {_fmt(high)}]" for env, (low, high) in bounds.items())
        + ". 95% stratified-bootstrap intervals.",
        "",
        "| algo | runs × envs | " + " | ".join(AGGREGATES) + " |",
        "|---|---|" + "---|" * len(AGGREGATES),
    ]
    for algo, matrix in matrices.items():
        cells = [
            f"{_fmt(points[algo][k])} [{_fmt(intervals[algo][0][k])}, {_fmt(intervals[algo][1][k])}]"
            for k in range(len(AGGREGATES))
        ]
        lines.append(f"| {algo} | {matrix.shape[0]} × {matrix.shape[1]} | " + " | ".join(cells) + " |")
    pairs = []
    if poi:
        lines += ["", "## Probability of improvement (rliable)", "", "| X | Y | envs | P(X > Y) | 95% interval | verdict |"]
        lines.append("|---|---|---|---|---|---|")
        for key, value in poi.items():
            x, y = key.split(",")
            low, high = (float(bound) for bound in np.ravel(poi_intervals[key]))
            p, reading = float(np.ravel(value)[0]), verdict(low, high, x, y)
            pairs.append({"x": x, "y": y, "envs": shared[key], "p": p, "ci95": [low, high], "verdict": reading})
            lines.append(f"| {x} | {y} | {len(shared[key])} | {p:.3f} | [{low:.3f}, {high:.3f}] | {reading} |")
    md = root / "plots" / "aggregate.md"
    md.write_text("\n".join(lines) + "\n")
    document = {
        "metric": metric,
        "reps": reps,
        "final": finals,
        "normalisation": {env: list(b) for env, b in bounds.items()},
        "aggregates": {
            algo: {
                "envs": tasks[algo],
                "runs": int(matrices[algo].shape[0]),
                **{name: _estimate(points[algo][k], intervals[algo][:, k]) for k, name in enumerate(AGGREGATES)},
            }
            for algo in matrices
        },
        "probability_of_improvement": pairs,
    }
    path = root / "plots" / "aggregate.json"
    path.write_text(json.dumps(document, indent=1) + "\n")
    return [md, path]
