"""``python -m sb3_ma2dbt.benchmarks.reward_terms``: where the escort return of trained policies comes from.

PPO maximises the *discounted* return ``G = sum_t gamma^t r_t`` (paper Sec. 3, the objective of eq. 9's advantages),
while the escort pages judge a policy by a metric of the mission (recon: ``success``). The two can disagree:
with ``gamma = 0.995`` a +10 success after 600 steps is worth ``10 * 0.995^600 = 0.5``, less than the shaping a
team collects on the way. This script measures that on the runs of
:mod:`sb3_ma2dbt.benchmarks.escort_learning`:

- for each training seed of a runs folder it evaluates the **best checkpoint on validation** (``seed_<s>_best.zip``)
  and the **final** policy (``seed_<s>.zip``), sampled, with action masks, one episode per held-out evaluation seed
  (the pages' seeds ``1,000,000 + j``), next to the random and the scripted policy on the same seeds;
- it splits every episode's return into the reward terms of ``envs/escort/reward.py`` (``closing_km``, ``hold``,
  ``jam``, ``recon``, ``safe``, ``losses``, ``success``, each weighed; from the env's ``reward_terms``), summed
  undiscounted and discounted from the episode's first step, for the runs' ``gamma`` and for each ``--gammas``;
- it reports per seed the success and the discounted return of both policies, the change final − best of every
  term with a paired 95% t-interval over seeds, and, per ``gamma``, how well the discounted return ranks the
  policies by success (Spearman's rank correlation over all the policies evaluated, and the share of seeds whose
  best-versus-final order the discounted return gets right);
- it splits the scripted policy's episodes into those that succeeded and those that failed, per term, discounted and
  not: what the reward pays for succeeding, where a success ends the episode and a failure keeps collecting the
  per-step shaping to ``max_cycles``;
- on a jamming level, it reports per policy how far its jamming gets toward a safe release point (the episode
  metrics ``covering_radars``, ``blinded_radars``, ``max_blinded``).

Nothing is trained. Command (the page of the 12-seed recon runs)::

    python -m sb3_ma2dbt.benchmarks.reward_terms --runs logs/escort_recon_300k_gradnorm0.5 --level recon \\
        --out docs/results/escort_reward_terms_recon.md
"""

from __future__ import annotations

import argparse
import datetime
import inspect
import json
import os
import pathlib
import platform
import shlex
import sys
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np

from sb3_ma2dbt.common.save_util import write_atomic

#: The discount factors every page compares (the runs' own is added when it is not among them).
DEFAULT_GAMMAS = (0.99, 0.995, 0.999, 1.0)
DEFAULT_OUT = pathlib.Path("docs/results/escort_reward_terms_recon.md")


# ---------------------------------------------------------------------------------------------- measuring
def discounted_sums(terms: np.ndarray, gammas: Sequence[float]) -> np.ndarray:
    """``sum_t gamma^t terms[t]`` for each ``gamma`` (t counted from the episode's first step, 0).

    :param terms: ``(steps, n_terms)`` one row per step of one episode
    :param gammas: the discount factors
    :return: ``(len(gammas), n_terms)``
    """
    steps = np.arange(terms.shape[0], dtype=np.float64)
    powers = np.asarray(gammas, dtype=np.float64)[:, None] ** steps[None, :]  # (g, steps)
    return powers @ terms


def play_with_terms(act: Callable[[np.ndarray, np.ndarray | None], np.ndarray], venv: Any) -> list[dict[str, Any]]:
    """Play the first episode of every copy of an :class:`envs.escort.EscortVecEnv`, keeping each step's weighed
    reward terms.

    :param act: the batch policy (observations, masks) → actions
    :param venv: the seeded vec env (``reset`` is called here)
    :return: per copy (in order): ``terms`` ``(steps, n_terms)`` (weighed: a row sums to the step's team reward),
        ``rewards`` ``(steps,)`` and the episode's ``metrics``
    """
    copies = venv.num_envs
    obs = venv.reset()
    rows: list[list[np.ndarray]] = [[] for _ in range(copies)]
    rewards: list[list[float]] = [[] for _ in range(copies)]
    results: list[dict[str, Any] | None] = [None] * copies
    while any(r is None for r in results):
        obs, reward, dones, infos = venv.step(act(obs, np.asarray(venv.action_masks())))
        terms = venv.reward_terms(weighted=True)
        for i in range(copies):
            if results[i] is not None:
                continue
            rows[i].append(terms[i])
            rewards[i].append(float(reward[i]))
            if dones[i]:
                metrics = {k: float(v) for k, v in infos[i]["episode_metrics"].items()}
                results[i] = {"terms": np.stack(rows[i]), "rewards": np.asarray(rewards[i]), "metrics": metrics}
    return results  # type: ignore[return-value]


