"""``python -m sb3_ma2dbt.benchmarks.escort_summary``: every escort-learning page of one level in one table.

Each page written by :mod:`sb3_ma2dbt.benchmarks.escort_learning` keeps its raw curves in a JSON beside it
(``docs/results/escort_learning*.json``). This script reads them all and writes one row per page for a level:
the settings that differ between the pages, the warm start if any, budget and seeds, and the level's goal
metric (recon: success; the jamming levels and the full mission: completion) of

- the **final** policy (sampled, held-out evaluation seeds), and
- the **best checkpoint on validation** (pages run with ``--validation-episodes``): each seed's point chosen on
  the validation seeds, reported on the held-out seeds the choice never saw,

each as the mean over training seeds ± the half-width of the 95% Student-t interval, with the issue's goal
beside them. Nothing is trained; the table is as good as the pages it reads, and says which page each row is.

``--compare A.json B.json`` prints instead, for two pages, each seed's mean goal metric over its evaluation points
after the first (the area under its held-out curve, divided by the points) and its steadiness (the mean absolute
change between consecutive points), and the difference of the two pages' mean areas with Welch's 95% interval;
then the same difference for the final policies (each seed's last evaluation point) and, where both sides are
pages run with validation seeds, for each seed's checkpoint chosen on them. Either side may instead be
a grid cell of ``python -m sb3_ma2dbt.experiments run`` (``OUT/<name>/<algo>/<env>``, its ``seed_*/`` folders): its
curve is ``curve.json`` (the spec's ``curve_episodes`` per point) and its final value ``result.json``'s evaluation
(``eval_episodes``), so another algorithm trained by a grid compares with a page's MA2DBT runs on the same
held-out seeds, provided both evaluated the sampled policy. A grid's curve points use only the first
``curve_episodes`` of those seeds where a page's use all of its ``eval_episodes``; when the two sides' curves are
on different numbers of layouts, a note says so (their curve means then differ by the layouts too).
"""

from __future__ import annotations

import argparse
import glob
import inspect
import itertools
import json
import pathlib
from collections import Counter
from typing import Any

import numpy as np

from sb3_ma2dbt.benchmarks.escort_learning import GOALS, LEVELS, METRICS, _cell, _stage_text, best_point, t_interval
from sb3_ma2dbt.common.save_util import write_atomic

DEFAULT_PAGES = "docs/results/escort_learning*.json"


def _setting_text(key: str, value: Any) -> str:
    return f"`{key}={value!r}`"


def _defaults() -> dict[str, Any]:
    """MA2DBT's constructor defaults (what a page's run used for every key it did not set)."""
    from sb3_ma2dbt import MA2DBT

    params = inspect.signature(MA2DBT.__init__).parameters.values()
    return {p.name: p.default for p in params if p.default is not inspect.Parameter.empty}


def page_row(path: pathlib.Path, level: str) -> dict[str, Any] | None:
    """The summary of one page's runs on ``level`` (None when the page has none).

    :param path: the page's JSON (``{"runs": [...], "references": {...}}``)
    :param level: the level
    :return: ``page``, ``hyperparams`` (with ``n_envs``), ``env_kwargs``, ``warm_start``, ``curriculum`` (its
        stages, empty without one), ``budgets`` (the
        runs' final team-steps), ``seeds``, ``final`` (one goal value per seed), ``best`` (the same at the validation
        choice, or None), ``references``
    """
    data = json.loads(path.read_text())
    runs = sorted((r for r in data.get("runs", []) if r.get("level") == level), key=lambda r: r["seed"])
    if not runs:
        return None
    key = GOALS[level][0]
    chosen = [_best_value(r["curve"], level) for r in runs]
    best = None if None in chosen else chosen
    return {
        "page": path.with_suffix(".md").name,
        # Every key a run set, n_envs with them (it is a setting of the run, not of MA2DBT).
        "hyperparams": {**runs[0]["hyperparams"], "n_envs": runs[0].get("n_envs")},
        "env_kwargs": runs[0].get("env_kwargs", {}),
        "warm_start": bool(runs[0].get("warm_start_result")),
        "curriculum": runs[0].get("curriculum") or [],
        "budgets": sorted({int(r["curve"][-1]["team_steps"]) for r in runs}),
        "seeds": [r["seed"] for r in runs],
        "final": [r["curve"][-1]["sampled"][key] for r in runs],
        "best": best,
        "references": data.get("references", {}).get(level, {}),
    }


