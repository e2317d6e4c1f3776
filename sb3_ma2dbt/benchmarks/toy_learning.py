"""``python -m sb3_ma2dbt.benchmarks.toy_learning``: MA2DBT vs a random policy (and MAT) on the comparison envs.

The comparison environments of the paper (section IV.A; ``envs/cleaner.py``, ``envs/fire_fighter.py``,
``envs/go_together.py`` and the football stand-in ``envs/empty_goal.py``) as composite-action tasks: one decision
chooses the next k primitive steps of every agent (``envs/composite.py``). For each env and k in {1, 3}:

* **MA2DBT** on the split view (k tokens per agent), the ``gae`` baseline (the package default);
* **MAT** (the preset of ``sb3_ma2dbt.ma2dbt.presets``): one token per agent over the product of its k
  sub-actions (4^3 = 64 options per agent for the grids, 19^3 = 6,859 for football at k = 3);
* **random**: uniformly random composite actions (so uniformly random primitives).

Same envs, same budget and the same evaluation for every row: the summed primitive reward of one episode, on the
evaluation seeds :data:`EVAL_SEEDS` (separate from the training seeds), stochastic policy (the trained policy
samples its actions; the torch generator is seeded before each evaluation so a run is reproducible). Football at
k = 4 (19^4 = 130,321 options per decision): the split view trains (4 tokens of 19); the product view's facts —
parameters, head size, peak memory, time per decision and per update — are measured in fresh subprocesses.
Writes ``docs/results/toy_envs.md``.

Where each setting lives:

* the hyperparameters of each algorithm on each env and k (env copies, policy, rollout length, minibatch, epochs,
  learning rate, width, baseline, reward scaling) — ``zoo_configs/toy_learning.yml`` (:data:`SETTINGS_FILE`,
  shipped in the wheel with the other zoo configs), read and checked once at import by :func:`load_settings`
  with the zoo's config checks (:mod:`sb3_ma2dbt.common.benchmark_settings`; no ``zoo`` extra needed);
* the comparison's protocol, the same for every row — the budgets, the "clearly better than random" margins and
  the env kwargs — in :data:`CONFIGS`; the evaluation seeds in :data:`EVAL_SEEDS`; the k's, training seeds and
  any ``--budget`` on the command line;
* how the settings were chosen (training seed 0 only): ``docs/results/toy_envs_tuning.md``.
"""

from __future__ import annotations

import argparse
import copy
import json
import resource
import statistics
import subprocess
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
import torch as th
from stable_baselines3.common.env_util import make_vec_env
from stable_baselines3.common.vec_env import VecNormalize

from sb3_ma2dbt import MA2DBT, MAT
from sb3_ma2dbt.common.evaluation import ModelActor, RandomActor, play, sample_std, t_interval
from sb3_ma2dbt.common.save_util import write_page
from sb3_ma2dbt.info import markdown
from sb3_ma2dbt.common.benchmark_settings import EntryFormat, Section, load_benchmark_settings
from sb3_ma2dbt.common.config_checks import CONFIG_DIR, ZooInputError
from sb3_ma2dbt.common import workers

__all__ = [
    "ALGORITHMS",
    "CONFIGS",
    "EVAL_SEEDS",
    "SETTINGS",
    "SETTINGS_FILE",
    "ToyConfig",
    "env_kwargs",
    "evaluate",
    "load_settings",
    "make_model",
    "product_view_facts",
    "random_returns",
    "settings",
    "train",
]