def scripted_with_terms(level: str, seeds: Sequence[int], env_kwargs: dict[str, Any]) -> list[dict[str, Any]]:
    """The scripted policy (``envs/escort/scripted.py``) on the given layouts, with each step's weighed terms.

    :param level: the escort level
    :param seeds: one episode per seed
    :param env_kwargs: further :class:`envs.escort.EscortEnv` arguments
    :return: as :func:`play_with_terms`
    """
    from envs.escort import parallel_env
    from envs.escort.scripted import ScriptedPolicy

    env = parallel_env(level=level, **env_kwargs)
    policy = ScriptedPolicy(env)
    out = []
    for seed in seeds:
        obs, _ = env.reset(seed=int(seed))
        policy.reset()
        rows, rewards, infos = [], [], {}
        while env.agents:
            obs, reward, _, _, infos = env.step(policy(obs))
            rows.append(env.reward_terms(weighted=True))
            rewards.append(float(next(iter(reward.values()))))
        metrics = {k: float(v) for k, v in next(iter(infos.values()))["episode_metrics"].items()}
        out.append({"terms": np.stack(rows), "rewards": np.asarray(rewards), "metrics": metrics})
    env.close()
    return out


def summarise(episodes: list[dict[str, Any]], gammas: Sequence[float]) -> dict[str, Any]:
    """Per-policy means over episodes.

    :param episodes: from :func:`play_with_terms` or :func:`scripted_with_terms`
    :param gammas: discount factors
    :return: ``metrics`` (every episode metric → mean), ``success``, ``episode_length``, ``undiscounted`` (term →
        mean), ``discounted`` (str(gamma) → term → mean) and ``return`` (str(gamma) → mean discounted return; ``"1.0"``
        is the plain return)
    """
    from envs.escort.reward import TERMS

    disc = np.stack([discounted_sums(e["terms"], gammas) for e in episodes])  # (episodes, g, terms)
    und = np.stack([e["terms"].sum(axis=0) for e in episodes])
    shared = set.intersection(*(set(e["metrics"]) for e in episodes))
    return {
        "metrics": {k: float(np.mean([e["metrics"][k] for e in episodes])) for k in sorted(shared)},
        "success": float(np.mean([e["metrics"]["success"] for e in episodes])),
        "episode_length": float(np.mean([len(e["rewards"]) for e in episodes])),
        "undiscounted": {name: float(v) for name, v in zip(TERMS, und.mean(axis=0))},
        "discounted": {
            repr(float(g)): {name: float(v) for name, v in zip(TERMS, disc[:, j].mean(axis=0))} for j, g in enumerate(gammas)
        },
        "return": {repr(float(g)): float(disc[:, j].sum(axis=1).mean()) for j, g in enumerate(gammas)},
    }


def by_outcome(episodes: list[dict[str, Any]], gammas: Sequence[float]) -> dict[str, Any]:
    """:func:`summarise` separately over the episodes that succeeded and those that did not.

    On a level whose episode ends with the success, a failing episode runs on to ``max_cycles`` and keeps
    collecting the per-step shaping (``jam``, ``hold``), so its return can match a succeeding one's: this split shows
    how much more the reward pays for succeeding, per term and per ``gamma``.

    :param episodes: from :func:`play_with_terms` or :func:`scripted_with_terms`
    :param gammas: discount factors
    :return: ``"success"`` and ``"failure"``: the summary of that group with its ``"episodes"`` count, or ``None``
        when no episode fell in it
    """
    groups = {"success": [e for e in episodes if e["metrics"]["success"] > 0]}
    groups["failure"] = [e for e in episodes if e["metrics"]["success"] <= 0]
    return {k: ({"episodes": len(v), **summarise(v, gammas)} if v else None) for k, v in groups.items()}