#: Pages whose runs ran code since corrected in a way that changes their settings' meaning: the row says so.
MEASURED_BEFORE = {
    "escort_learning_recon_300k_clip_team.md": "before the grouped-surrogate fix (policy term 36x)",
    "escort_learning_recon_300k_clip_agent.md": "before the grouped-surrogate fix (policy term 6x)",
}


def _setting(row: dict[str, Any], key: str, defaults: dict[str, Any]) -> Any:
    """The value a page's runs used for ``key``: set on the page, else MA2DBT's default."""
    return row["hyperparams"].get(key, defaults.get(key, "<default>"))


def _shared_settings(rows: list[dict[str, Any]], defaults: dict[str, Any]) -> dict[str, Any]:
    """Each setting's value on most pages (more than half), where that differs from MA2DBT's default."""
    shared: dict[str, Any] = {}
    for k in sorted({k for row in rows for k in row["hyperparams"]}):
        counts = Counter(repr(_setting(row, k, defaults)) for row in rows)
        value, n = counts.most_common(1)[0]
        if n > len(rows) / 2 and value != repr(defaults.get(k, "<default>")):
            shared[k] = next(_setting(row, k, defaults) for row in rows if repr(_setting(row, k, defaults)) == value)
    return shared


def render(rows: list[dict[str, Any]], level: str, command: str) -> str:
    """The summary page.

    :param rows: :func:`page_row` results
    :param level: the level
    :param command: the command that wrote the page
    :return: the page (Markdown)
    """
    key, goal, goal_budget = GOALS[level]
    defaults = _defaults()
    shared = _shared_settings(rows, defaults)
    goal_text = f"≥ {goal}" if goal is not None else "≥ 80% of the scripted policy's"
    lines = [
        f"# MA2DBT on the escort's `{level}` level: every measured configuration",
        "",
        f"Produced by `{command}` from the escort-learning pages' JSON files (nothing trained here).",
        "",
        f"One row per page of `python -m sb3_ma2dbt.benchmarks.escort_learning` with runs on `{level}`. Column "
        f"*{METRICS[key]}*: the level's goal metric of the sampled policy on held-out evaluation seeds, mean over "
        "training seeds ± the half-width of the 95% t-interval (one seed: the value alone). *Final*: the policy at "
        "the end of training. *Best on validation*: per seed the evaluation point that scored best on the "
        "validation seeds, reported on the held-out seeds (pages run without validation seeds: –). "
        f"Goal (issue 14): {METRICS[key]} {goal_text} within {goal_budget:,} team-steps.",
        "",
        "Settings most pages share where they differ from MA2DBT's constructor defaults (a row lists only the "
        "settings in which it differs from these): "
        + (", ".join(_setting_text(k, v) for k, v in shared.items()) or "none")
        + ". *env*: the page's env keywords besides `max_cycles`.",
        "",
        f"| page | differs | warm start | team-steps | seeds | final {METRICS[key]} | best on validation |",
        "|---|---|---|---:|---:|---:|---:|",
    ]

    def order(row: dict[str, Any]) -> tuple[float, float]:
        best = t_interval(row["best"])[0] if row["best"] else -np.inf
        return (-best, -t_interval(row["final"])[0])

    for row in sorted(rows, key=order):
        differs = [
            _setting_text(k, _setting(row, k, defaults))
            for k in sorted({*row["hyperparams"], *shared})
            if repr(_setting(row, k, defaults)) != repr(shared.get(k, defaults.get(k, "<default>")))
        ]
        differs += ["env " + _setting_text(k, v) for k, v in sorted(row["env_kwargs"].items()) if k != "max_cycles"]
        if row["curriculum"]:
            differs.append("curriculum `" + " ".join(_stage_text(stage) for stage in row["curriculum"]) + "`")
        if row["page"] in MEASURED_BEFORE:
            differs.append(f"*{MEASURED_BEFORE[row['page']]}*")
        budgets = "/".join(f"{b:,}" for b in row["budgets"])
        best = _cell(row["best"]) if row["best"] else "–"
        lines.append(
            f"| [{row['page']}]({row['page']}) | {', '.join(differs) or '–'} | {'yes' if row['warm_start'] else 'no'} "
            f"| {budgets} | {len(row['seeds'])} | {_cell(row['final'])} | {best} |"
        )
    refs = next((row["references"] for row in rows if row["references"]), {})
    if refs:
        ref_text = ", ".join(f"{name} {np.mean(values[key]):.2f}" for name, values in refs.items() if key in values)
        lines += ["", f"References on the same evaluation seeds (mean over episodes): {ref_text}."]
    return "\n".join(lines) + "\n"


