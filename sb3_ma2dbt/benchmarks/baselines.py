"""``python -m sb3_ma2dbt.benchmarks.baselines``: every algorithm on Go Together and Fire Fighter at one budget.

Rows: MA2DBT (counterfactual baseline), MAT (``MA2DBT``, counterfactual baseline,
vanilla blocks and one token per agent over the product of
its sub-actions; not the MAT preset), MAPPO, IPPO (SB3's PPO over SuperSuit, MAPPO's PPO settings) and
MADDPG (openai/maddpg's settings with its learning start and update period scaled to the budget), plus the
uniformly random policy. Each algorithm trains ``--seeds`` runs of ``--budget`` team-steps (env
transitions of the whole team; IPPO's agent-step counter runs ``n_agents`` times faster for the same
transitions), one env, one CPU thread. Each trained model is then evaluated on ``--eval-episodes``
episodes of the team view reset with the fixed evaluation seeds 10 000, 10 001, … (never used in
training), stochastic actions (every policy samples as it did in training), torch seeded per episode.
The table gives the mean over seeds of each run's mean evaluation return, ± the sample standard deviation
(ddof = 1) over seeds, and a 95 % t interval of the mean. Hyperparameters are fixed, not tuned on these seeds: the
section ``baselines`` of ``zoo_configs/benchmarks.yml`` (one section per row, an entry per env), read and checked at
import into :data:`ROWS`; the settings that scale with the run (IPPO's minibatch in agent-steps, MADDPG's learning
start) are each row's ``per_run`` here.
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import gymnasium as gym
import torch as th

import envs  # noqa: F401  (registers the env ids)
from sb3_ma2dbt import registry
from sb3_ma2dbt.common.benchmark_settings import BENCHMARKS_FILE, EntryFormat, Section, benchmark_settings, split_entry
from sb3_ma2dbt.common.config_checks import ZooInputError
from sb3_ma2dbt.common.evaluation import Actor, ModelActor, RandomActor, episode_means, play, t_interval
from sb3_ma2dbt.common.save_util import write_page
from sb3_ma2dbt.info import markdown

ENV_IDS = ("GoTogether-v0", "FireFighter-v0")
EVAL_SEED = 10_000

#: Row of the table → its algorithm's registry name (:data:`sb3_ma2dbt.registry.ALGORITHMS`).
ROW_ALGORITHMS: dict[str, str] = {"MA2DBT": "ma2dbt", "MAT": "ma2dbt", "MAPPO": "mappo", "IPPO": "ippo", "MADDPG": "maddpg"}
#: What the benchmark reads of an entry: policy, policy_kwargs and the algorithm's arguments (one env per run).
_ENTRY_FORMAT = EntryFormat(
    reader="the baselines benchmark",
    zoo_keys=frozenset({"policy", "policy_kwargs"}),
    required=("policy",),
    instead={"n_timesteps": "the budget is --budget", "n_envs": "every row trains on one env"},
    section_kind="row",
)
#: The section ``baselines`` of ``zoo_configs/benchmarks.yml``: row → env id → entry, read and checked at import
#: (each row's keys against its algorithm's constructor, which the benchmark calls itself: IPPO's ``n_copies`` is
#: its argument here, not the zoo's ``n_envs``).
SETTINGS: dict[str, dict[str, dict[str, Any]]] = benchmark_settings(
    "baselines",
    {row: Section(registry.algorithm(algo).load(), ENV_IDS) for row, algo in ROW_ALGORITHMS.items()},
    _ENTRY_FORMAT,
)


def _shared(rows: tuple[str, ...], key: str | None = None) -> Any:
    """The settings that ``rows`` share on every env (or the one value of ``key`` that they share).

    :param rows: rows of :data:`SETTINGS`
    :param key: one setting (None: every algorithm argument the rows share, in the first row's order)
    :return: the value of ``key``, or a dict of the shared arguments
    :raises ZooInputError: when the rows hold different values of ``key``
    """
    entries = [split_entry(SETTINGS[row][env_id])[1] for row in rows for env_id in ENV_IDS]
    if key is None:
        return {k: v for k, v in entries[0].items() if all(k in e and e[k] == v for e in entries)}
    values = {repr(e.get(key)) for e in entries}
    if len(values) != 1:
        raise ZooInputError(f"{BENCHMARKS_FILE}: baselines: rows {list(rows)} must share one {key!r}, got {sorted(values)}")
    return entries[0][key]


#: The PPO settings shared by MA2DBT, MAT, MAPPO and IPPO (per rollout: 256 team-steps, one minibatch), as the page
#: states them: the arguments these rows' entries share.
PPO_COMMON: dict[str, Any] = _shared(("MA2DBT", "MAT", "MAPPO", "IPPO"))
#: Team-steps per minibatch of every row: the ``batch_size`` of the entries of MA2DBT, MAT, MAPPO and MADDPG (IPPO's
#: minibatch is this many team-steps, ``BATCH · n_agents`` agent-steps; MADDPG learns from ``BATCH`` steps at least).
BATCH: int = _shared(("MA2DBT", "MAT", "MAPPO", "MADDPG"), "batch_size")


@dataclass(frozen=True)
class Row:
    """One row of the table: a registered algorithm (:data:`sb3_ma2dbt.registry.ALGORITHMS`) and its settings.

    :param algo: the registry name
    :param entries: env id → the row's entry of :data:`SETTINGS` (the policy and the constructor's settings besides
        the env, ``seed`` and ``device``)
    :param per_run: settings that scale with the run, ``(budget, n_agents) -> kwargs``
    """

    algo: str
    entries: dict[str, dict[str, Any]]
    per_run: Callable[[int, int], dict[str, Any]] = field(default=lambda budget, n_agents: {})


#: Settings of a row that scale with the run: IPPO's minibatch of BATCH team-steps is BATCH · n_agents agent-steps;
#: MADDPG's learning start is openai/maddpg's (25 600 of 1M steps) scaled to the budget.
_PER_RUN: dict[str, Callable[[int, int], dict[str, Any]]] = {
    "IPPO": lambda budget, n_agents: {"batch_size": BATCH * n_agents},
    "MADDPG": lambda budget, n_agents: {"learning_starts": max(budget // 20, BATCH)},
}

#: The page's rows (their settings: :data:`SETTINGS`). The page was produced with the counterfactual baseline for
#: both transformer rows (MA2DBT's default when it ran); it is pinned so that the command reproduces the page.
#: "MAT" is MA2DBT with vanilla blocks and the product view (one token per agent) at the shared PPO settings,
#: **not** the ``MAT`` preset (:mod:`sb3_ma2dbt.ma2dbt.presets`: GAE, 15 epochs, post-LN blocks, MAT's
#: cross-attention), which would no longer be what ``docs/results/baselines.md`` reports.
ROWS: dict[str, Row] = {
    row: Row(algo, SETTINGS[row], _PER_RUN.get(row, lambda budget, n_agents: {})) for row, algo in ROW_ALGORITHMS.items()
}


def build(algo: str, env_id: str, seed: int, budget: int) -> Any:
    """A fresh model of one row on one env, the class read from the algorithm registry.

    :param algo: a key of :data:`ROWS` (``MA2DBT``, ``MAT``, ``MAPPO``, ``IPPO`` or ``MADDPG``)
    :param env_id: a registered id
    :param seed: the training seed
    :param budget: team-steps of training (MADDPG's learning start scales with it)
    :return: the model
    :raises ValueError: for an unknown row, or an env the row has no entry for
    """
    if algo not in ROWS:
        raise ValueError(f"Unknown algorithm {algo!r}; rows: {', '.join(ROWS)}.")
    row = ROWS[algo]
    if env_id not in row.entries:
        raise ValueError(
            f"No settings of {algo} on {env_id!r} in {BENCHMARKS_FILE} (section baselines); envs: {list(ENV_IDS)}"
        )
    zoo, kwargs = split_entry(row.entries[env_id])
    kwargs.update(row.per_run(budget, n_agents_of(env_id)))
    return registry.algorithm(row.algo).load()(zoo["policy"], env_id, seed=seed, device="cpu", **kwargs)


def timesteps(algo: str, env_id: str, budget: int) -> int:
    """The ``learn`` budget of a row: ``budget`` team-steps, in agent-steps for an algorithm off the team view (IPPO).

    :param algo: a key of :data:`ROWS`
    :param env_id: a registered id
    :param budget: team-steps
    :return: the algorithm's own timesteps
    """
    return budget if registry.algorithm(ROWS[algo].algo).team_view else budget * n_agents_of(env_id)


def n_agents_of(env_id: str) -> int:
    """The number of agents of a registered env.

    :param env_id: a registered id
    :return: its ``n_agents``
    """
    env = gym.make(env_id)
    try:
        return int(env.unwrapped.n_agents)  # type: ignore[attr-defined]
    finally:
        env.close()


def evaluate(actor: Actor, env_id: str, episodes: int) -> float:
    """Mean return over ``episodes`` episodes on the fixed evaluation seeds (torch seeded per episode).

    :param actor: a :class:`~sb3_ma2dbt.common.evaluation.ModelActor` (stochastic) or a ``RandomActor``
    :param env_id: a registered id
    :param episodes: evaluation episodes, on seeds :data:`EVAL_SEED`, :data:`EVAL_SEED` + 1, ...
    :return: the mean return
    """
    results = play(actor, env_id, range(EVAL_SEED, EVAL_SEED + episodes))
    return episode_means(results, ["return"])["return"]


def main(argv: list[str] | None = None) -> None:
    """Train and evaluate every algorithm, print the table and write ``docs/results/baselines.md``.

    :param argv: command-line arguments (None: ``sys.argv``)
    """
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--budget", type=int, default=6_144, help="team-steps of training per run")
    parser.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    parser.add_argument("--eval-episodes", type=int, default=10)
    parser.add_argument("--algos", nargs="+", default=list(ROWS), choices=list(ROWS))
    parser.add_argument("--envs", nargs="+", default=list(ENV_IDS), choices=list(ENV_IDS))
    parser.add_argument("--out", default="docs/results/baselines.md")
    args = parser.parse_args(argv)
    th.set_num_threads(1)
    began = time.perf_counter()

    results: dict[tuple[str, str], list[float]] = {}
    seconds: dict[tuple[str, str], list[float]] = {}
    for env_id in args.envs:
        results[("random", env_id)] = [evaluate(RandomActor(seed), env_id, args.eval_episodes) for seed in args.seeds]
        for algo in args.algos:
            for seed in args.seeds:
                start = time.perf_counter()
                model = build(algo, env_id, seed, args.budget)
                model.learn(timesteps(algo, env_id, args.budget))
                seconds.setdefault((algo, env_id), []).append(time.perf_counter() - start)
                score = evaluate(ModelActor(model, deterministic=False), env_id, args.eval_episodes)
                results.setdefault((algo, env_id), []).append(score)
                print(f"{env_id:16s} {algo:7s} seed {seed}: {score:9.2f}  ({seconds[(algo, env_id)][-1]:.0f} s)", flush=True)
                model.env.close()

    header = "| algorithm | " + " | ".join(args.envs) + " | train time per run (s) |"
    rows = [header, "|" + "---|" * (len(args.envs) + 2)]
    for algo in ["random", *args.algos]:
        cells = []
        for env_id in args.envs:
            mean, std, half = t_interval(results[(algo, env_id)])
            per_seed = ", ".join(f"{v:.1f}" for v in results[(algo, env_id)])
            cells.append(f"{mean:.1f} ± {std:.1f} (95 % CI ± {half:.1f}; seeds: {per_seed})")
        times = [t for env_id in args.envs for t in seconds.get((algo, env_id), [])]
        cells.append(f"{statistics.median(times):.0f}" if times else "—")
        rows.append(f"| {algo} | " + " | ".join(cells) + " |")
    table = "\n".join(rows)
    print(table)

    used = sys.argv[1:] if argv is None else argv
    command = "python -m sb3_ma2dbt.benchmarks.baselines" + (f" {' '.join(used)}" if used else "")
    minutes = (time.perf_counter() - began) / 60
    page = f"""# Baselines: MA2DBT, MAT, MAPPO, IPPO and MADDPG on Go Together and Fire Fighter

Produced by `{command}` (issue 6) in {minutes:.0f} minutes of wall time.

- **Budget**: {args.budget:,} team-steps of training per run (env transitions of the whole team; IPPO's
  counter of agent-steps ran to {args.budget:,} × n_agents), one env, one CPU thread.
- **Seeds**: training seeds {args.seeds}; every run evaluated on {args.eval_episodes} episodes reset with the
  fixed evaluation seeds {EVAL_SEED}, {EVAL_SEED + 1}, … (not used in training), **stochastic** actions.
- **Cell**: mean over training seeds of each run's mean evaluation return ± the sample standard deviation
  (ddof = 1) over seeds, the half-width of a 95 % t interval of that mean, and each seed's value. Higher is better.
- **Settings** (fixed, not tuned on these seeds): MA2DBT, MAT, MAPPO and IPPO share PPO's
  {PPO_COMMON} with one minibatch of 256 team-steps per epoch; MA2DBT and MAT with their default
  transformer (width 64, one block; MAT = vanilla blocks and one token per agent); MAPPO with its defaults
  (64-64 ReLU MLPs, value normalisation, Huber loss, value clipping 0.2); IPPO = SB3's PPO over SuperSuit
  with one copy of the env. MADDPG with openai/maddpg's settings (lr 1e-2, γ 0.95, τ 0.01, grad clip 0.5,
  64-64 MLPs), except batch 256, an update every 10 steps and learning from step budget/20 (openai's
  25 600 and every 100 steps do not fit this budget).
- The random row is the uniformly random joint action.
- In both envs every agent has one `Discrete` action, so MA2DBT's split view and MAT's product view
  decide the same tokens: the MA2DBT–MAT difference here is the blocks (DeLighT vs vanilla), not the
  composite-action split.

{table}

Reference points ([the env page](../toy_envs.md)): Go Together's optimum is 9.5 (the goal in 23 steps
without a penalty); Fire Fighter's returns are minus the summed fire levels over 100 steps.

## System

{markdown()}
"""
    out = write_page(args.out, page)
    print(f"wrote {out}")


if __name__ == "__main__":
    main()