def evaluate_zip(
    path: pathlib.Path, level: str, episodes: int, env_kwargs: dict[str, Any], gammas: Sequence[float]
) -> dict[str, Any]:
    """One saved policy, sampled, on the held-out evaluation layouts of the escort-learning pages, with their
    sampling seed (the final zip's success is the last point of its page's curve).

    :param path: the model zip
    :param level: the escort level
    :param episodes: episodes (layouts ``EVAL_SEED + j``)
    :param env_kwargs: the runs' env arguments
    :param gammas: discount factors
    :return: :func:`summarise` of its episodes
    """
    from envs.escort import EscortVecEnv
    from sb3_ma2dbt.benchmarks.escort_learning import EVAL_SEED
    from sb3_ma2dbt.common.evaluation import model_batch_act
    from sb3_ma2dbt.evaluate import load_model

    import torch as th

    _, model = load_model(path)
    venv = EscortVecEnv(episodes, seed=EVAL_SEED, level=level, **env_kwargs)
    th.manual_seed(EVAL_SEED)  # the sampling seed of the escort pages' evaluations: their curve's numbers again
    summary = summarise(play_with_terms(model_batch_act(model, False), venv), gammas)
    venv.close()
    return summary


# ---------------------------------------------------------------------------------------------- statistics
def paired_interval(differences: Sequence[float]) -> tuple[float, float, float]:
    """Mean of paired differences and its 95% Student-t interval.

    :param differences: one value per training seed
    :return: mean, low, high (nan bounds for one seed)
    """
    from sb3_ma2dbt.common.evaluation import t_interval

    mean, _, half = t_interval(list(differences))
    return mean, mean - half, mean + half


def spearman(x: Sequence[float], y: Sequence[float]) -> float:
    """Spearman's rank correlation (average ranks for ties).

    :param x: values
    :param y: values, as many
    :return: the correlation of the ranks (nan when either is constant)
    """
    from scipy import stats

    a, b = np.asarray(x, dtype=np.float64), np.asarray(y, dtype=np.float64)
    if np.ptp(a) == 0 or np.ptp(b) == 0:  # no order to compare (scipy would warn and give nan)
        return float("nan")
    return float(stats.spearmanr(a, b).statistic)


# ---------------------------------------------------------------------------------------------- the page
def _runs(folder: pathlib.Path, level: str, seeds: Sequence[int] | None) -> list[dict[str, Any]]:
    """The finished run records of a runs folder (``<folder>/<level>/seed_<s>.json``), seed order."""
    paths = sorted((folder / level).glob("seed_*.json"), key=lambda p: p.stem)
    records = []
    for path in paths:
        stem = path.stem[len("seed_") :]
        if not stem.isdigit():  # seed_3.progress.json and the like: an unfinished run
            continue
        if seeds is not None and int(stem) not in seeds:
            continue
        record = json.loads(path.read_text())
        record["record_path"] = str(path)
        records.append(record)
    return sorted(records, key=lambda r: r["seed"])


def _same_order(seed: dict[str, Any], key: str) -> bool:
    """Whether a seed's discounted return (``key``: the γ) orders its best and final policy as their success does."""
    b, f = seed["best"], seed["final"]
    return bool(np.sign(f["return"][key] - b["return"][key]) == np.sign(f["success"] - b["success"]))


def _order_cell(seed: dict[str, Any], same: bool) -> str:
    """The per-seed table's last cell: whether the return orders best and final as success does (– on a tie in success).

    :param seed: the seed's ``best`` and ``final`` summaries
    :param same: :func:`_same_order`
    :return: the cell
    """
    if seed["final"]["success"] == seed["best"]["success"]:
        return "– (equal success)"
    return "yes" if same else "**no**"