def grid_runs(folder: pathlib.Path, level: str) -> list[dict[str, Any]]:
    """A grid cell's runs in a page's form: per seed, its held-out curve of the goal metric and its final value.

    :param folder: ``OUT/<name>/<algo>/<env>`` of an experiment grid
    :param level: the level its env must have been (``env_kwargs["level"]``, ``"full"`` without one)
    :return: ``{"seed", "curve": [{"team_steps", "sampled": {key: value}}], "final"}`` per finished run
    :raises SystemExit: when no run is finished there, a run's env is another level, or it evaluated deterministically
    """
    key = GOALS[level][0]
    runs = []
    for result_path in sorted(folder.glob("seed_*/result.json")):
        result = json.loads(result_path.read_text())
        run_level = result["env_kwargs"].get("level", "full")
        if run_level != level or result.get("env_id") != "EscortEnv-v0":
            where = f"{result.get('env_id')} level {run_level!r}"
            raise SystemExit(f"{result_path} is a run on {where}, not the escort's {level!r}")
        if result["deterministic"]:
            raise SystemExit(f"{result_path} evaluated the deterministic policy; the pages evaluate the sampled one")
        points = json.loads((result_path.parent / "curve.json").read_text())["points"]
        curve = [{"team_steps": p["team_steps"], "sampled": {key: p["summary"][key]["mean"]}} for p in points]
        episodes = {p["episodes"] for p in points if "episodes" in p}
        final = float(result["summary"][key]["mean"])
        runs.append(
            {
                "seed": result["seed"],
                "curve": curve,
                "final": final,
                "best": None,
                "curve_episodes": max(episodes, default=None),
            }
        )
    if not runs:
        raise SystemExit(f"{folder} holds no finished grid run (seed_*/result.json)")
    return runs


def _level_runs(path: pathlib.Path, level: str) -> list[dict[str, Any]]:
    """The runs on ``level`` of a page's JSON or of a grid cell folder, each with ``seed``, ``curve`` and ``final``."""
    if not path.exists():
        raise SystemExit(f"{path}: no such page (JSON) or grid cell folder")
    if path.is_dir():
        return grid_runs(path, level)
    key = GOALS[level][0]
    runs = [run for run in json.loads(path.read_text()).get("runs", []) if run.get("level") == level]
    if not runs:
        raise SystemExit(f"{path} has no runs on level {level!r}")
    return [
        {
            **run,
            "final": float(run["curve"][-1]["sampled"][key]),
            "best": _best_value(run["curve"], level),
            "curve_episodes": run.get("eval_episodes"),
        }
        for run in runs
    ]


def _best_value(curve: list[dict[str, Any]], level: str) -> float | None:
    """The held-out goal metric at the point chosen on the validation seeds (None: the run has no validation)."""
    if not all("validation" in row for row in curve):
        return None
    return float(curve[best_point(curve, level)]["sampled"][GOALS[level][0]])


def curve_episodes(path: pathlib.Path, level: str) -> set[int | None]:
    """The numbers of held-out episodes behind each curve point of a page's (or grid cell's) runs on ``level``.

    Every curve evaluates the first N held-out layouts (seeds 1,000,000 + j, j < N), so two curves with another N
    are not on the same layouts: a grid's ``curve_episodes`` (8) against a page's ``eval_episodes`` (32).

    :param path: a page's JSON, or a grid cell folder (:func:`grid_runs`)
    :param level: the level
    :return: the distinct counts (``None`` for a run that does not record it)
    """
    return {run["curve_episodes"] for run in _level_runs(path, level)}