#: Evaluation seeds (env resets), separate from every training seed (training uses seeds < 1000).
EVAL_SEEDS: tuple[int, ...] = tuple(range(10_000, 10_020))
#: Seed of the random policy's action sampler.
RANDOM_POLICY_SEED = 12_345
#: The algorithms the benchmark trains: the sections of :data:`SETTINGS_FILE`.
ALGORITHMS: dict[str, type[MA2DBT]] = {"ma2dbt": MA2DBT, "mat": MAT}
#: The hyperparameters of every algorithm and env (RL Zoo format; the file's header says how it reads).
SETTINGS_FILE = CONFIG_DIR / "toy_learning.yml"
#: The key of an entry that holds the replacements at one k.
PER_K = "per_k"
#: What the benchmark reads of an entry: the RL Zoo keys n_envs, policy, policy_kwargs and normalize, and ``per_k``.
_ENTRY_FORMAT = EntryFormat(
    reader="the toy benchmark",
    instead={
        "n_timesteps": "the budgets are CONFIGS' (sb3_ma2dbt/benchmarks/toy_learning.py) or --budget",
        "env_kwargs": "the env kwargs are CONFIGS' and k is --ks",
    },
    replacements=PER_K,
    section_kind="algorithm section",
)


@dataclass(frozen=True)
class ToyConfig:
    """How one env is compared: the protocol of every row, not an algorithm's hyperparameters.

    The hyperparameters are in :data:`SETTINGS_FILE`; these stay here as a grid spec of ``experiments/`` holds
    its budget and env kwargs apart from the zoo configs.

    :param budget: training decisions (team-steps summed over the env copies) per k, for the tests and the page
    :param margin: how much higher than the random policy's mean return (same eval seeds) counts as clearly better
    :param env_kwargs: keyword arguments of the env besides ``steps_per_decision`` (the k), for every policy
    """

    budget: dict[int, int]
    margin: float
    env_kwargs: dict[str, Any] = field(default_factory=dict)


#: Per env: budget per k (the slow tests' and the page's) and the "clearly better than random" margin. How the
#: budgets and the settings of :data:`SETTINGS_FILE` were chosen: ``docs/results/toy_envs_tuning.md``.
CONFIGS: dict[str, ToyConfig] = {
    "Cleaner-v0": ToyConfig(budget={1: 80_000, 3: 40_000}, margin=5.0),
    "FireFighter-v0": ToyConfig(budget={1: 40_000, 3: 40_000}, margin=250.0),
    "GoTogether-v0": ToyConfig(budget={1: 16_384, 3: 32_768}, margin=30.0),
    "EmptyGoal-v0": ToyConfig(budget={1: 32_768, 3: 32_768}, margin=0.15),
}


def load_settings(path: str | Path) -> dict[str, dict[str, dict[str, Any]]]:
    """Read and check the benchmark's hyperparameters (the format: the header of ``zoo_configs/toy_learning.yml``).

    Every entry is checked as it will be built at every k it names and at any other k: an unknown key (of the
    algorithm, of its policy or of ``VecNormalize``), an RL Zoo key the benchmark does not read, a missing section
    or env are errors naming the file, the entry and the key
    (:func:`~sb3_ma2dbt.common.benchmark_settings.load_benchmark_settings`).

    :param path: the YAML file
    :return: algorithm → env id → entry (its ``per_k`` a mapping k → replacements)
    :raises ZooInputError: for anything the benchmark would not build as written
    """
    sections = {algo: Section(cls, tuple(CONFIGS), zoo_name=algo) for algo, cls in ALGORITHMS.items()}
    return load_benchmark_settings(path, sections, _ENTRY_FORMAT)


#: :data:`SETTINGS_FILE`, read and checked once (at import).
SETTINGS: dict[str, dict[str, dict[str, Any]]] = load_settings(SETTINGS_FILE)


def settings(algo: str, env_id: str, k: int) -> dict[str, Any]:
    """One algorithm's settings on one env at one k: its entry of :data:`SETTINGS`, ``per_k`` applied.

    :param algo: ``"ma2dbt"`` or ``"mat"``
    :param env_id: a registered id of :data:`CONFIGS`
    :param k: primitive steps per decision
    :return: a fresh copy: ``n_envs``, ``policy``, maybe ``normalize``, and the algorithm's arguments
    """
    if algo not in SETTINGS:
        raise ZooInputError(f"unknown algorithm {algo!r}; choose one of {list(SETTINGS)}")
    entry = SETTINGS[algo][env_id]
    base = {key: value for key, value in entry.items() if key != PER_K}
    return copy.deepcopy({**base, **entry.get(PER_K, {}).get(k, {})})