def _interval_text(mean: float, low: float, high: float, digits: int = 3) -> str:
    if np.isnan(low):
        return f"{mean:+.{digits}f}"
    return f"{mean:+.{digits}f} [{low:+.{digits}f}, {high:+.{digits}f}]"


def render(result: dict[str, Any], argv: list[str], note: str = "") -> str:
    """The page.

    :param result: what :func:`measure` returned
    :param argv: the command line
    :param note: a paragraph about these results (printed under the machine line)
    :return: Markdown
    """
    import sb3_ma2dbt
    from envs.escort.reward import TERMS
    from sb3_ma2dbt.benchmarks.escort_learning import _cpu_model

    gamma, gammas = result["gamma"], result["gammas"]
    g = repr(float(gamma))
    seeds = result["seeds"]
    lines = [
        f"# Where the return comes from: best checkpoint vs final policy ({result['level']})",
        "",
        "Produced by `python -m sb3_ma2dbt.benchmarks.reward_terms "
        f"{shlex.join(argv)}` (nothing trained: it evaluates the zips of the runs folder).",
        "",
        f"Machine: {_cpu_model()}, {os.cpu_count()} cores, no GPU; Python {platform.python_version()}, "
        f"sb3_ma2dbt {sb3_ma2dbt.__version__}; date {result['date']}; {result['wall_s'] / 60:.1f} min.",
        "",
        *([note, ""] if note else []),
        f"Runs: `{result['runs']}`, level `{result['level']}`, training seeds {[s['seed'] for s in seeds]}; "
        f"their settings `{result['hyperparams']}`, env {result['env_kwargs']}. Each policy plays one episode on each "
        f"of {result['episodes']} held-out evaluation layouts (1,000,000 + j, the escort pages' seeds), sampled, with "
        "action masks; *best* is the checkpoint the run chose on its validation seeds, *final* the policy at the end. "
        f"Discounted sums run from each episode's first step with the runs' γ = {gamma} unless a column says "
        "otherwise; every entry is a mean over episodes, then (for the learned rows) over training seeds.",
        "",
        "## Per seed",
        "",
        f"| seed | best at | success best → final | episode length best → final | return (γ = {gamma}) best → final |"
        " undiscounted return best → final | the discounted return orders them as success does |",
        "|---:|---:|---:|---:|---:|---:|---|",
    ]
    for s in seeds:
        b, f = s["best"], s["final"]
        same = _same_order(s, g)
        lines.append(
            f"| {s['seed']} | {s['best_team_steps']:,} | {b['success']:.2f} → {f['success']:.2f} | "
            f"{b['episode_length']:.0f} → {f['episode_length']:.0f} | {b['return'][g]:.3f} → {f['return'][g]:.3f} | "
            f"{b['return']['1.0']:.2f} → {f['return']['1.0']:.2f} | {_order_cell(s, same)} |"
        )
    refs = result["references"]
    for title, key in (("discounted (γ = " + str(gamma) + ")", g), ("undiscounted", None)):
        lines += [
            "",
            f"## Reward terms, {title}",
            "",
            "Change final − best: mean over training seeds and the paired 95% t-interval.",
            "",
            "| term | best | final | final − best | random | scripted |",
            "|---|---:|---:|---:|---:|---:|",
        ]

        def value(summary: dict[str, Any], name: str, key: str | None = key) -> float:
            return summary["undiscounted"][name] if key is None else summary["discounted"][key][name]

        for name in (*_measured(TERMS, refs["scripted"]), "total"):
            if name == "total":
                best = [s["best"]["return"][key or "1.0"] for s in seeds]
                final = [s["final"]["return"][key or "1.0"] for s in seeds]
                ref = {k: refs[k]["return"][key or "1.0"] for k in refs}
            else:
                best = [value(s["best"], name) for s in seeds]
                final = [value(s["final"], name) for s in seeds]
                ref = {k: value(refs[k], name) for k in refs}
            diff = paired_interval(np.subtract(final, best))
            label = f"**{name}**" if name == "total" else f"`{name}`"
            lines.append(
                f"| {label} | {np.mean(best):.3f} | {np.mean(final):.3f} | {_interval_text(*diff)} | "
                f"{ref['random']:.3f} | {ref['scripted']:.3f} |"
            )
    lines += [
        "",
        "## Which γ ranks the policies as success does",
        "",
        f"Over all {2 * len(seeds)} learned policies (best and final of each seed) and the random and scripted ones: "
        "Spearman's rank correlation between the mean discounted return and the success rate; and over seeds, the "
        "share whose best-versus-final order of discounted return is their order of success.",
        "",
        "| γ | rank correlation with success | seeds ordered as by success | final − best, return |",
        "|---:|---:|---:|---:|",
    ]
    policies = [s[k] for s in seeds for k in ("best", "final")] + [refs["random"], refs["scripted"]]
    successes = [p["success"] for p in policies]
    for gm in gammas:
        key = repr(float(gm))
        rho = spearman([p["return"][key] for p in policies], successes)
        agree = [
            np.sign(s["final"]["return"][key] - s["best"]["return"][key])
            == np.sign(s["final"]["success"] - s["best"]["success"])
            for s in seeds
        ]
        diff = paired_interval([s["final"]["return"][key] - s["best"]["return"][key] for s in seeds])
        mark = " (the runs')" if float(gm) == float(gamma) else ""
        lines.append(f"| {gm}{mark} | {rho:.2f} | {sum(agree)}/{len(seeds)} | {_interval_text(*diff)} |")
    success_diff = paired_interval([s["final"]["success"] - s["best"]["success"] for s in seeds])
    lines += [
        "",
        f"Success final − best: {_interval_text(*success_diff, digits=2)}.",
        "",
    ]
    if result.get("scripted_by_outcome"):
        lines += _outcome_section(result["scripted_by_outcome"], gamma)
    lines += _blinding_section(seeds, refs)
    return "\n".join(lines) + "\n"