def curve_stats(path: pathlib.Path, level: str) -> dict[int, tuple[float, float]]:
    """Per seed: the mean held-out goal metric over the evaluation points after the untrained one, and the mean
    absolute change between consecutive points.

    :param path: a page's JSON, or a grid cell folder (:func:`grid_runs`)
    :param level: the level
    :return: seed → (curve mean, mean |change|)
    """
    key = GOALS[level][0]
    stats: dict[int, tuple[float, float]] = {}
    for run in _level_runs(path, level):
        values = np.array([row["sampled"][key] for row in run["curve"]])
        stats[run["seed"]] = (float(values[1:].mean()), float(np.abs(np.diff(values)).mean()))
    return dict(sorted(stats.items()))


def final_values(path: pathlib.Path, level: str) -> dict[int, float]:
    """Per seed: the held-out goal metric of the final policy (a page's last evaluation point; a grid run's
    ``result.json``).

    :param path: a page's JSON, or a grid cell folder (:func:`grid_runs`)
    :param level: the level
    :return: seed → final value
    """
    return dict(sorted((run["seed"], run["final"]) for run in _level_runs(path, level)))


def best_values(path: pathlib.Path, level: str) -> dict[int, float]:
    """Per seed: the held-out goal metric of the checkpoint chosen on the validation seeds (a page run with
    ``--validation-episodes``); empty when any run has no validation (grid cells have none).

    :param path: a page's JSON, or a grid cell folder (:func:`grid_runs`)
    :param level: the level
    :return: seed → value at the validation choice
    """
    runs = _level_runs(path, level)
    if any(run["best"] is None for run in runs):
        return {}
    return dict(sorted((run["seed"], run["best"]) for run in runs))


def compare(first: pathlib.Path, second: pathlib.Path, level: str) -> str:
    """Two pages' curves side by side: per-seed curve means and steadiness, and the difference of the mean curve
    means with Welch's 95% interval.

    :param first: page A's JSON (or a grid cell folder)
    :param second: page B's JSON (or a grid cell folder)
    :param level: the level
    :return: the text printed
    """
    from scipy import stats

    key = GOALS[level][0]
    lines, areas, finals, bests = [], [], [], []
    for path in (first, second):
        per_seed = curve_stats(path, level)
        area = np.array([a for a, _ in per_seed.values()])
        areas.append(area)
        final = final_values(path, level)
        finals.append(np.array(list(final.values())))
        seeds = ", ".join(f"{seed}: {a:.3f}" for seed, (a, _) in per_seed.items())
        steady = np.mean([d for _, d in per_seed.values()])
        lines.append(
            f"{path.name if path.is_file() else path}: {len(area)} seeds, "
            f"mean {METRICS[key]} over the curve {area.mean():.3f} (per seed {seeds}); "
            f"mean |change| between points {steady:.3f}; final {METRICS[key]} {finals[-1].mean():.3f} "
            f"(per seed {', '.join(f'{seed}: {v:.3f}' for seed, v in final.items())})"
        )
        best = best_values(path, level)
        bests.append(np.array(list(best.values())))
        if best:
            lines[-1] += (
                f"; best on validation {bests[-1].mean():.3f} "
                f"(per seed {', '.join(f'{seed}: {v:.3f}' for seed, v in best.items())})"
            )
    episodes = [curve_episodes(path, level) for path in (first, second)]
    if None not in episodes[0] | episodes[1] and episodes[0] != episodes[1]:
        counts = [" or ".join(str(n) for n in sorted(e)) for e in episodes]
        lines.append(
            f"note: A's curve points are evaluated on the first {counts[0]} held-out layouts, B's on the first "
            f"{counts[1]}: the curve means are not on the same layouts (the layouts differ in difficulty); "
            "compare the final values when their evaluations match"
        )
    if min(len(a) for a in areas) >= 2:
        pairs = [("A - B", areas), ("final A - B", finals)]
        if min(len(b) for b in bests) >= 2:
            pairs.append(("best on validation A - B", bests))
        for what, (x, y) in pairs:
            ci = stats.ttest_ind(x, y, equal_var=False).confidence_interval(0.95)
            lines.append(f"{what}: {x.mean() - y.mean():+.3f}, Welch 95% interval [{ci.low:.3f}, {ci.high:.3f}]")
    return "\n".join(lines)