def env_kwargs(env_id: str, k: int) -> dict[str, Any]:
    """The env's keyword arguments at k steps per decision (the same for every policy, random included).

    :param env_id: a registered id of :data:`CONFIGS`
    :param k: primitive steps per decision
    :return: ``steps_per_decision`` and the env kwargs of :data:`CONFIGS`
    """
    return {"steps_per_decision": k, **CONFIGS[env_id].env_kwargs}


def make_model(algo: str, env_id: str, k: int, seed: int, n_envs: int | None = None, **overrides: Any) -> MA2DBT:
    """An untrained model on DummyVecEnv copies of ``env_id`` (k steps per decision) with :func:`settings`.

    :param algo: ``"ma2dbt"`` or ``"mat"``
    :param env_id: a registered id of :data:`CONFIGS`
    :param k: primitive steps per decision
    :param seed: training seed (env copies and networks)
    :param n_envs: env copies (None: the entry's ``n_envs``)
    :param overrides: arguments of the algorithm overriding the entry's
    :return: the model
    """
    entry = settings(algo, env_id, k)
    copies = entry.pop("n_envs")
    policy = entry.pop("policy")
    normalize = entry.pop("normalize", False)
    venv = make_vec_env(env_id, n_envs=copies if n_envs is None else n_envs, seed=seed, env_kwargs=env_kwargs(env_id, k))
    if normalize:
        venv = VecNormalize(venv, **(normalize if isinstance(normalize, dict) else {}))
    return ALGORITHMS[algo](policy, venv, seed=seed, device="cpu", **{**entry, **overrides})


def train(algo: str, env_id: str, k: int, seed: int, budget: int | None = None) -> MA2DBT:
    """Train one model for the env's budget (or ``budget`` decisions).

    :param algo: ``"ma2dbt"`` or ``"mat"``
    :param env_id: a registered id of :data:`CONFIGS`
    :param k: primitive steps per decision
    :param seed: training seed
    :param budget: decisions to train for (None: :data:`CONFIGS`)
    :return: the trained model
    """
    model = make_model(algo, env_id, k, seed)
    return model.learn(CONFIGS[env_id].budget[k] if budget is None else budget)


def evaluate(model: MA2DBT | None, env_id: str, k: int, seeds: tuple[int, ...] = EVAL_SEEDS) -> np.ndarray:
    """Episode returns (summed primitive rewards) of a model, or of the uniformly random policy, on fixed seeds.

    :param model: the trained model (stochastic actions), or None for a
        :class:`~sb3_ma2dbt.common.evaluation.RandomActor` seeded :data:`RANDOM_POLICY_SEED`
    :param env_id: a registered id of :data:`CONFIGS`
    :param k: primitive steps per decision
    :param seeds: the env's reset seeds, one episode each; torch's generator is seeded with
        :data:`RANDOM_POLICY_SEED` once, before the first
    :return: the returns, one per seed
    """
    actor = RandomActor(RANDOM_POLICY_SEED) if model is None else ModelActor(model, deterministic=False)
    results = play(actor, env_id, seeds, env_kwargs(env_id, k), generator_seed=RANDOM_POLICY_SEED)
    return np.asarray([r.values["return"] for r in results])


def random_returns(env_id: str, k: int, seeds: tuple[int, ...] = EVAL_SEEDS) -> np.ndarray:
    """The uniformly random policy's returns on ``seeds`` (see :func:`evaluate`)."""
    return evaluate(None, env_id, k, seeds)


# ---------------------------------------------------------------------- football k = 4, product vs split
_PROBE_N_STEPS = 32