#: The episode metrics of :func:`_blinding_section` (``EscortEnv.episode_metrics``), with their column names.
BLINDING = {
    "covering_radars": "covering radars",
    "blinded_radars": "blinded radars per step",
    "max_blinded": "most blinded at once",
    "jamming_efficiency": "jamming efficiency",
    "completion": "completion",
}


def _blinding_section(seeds: list[dict[str, Any]], refs: dict[str, Any]) -> list[str]:
    """How far each policy's jamming gets toward a safe release point: of the radars that cover it, how many it keeps
    from seeing the bomber there, on average and at most at once (the point is safe when all are).

    :param seeds: the per-seed results (``best`` and ``final`` summaries)
    :param refs: the ``random`` and ``scripted`` summaries
    :return: Markdown lines (none when the summaries predate these metrics, or on a level without jamming)
    """
    policies = [s[k] for s in seeds for k in ("best", "final")] + [refs["random"], refs["scripted"]]
    if not all(set(BLINDING) <= set(p.get("metrics", {})) for p in policies):
        return []
    if refs["scripted"]["metrics"]["max_blinded"] == 0:
        return []  # recon: nobody jams
    lines = [
        "## How far jamming gets toward a safe point",
        "",
        "Per episode: the radars that see the bomber at the release point unjammed (*covering*), how many of them "
        "jamming keeps from seeing it there (P_d < 0.5), on average over the steps and at most at once; the point is "
        "safe exactly when all covering radars are blind. Learned rows: mean over training seeds.",
        "",
        "| policy | " + " | ".join(BLINDING.values()) + " |",
        "|---|" + "---:|" * len(BLINDING),
    ]
    for label, group in (("best on validation", [s["best"] for s in seeds]), ("final", [s["final"] for s in seeds])):
        cells = [np.mean([p["metrics"][k] for p in group]) for k in BLINDING]
        lines.append(f"| MA2DBT, {label} | " + " | ".join(f"{c:.2f}" for c in cells) + " |")
    for name in ("random", "scripted"):
        lines.append(f"| {name} | " + " | ".join(f"{refs[name]['metrics'][k]:.2f}" for k in BLINDING) + " |")
    return [*lines, ""]


def _measured(terms: Sequence[str], summary: dict[str, Any]) -> list[str]:
    """The terms a page's JSON holds (a page measured before a term existed lacks it).

    :param terms: :data:`envs.escort.reward.TERMS`
    :param summary: one policy's :func:`summarise`
    :return: the terms in ``summary``, in ``terms`` order
    """
    return [name for name in terms if name in summary["undiscounted"]]