def mean_curve(path: pathlib.Path, level: str) -> str:
    """A page's curve averaged over its training seeds, held-out and validation side by side, and how well the two
    agree across seeds at each point: whether one seed's swings between evaluation points are the policy's (both
    sets of layouts see them: a high correlation) or the evaluation's noise (a low one).

    :param path: a page's JSON, or a grid cell folder (:func:`grid_runs`; it has no validation layouts)
    :param level: the level
    :return: a markdown table (team-steps, the two means, Pearson's r across seeds) and a line on its peak
    """
    key = GOALS[level][0]
    runs = _level_runs(path, level)
    n_points = min(len(run["curve"]) for run in runs)
    name = METRICS[key]
    lines = [
        f"{path.name if path.is_file() else path}: {len(runs)} seeds, "
        f"{name} of the sampled policy per evaluation point, mean over the seeds",
        "",
        f"| team-steps | held-out {name} | validation {name} | r across seeds |",
        "|---:|---:|---:|---:|",
    ]
    held_means, changes = [], []
    for i in range(n_points):
        steps = runs[0]["curve"][i]["team_steps"]
        held = np.array([float(np.mean(run["curve"][i]["sampled"][key])) for run in runs])
        held_means.append(held.mean())
        if all("validation" in run["curve"][i] for run in runs):
            val = np.array([float(np.mean(run["curve"][i]["validation"][key])) for run in runs])
            spread = held.std() > 0 and val.std() > 0 and len(runs) >= 3
            r = f"{np.corrcoef(held, val)[0, 1]:.2f}" if spread else "–"
            lines.append(f"| {steps:,} | {held.mean():.3f} | {val.mean():.3f} | {r} |")
            changes.append((held, val))
        else:
            lines.append(f"| {steps:,} | {held.mean():.3f} | – | – |")
    peak = int(np.argmax(held_means))
    lines += [
        "",
        f"Mean curve: peak {held_means[peak]:.3f} at {runs[0]['curve'][peak]['team_steps']:,} team-steps, last "
        f"{held_means[-1]:.3f}.",
    ]
    if len(changes) == n_points and n_points >= 3:
        # a seed's change from one point to the next on each set of layouts, over all seeds and points
        d_held = np.concatenate([b[0] - a[0] for a, b in itertools.pairwise(changes[1:])])
        d_val = np.concatenate([b[1] - a[1] for a, b in itertools.pairwise(changes[1:])])
        if d_held.std() > 0 and d_val.std() > 0:
            lines.append(
                f"Changes between consecutive points after the first (one per seed and point, {d_held.size}): "
                f"mean |change| {np.abs(d_held).mean():.3f} held-out, {np.abs(d_val).mean():.3f} validation; Pearson's r "
                f"of the held-out and validation changes {np.corrcoef(d_held, d_val)[0, 1]:.2f}."
            )
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> None:
    """Parse arguments, read the pages, write the summary.

    :param argv: command-line arguments (default: ``sys.argv[1:]``)
    """
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0], formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--level", choices=LEVELS, default="recon", help="the level to summarise")
    parser.add_argument("--pages", default=DEFAULT_PAGES, help="glob of the escort-learning JSON files to read")
    parser.add_argument("--out", default=None, help="the page (default: docs/results/escort_learning_summary_<level>.md)")
    parser.add_argument("--compare", nargs=2, metavar=("A", "B"), help="print two pages' (or grid cells') curve statistics")
    parser.add_argument("--curve", metavar="PAGE", help="print one page's curve averaged over its seeds instead")
    args = parser.parse_args(argv)
    if args.curve:
        print(mean_curve(pathlib.Path(args.curve), args.level))
        return
    if args.compare:
        print(compare(pathlib.Path(args.compare[0]), pathlib.Path(args.compare[1]), args.level))
        return
    paths = sorted(pathlib.Path(p) for p in glob.glob(args.pages))
    rows = [row for row in (page_row(p, args.level) for p in paths) if row is not None]
    if not rows:
        raise SystemExit(f"no escort-learning page in {args.pages!r} has runs on level {args.level!r}")
    out = pathlib.Path(args.out or f"docs/results/escort_learning_summary_{args.level}.md")
    command = f"python -m sb3_ma2dbt.benchmarks.escort_summary --level {args.level}"
    if args.pages != DEFAULT_PAGES:
        command += f" --pages '{args.pages}'"
    if args.out is not None:
        command += f" --out {args.out}"
    page = render(rows, args.level, command)
    write_atomic(out, page)
    print(page)


if __name__ == "__main__":
    main()