def _probe(algo: str, k: int) -> dict[str, Any]:
    """Measure one model on the football stand-in at k steps per decision (run in a fresh process).

    :param algo: ``"mat"`` (product view: one token per agent over 19^k options) or ``"ma2dbt"`` (split view)
    :param k: primitive steps per decision
    :return: the facts (JSON-serialisable)
    """
    th.set_num_threads(1)
    rss_start = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    start = time.perf_counter()
    overrides: dict[str, Any] = {"n_steps": _PROBE_N_STEPS}
    if algo == "ma2dbt":
        overrides.update(batch_size=_PROBE_N_STEPS)
    model = make_model(algo, "EmptyGoal-v0", k, seed=0, n_envs=1, **overrides)
    build_s = time.perf_counter() - start
    policy = model.policy
    env = gym.make("EmptyGoal-v0", steps_per_decision=k)
    obs, _ = env.reset(seed=EVAL_SEEDS[0])
    decide = []
    for _ in range(3 + 9):
        tic = time.perf_counter()
        action = model.predict(obs)[0]
        decide.append(time.perf_counter() - tic)
        obs, _, terminated, truncated, _ = env.step(action)
        if terminated or truncated:
            obs, _ = env.reset()
    tic = time.perf_counter()
    model.learn(_PROBE_N_STEPS)  # one rollout and one update
    learn_s = time.perf_counter() - tic
    updates = []
    for _ in range(5):  # the same rollout again: the update alone
        tic = time.perf_counter()
        model.train()
        updates.append(time.perf_counter() - tic)
    return {
        "algo": algo,
        "k": k,
        "view": "split" if policy.split_actions else "product",
        "tokens_per_decision": int(policy.n_tokens),
        "options_per_token": int(policy.m_max),
        "head_outputs": int(policy.action_head.out_features),
        "parameters": int(sum(p.numel() for p in policy.parameters())),
        "build_s": build_s,
        "decision_ms": [1e3 * t for t in decide[3:]],
        "learn_one_rollout_s": learn_s,
        "rollout_decisions": _PROBE_N_STEPS,
        "n_epochs": int(model.n_epochs),
        "batch_size": int(model.batch_size),
        "update_s": updates,
        "peak_rss_mib": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024,
        "rss_after_imports_mib": rss_start / 1024,
    }


def product_view_facts(algo: str, k: int, timeout: float = 600.0) -> dict[str, Any]:
    """:func:`_probe` in a fresh Python process (so its peak memory is its own), or the reason it failed.

    :param algo: ``"mat"`` or ``"ma2dbt"``
    :param k: primitive steps per decision
    :param timeout: seconds before the probe counts as failed
    :return: the facts, or ``{"algo", "k", "error"}``
    """
    code = f"import json; from sb3_ma2dbt.benchmarks.toy_learning import _probe; print(json.dumps(_probe({algo!r}, {k})))"
    try:
        done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=timeout, check=False)
    except subprocess.TimeoutExpired:
        return {"algo": algo, "k": k, "error": f"no result within {timeout:.0f} s"}
    if done.returncode != 0:
        tail = (done.stderr or done.stdout).strip().splitlines()[-1:] or [f"exit status {done.returncode}"]
        return {"algo": algo, "k": k, "error": f"exit status {done.returncode}: {tail[0]}"}
    return json.loads(done.stdout.strip().splitlines()[-1])


def _median_range(values: list[float], fmt: str) -> str:
    return f"{statistics.median(values):{fmt}} ({min(values):{fmt}}–{max(values):{fmt}})"