def _outcome_section(outcome: dict[str, Any], gamma: float) -> list[str]:
    """The page's section on the scripted policy's succeeding and failing episodes (:func:`by_outcome`).

    :param outcome: ``result["scripted_by_outcome"]``
    :param gamma: the runs' discount factor
    :return: Markdown lines
    """
    from envs.escort.reward import TERMS

    g = repr(float(gamma))
    groups = [(k, v) for k, v in (("succeeded", outcome["success"]), ("failed", outcome["failure"])) if v]
    head = " | ".join(f"{k} (γ = {gamma}) | {k} (undiscounted)" for k, _ in groups)
    lines = [
        "## What the reward pays the scripted policy for succeeding",
        "",
        "The scripted policy's evaluation episodes split by outcome: "
        + ", ".join(f"{v['episodes']} {k}, {v['episode_length']:.0f} steps on average" for k, v in groups)
        + ". A succeeding episode ends at the release; a failing one runs on and keeps collecting the per-step terms. "
        "Mean per episode of the group.",
        "",
        f"| term | {head} |",
        "|---|" + "---:|" * (2 * len(groups)),
    ]
    for name in (*_measured(TERMS, groups[0][1]), "total"):
        cells = []
        for _, v in groups:
            if name == "total":
                cells += [v["return"][g], v["return"]["1.0"]]
            else:
                cells += [v["discounted"][g][name], v["undiscounted"][name]]
        label = f"**{name}**" if name == "total" else f"`{name}`"
        lines.append(f"| {label} | " + " | ".join(f"{c:.3f}" for c in cells) + " |")
    if len(groups) == 2:
        won, lost = outcome["success"]["return"], outcome["failure"]["return"]
        ratio = f" ({won[g] / lost[g]:.2f}x)" if lost[g] > 0 else ""
        lines += [
            "",
            f"A succeeding episode is worth {won[g] - lost[g]:+.3f} against a failing one at γ = {gamma}{ratio} "
            f"and {won['1.0'] - lost['1.0']:+.3f} undiscounted.",
        ]
    return [*lines, ""]


def measure(
    runs: pathlib.Path,
    level: str,
    episodes: int,
    gammas: Sequence[float],
    seeds: Sequence[int] | None = None,
    progress: Callable[[str], None] = print,
) -> dict[str, Any]:
    """Evaluate the best and final policy of every finished run with validation, and the references.

    :param runs: the runs folder of :mod:`sb3_ma2dbt.benchmarks.escort_learning` (``--runs``)
    :param level: the level
    :param episodes: held-out episodes per policy
    :param gammas: discount factors compared (the runs' own is added)
    :param seeds: only these training seeds (None: all finished ones)
    :param progress: where a line per evaluated zip goes
    :return: everything :func:`render` shows
    :raises ValueError: no finished run with a best checkpoint; runs with different γ or env arguments
    """
    import time

    from sb3_ma2dbt.benchmarks.escort_learning import EVAL_SEED, _best_path
    from sb3_ma2dbt.common.evaluation import random_batch_act

    start = time.perf_counter()
    records = [r for r in _runs(runs, level, seeds) if _best_path(pathlib.Path(r["record_path"])).is_file()]
    if not records:
        raise ValueError(
            f"{runs / level}: no finished run with a best checkpoint (seed_<s>.json beside seed_<s>_best.zip; "
            "train with --validation-episodes)"
        )
    found = {json.dumps([r["hyperparams"].get("gamma"), r["env_kwargs"]], sort_keys=True) for r in records}
    if len(found) > 1:
        raise ValueError(f"{runs / level}: the runs differ in gamma or env arguments ({sorted(found)}); pass --seeds")
    from sb3_ma2dbt import MA2DBT

    gamma = float(records[0]["hyperparams"].get("gamma", inspect.signature(MA2DBT.__init__).parameters["gamma"].default))
    gammas = sorted({float(x) for x in gammas} | {gamma})
    env_kwargs = dict(records[0]["env_kwargs"])
    seeds_out = []
    for record in records:
        path = pathlib.Path(record["record_path"])
        best = evaluate_zip(_best_path(path), level, episodes, env_kwargs, gammas)
        final = evaluate_zip(path.with_suffix(".zip"), level, episodes, env_kwargs, gammas)
        progress(f"seed {record['seed']}: success {best['success']:.2f} -> {final['success']:.2f}")
        seeds_out.append(
            {"seed": record["seed"], "best_team_steps": record["best"]["team_steps"], "best": best, "final": final}
        )
    from envs.escort import EscortVecEnv

    venv = EscortVecEnv(episodes, seed=EVAL_SEED, level=level, **env_kwargs)
    random = summarise(play_with_terms(random_batch_act(venv.nvec_agent, venv.n_agents, seed=EVAL_SEED), venv), gammas)
    venv.close()
    scripted_episodes = scripted_with_terms(level, [EVAL_SEED + j for j in range(episodes)], env_kwargs)
    scripted = summarise(scripted_episodes, gammas)
    return {
        "runs": str(runs),
        "level": level,
        "episodes": episodes,
        "gamma": gamma,
        "gammas": gammas,
        "hyperparams": records[0]["hyperparams"],
        "env_kwargs": env_kwargs,
        "seeds": seeds_out,
        "references": {"random": random, "scripted": scripted},
        "scripted_by_outcome": by_outcome(scripted_episodes, gammas),
        "wall_s": time.perf_counter() - start,
        "date": str(datetime.date.today()),
    }


def _parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="python -m sb3_ma2dbt.benchmarks.reward_terms",
        description="Split the escort return of trained policies (best checkpoint and final) into its reward terms.",
    )
    parser.add_argument("--runs", required=True, help="a runs folder of benchmarks.escort_learning (--runs)")
    parser.add_argument("--level", default="recon", choices=("recon", "jam3", "jam6", "full"))
    parser.add_argument("--episodes", type=int, default=32, help="held-out evaluation episodes per policy")
    parser.add_argument("--gammas", type=float, nargs="+", default=list(DEFAULT_GAMMAS), help="discount factors compared")
    parser.add_argument("--seeds", type=int, nargs="+", default=None, help="only these training seeds")
    parser.add_argument("--out", default=str(DEFAULT_OUT), help="the page (its JSON goes beside it)")
    parser.add_argument("--note", default="", help="a paragraph about the results, printed under the machine line")
    parser.add_argument(
        "--render-only", action="store_true", help="evaluate nothing: write the page again from the JSON beside --out"
    )
    return parser


def main(argv: list[str] | None = None) -> None:
    """Measure and write the page.

    :param argv: command-line arguments (None: ``sys.argv``)
    """
    import torch as th

    from sb3_ma2dbt.benchmarks.escort_learning import page_argv

    argv = list(sys.argv[1:] if argv is None else argv)
    parser = _parser()
    args = parser.parse_args(argv)
    if args.episodes < 1:
        parser.error("--episodes must be >= 1")
    if any(not 0.0 < g <= 1.0 for g in args.gammas):
        parser.error(f"--gammas must lie in (0, 1], got {args.gammas}")
    if not args.render_only and not pathlib.Path(args.runs).is_dir():
        parser.error(f"--runs {args.runs}: no such folder")
    th.set_num_threads(1)
    out = pathlib.Path(args.out)
    if args.render_only:
        if not out.with_suffix(".json").is_file():
            parser.error(f"--render-only: no {out.with_suffix('.json')} to render from")
        result = json.loads(out.with_suffix(".json").read_text())
    else:
        try:
            result = measure(pathlib.Path(args.runs), args.level, args.episodes, args.gammas, args.seeds)
        except ValueError as error:
            parser.error(str(error))
    shown = page_argv(argv)
    page = render(result, shown, note=args.note)
    out.parent.mkdir(parents=True, exist_ok=True)
    write_atomic(out, page)
    if not args.render_only:
        write_atomic(out.with_suffix(".json"), json.dumps(result, indent=1))
    print(page)


if __name__ == "__main__":
    main()