def _facts_table(facts: list[dict[str, Any]]) -> str:
    lines = [
        "| model (view) | tokens × options | head outputs | parameters | peak RSS MiB (after imports) "
        "| decision ms, median (min–max) | update s, median (min–max) | one rollout + update s |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for f in facts:
        if "error" in f:
            lines.append(f"| {f['algo']} k={f['k']} | failed: {f['error']} | | | | | | |")
            continue
        lines.append(
            f"| {f['algo']} ({f['view']}, k={f['k']}) | {f['tokens_per_decision']} × {f['options_per_token']:,} "
            f"| {f['head_outputs']:,} | {f['parameters']:,} | {f['peak_rss_mib']:.0f} ({f['rss_after_imports_mib']:.0f}) "
            f"| {_median_range(f['decision_ms'], '.2f')} | {_median_range(f['update_s'], '.2f')} "
            f"| {f['learn_one_rollout_s']:.1f} |"
        )
    return "\n".join(lines)


def _settings_text(algo: str, env_ids: list[str], ks: list[int]) -> str:
    """The page's account of one algorithm's settings: per env, the ks that share settings and those settings.

    :param algo: ``"ma2dbt"`` or ``"mat"``
    :param env_ids: the envs of the run
    :param ks: the ks of the run
    :return: ``"Cleaner-v0 (k = 1, 3): `{...}`; ..."``
    """
    parts = []
    for env_id in env_ids:
        groups: dict[str, list[int]] = {}
        for k in ks:
            groups.setdefault(repr(settings(algo, env_id, k)), []).append(k)
        parts += [f"{env_id} (k = {', '.join(map(str, group))}): `{text}`" for text, group in groups.items()]
    return "; ".join(parts)


def _train_and_score(algo: str, env_id: str, k: int, seed: int, budget: int) -> tuple[float, float]:
    """Train one run and evaluate it (one torch thread; a pool worker or the main process).

    :param algo: ``"ma2dbt"`` or ``"mat"``
    :param env_id: a registered id of :data:`CONFIGS`
    :param k: primitive steps per decision
    :param seed: training seed
    :param budget: training decisions
    :return: the mean evaluation return and the training seconds
    """
    th.set_num_threads(1)
    tic = time.perf_counter()
    model = train(algo, env_id, k, seed, budget)
    seconds = time.perf_counter() - tic
    score = float(evaluate(model, env_id, k).mean())
    print(f"{env_id} k={k} {algo} seed {seed}: {score:.2f} ({seconds:.0f} s)", flush=True)
    return score, seconds


def main(argv: list[str] | None = None) -> None:
    """Train every algorithm × env × k × seed, evaluate, measure the football product view, write the page.

    :param argv: command-line arguments
    """
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    parser.add_argument("--ks", type=int, nargs="+", default=[1, 3])
    parser.add_argument("--envs", nargs="+", default=list(CONFIGS))
    parser.add_argument("--algos", nargs="+", default=["ma2dbt", "mat"])
    parser.add_argument("--budget", type=int, default=None, help="training decisions per run (default: CONFIGS' budgets)")
    parser.add_argument("--jobs", type=int, default=1, help="training runs in parallel (processes of one thread each)")
    parser.add_argument("--mat-ks", type=int, nargs="+", default=[3], help="the k at which MAT runs")
    parser.add_argument("--out", default="docs/results/toy_envs.md")
    args = parser.parse_args(argv)
    th.set_num_threads(1)
    script_start = time.perf_counter()

    facts = [product_view_facts("mat", 4), product_view_facts("ma2dbt", 4)]
    print(_facts_table(facts), flush=True)

    tasks = [
        (algo, env_id, k, seed, args.budget or CONFIGS[env_id].budget[k])
        for env_id in args.envs
        for k in args.ks
        for algo in args.algos
        if algo != "mat" or k in args.mat_ks
        for seed in args.seeds
    ]
    if args.jobs > 1:
        with workers.pool(args.jobs) as pool:
            results = pool.starmap(_train_and_score, tasks)
    else:
        results = [_train_and_score(*task) for task in tasks]
    done = dict(zip(tasks, results))

    rows = []
    for env_id in args.envs:
        for k in args.ks:
            rand = random_returns(env_id, k)
            rows.append((env_id, k, "random", [float(rand.mean())], [0.0], 0))
            print(f"{env_id} k={k} random: {rand.mean():.2f} (episodes: ± {sample_std(rand):.2f})", flush=True)
            for algo in [a for a in args.algos if a != "mat" or k in args.mat_ks]:
                budget = args.budget or CONFIGS[env_id].budget[k]
                runs = [done[(algo, env_id, k, seed, budget)] for seed in args.seeds]
                rows.append((env_id, k, algo, [r[0] for r in runs], [r[1] for r in runs], budget))

    lines = [
        "| env | k | policy | budget (decisions) | return, mean ± std over seeds | 95% t interval | per seed "
        "| margin over random | train s (mean) |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    random_of = {(env_id, k): scores[0] for env_id, k, algo, scores, _, _ in rows if algo == "random"}
    for env_id, k, algo, scores, seconds, budget in rows:
        if algo == "random":
            lines.append(f"| {env_id} | {k} | random | – | {scores[0]:.2f} | – | – | – | – |")
            continue
        gap = np.mean(scores) - random_of[(env_id, k)]
        per_seed = ", ".join(f"{s:.2f}" for s in scores)
        mean, std, half = t_interval(scores)
        ci = f"[{mean - half:.2f}, {mean + half:.2f}]" if len(scores) > 1 else "–"
        lines.append(
            f"| {env_id} | {k} | {algo} | {budget:,} | {mean:.2f} ± {std:.2f} | {ci} | {per_seed} "
            f"| {gap:+.2f} (needed {CONFIGS[env_id].margin:+.2f}) | {np.mean(seconds):.0f} |"
        )
    table = "\n".join(lines)
    print(table)
    total_min = (time.perf_counter() - script_start) / 60
    command = "python -m sb3_ma2dbt.benchmarks.toy_learning " + " ".join(argv if argv is not None else sys.argv[1:])
    budget_text = (
        f"{args.budget:,} decisions" if args.budget else "the budgets of `CONFIGS` (column 4; the same as the slow tests')"
    )
    page = f"""# The comparison envs: MA2DBT vs random (and MAT) at k = 1 and 3; football at k = 4

Command: `{command.strip()}` ({total_min:.0f} min on the machine below, which other jobs shared).

Envs (``envs/``, [the env page](../toy_envs.md)): `Cleaner-v0` (2 agents, 200 steps), `FireFighter-v0` (3 fighters,
4 houses, 100 steps), `GoTogether-v0` (2 agents, 200 steps), `EmptyGoal-v0` (a numpy **stand-in** for GRF's
`academy_empty_goal`, not GRF; 1 player, 19 actions, 400 steps), each with k primitive steps per decision. A
return is the summed primitive reward of one episode, so the numbers are comparable across k.

- Training: DummyVecEnv copies (`n_envs` below), training seeds {args.seeds} (env copies and networks),
  {budget_text} (team-steps summed over copies) per run; the settings of `zoo_configs/toy_learning.yml`
  (the algorithm's defaults otherwise), per env and k:
  MA2DBT (split view): {_settings_text("ma2dbt", args.envs, args.ks)}.
  MAT (the `MAT` preset: product view, vanilla block, GAE, 15 epochs, one minibatch per rollout, lr 5e-4, unless
  set here), at k in {args.mat_ks}: {_settings_text("mat", args.envs, args.mat_ks)}
  (at k = 1 the product view is the split view: one token of 4 or 19 options per agent).
- Evaluation: one episode on each of the seeds {EVAL_SEEDS[0]}–{EVAL_SEEDS[-1]} (never used in training),
  **stochastic** policy (`predict(deterministic=False)`, torch generator seeded with {RANDOM_POLICY_SEED} first); a
  seed's score is its mean return over these {len(EVAL_SEEDS)} episodes. Random: uniformly random composite
  actions (`RandomActor`, seeded {RANDOM_POLICY_SEED}: the draws of `action_space.sample()`) on the same eval seeds.
- "± std": the sample standard deviation (ddof = 1) over training seeds.
- "Margin over random": the mean over seeds minus random's mean; the tests
  (`tests/test_toy_learning.py`, `pytest -m slow`) require this margin for one training seed.

{table}

## Football stand-in at k = 4: the product view

19^4 = 130,321 options per decision. MAT's product view is one token over all of them: its output head and its
option embedding each have 130,321 rows. MA2DBT's split view is 4 tokens of 19. Each row below was measured in a
fresh process (`product_view_facts`): build, 9 `predict` calls after 3 warm-ups, `learn` of one rollout of
{_PROBE_N_STEPS} decisions (1 env) with one update, then 5 more updates on the same rollout (`model.train()`).
Peak RSS is the process's maximum resident memory (imports included; the value after imports in brackets).

{_facts_table(facts)}

## Machine

{markdown()}
"""
    out = write_page(args.out, page)
    print(f"wrote {out} ({total_min:.1f} min)")


if __name__ == "__main__":
    main()
