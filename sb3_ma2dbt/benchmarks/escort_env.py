"""``python -m sb3_ma2dbt.benchmarks.escort_env``: EscortEnv speed and the scripted policy's metrics.

Speed: team-steps per second of ``env.step`` with random actions (drawn before the clock
starts), on one core: the ParallelEnv alone over 1, 3, 6 and 12 UAVs, with the numpy step
(``fast=False``) and with the compiled step (``fast=True``, :mod:`envs.escort.fast_step`), 16
copies of the team view (``gymnasium.make("EscortEnv-v0")``, the default: compiled) in SB3's
``DummyVecEnv`` (team-steps = 16 x vec steps), and :class:`envs.escort.EscortVecEnv` (the batched
VecEnv, one C call for all copies) with 1, 8 and 16 copies, without and with ``info["state"]``.
Median of the repeats, with min and max. Goals: >= 5,000 team-steps/s for one 6-UAV env (issue 4,
the compiled step); 16 copies of ``EscortVecEnv`` >= 2x the team-steps/s of one bare 6-UAV
ParallelEnv (issue 13), both measured in the same run.

Scripted policy: :class:`envs.escort.ScriptedPolicy` on ``--seeds`` evaluation seeds (from
``--first-seed``, never used to tune it), every metric's mean, sample standard deviation (ddof = 1) and 95%
bootstrap interval of the mean. Both tables are printed and written to
``docs/results/escort_env.md`` with the command, the machine and the date.
"""

from __future__ import annotations

import argparse
import os
import statistics
import subprocess
import sys
import time
from typing import Any

import numpy as np
import torch

from sb3_ma2dbt.common.evaluation import MEASURED, ScriptedActor, bootstrap_ci, play, sample_std
from sb3_ma2dbt.common.save_util import write_page
from sb3_ma2dbt.info import markdown


def time_parallel(
    n_agents: int, steps: int, repeats: int, seed: int = 0, fast: bool | None = None
) -> tuple[float, float, float]:
    """Team-steps per second of the ParallelEnv's ``step`` with random actions.

    :param n_agents: number of UAVs
    :param steps: steps per timed repeat
    :param repeats: timed repeats (after one warm-up)
    :param seed: seed of the env and of the actions
    :param fast: the env's ``fast`` argument: ``False`` the numpy step, ``True`` the compiled step, ``None`` the default
    :return: median, min and max steps per second
    """
    from envs.escort import parallel_env

    env = parallel_env(n_agents=n_agents, fast=fast)
    rng = np.random.default_rng(seed)
    actions = rng.integers(0, env.nvec, size=(steps, n_agents, len(env.nvec)))
    names = env.possible_agents
    batches = [[dict(zip(names, actions[t])) for t in range(steps)] for _ in range(repeats + 1)]
    rates = []
    env.reset(seed=seed)
    for r, batch in enumerate(batches):
        start = time.perf_counter()
        for act in batch:
            if not env.agents:
                env.reset()
            env.step(act)
        elapsed = time.perf_counter() - start
        if r:  # the first pass warms up
            rates.append(steps / elapsed)
    return statistics.median(rates), min(rates), max(rates)


def time_vec(n_envs: int, steps: int, repeats: int, seed: int = 0) -> tuple[float, float, float]:
    """Team-steps per second of ``n_envs`` team views in SB3's ``DummyVecEnv`` with random actions.

    :param n_envs: number of env copies
    :param steps: vec steps per timed repeat
    :param repeats: timed repeats (after one warm-up)
    :param seed: seed of the envs and of the actions
    :return: median, min and max team-steps per second (``n_envs`` per vec step)
    """
    import gymnasium
    from stable_baselines3.common.vec_env import DummyVecEnv

    import envs  # noqa: F401 - registers EscortEnv-v0

    vec = DummyVecEnv([lambda: gymnasium.make("EscortEnv-v0") for _ in range(n_envs)])
    vec.seed(seed)
    return _time_vec(vec, steps, repeats, seed)


def _time_vec(vec: Any, steps: int, repeats: int, seed: int) -> tuple[float, float, float]:
    """Team-steps per second of ``vec.step`` with random actions (drawn before the clock starts); closes ``vec``.

    :param vec: a VecEnv of team views (seeded)
    :param steps: vec steps per timed repeat
    :param repeats: timed repeats (after one warm-up)
    :param seed: seed of the actions
    :return: median, min and max team-steps per second (``num_envs`` per vec step)
    """
    vec.reset()
    nvec, n_envs = vec.action_space.nvec, vec.num_envs
    rng = np.random.default_rng(seed)
    rates = []
    for r in range(repeats + 1):
        actions = rng.integers(0, nvec, size=(steps, n_envs, len(nvec)))
        start = time.perf_counter()
        for t in range(steps):
            vec.step(actions[t])
        elapsed = time.perf_counter() - start
        if r:  # the first pass warms up
            rates.append(n_envs * steps / elapsed)
    vec.close()
    return statistics.median(rates), min(rates), max(rates)


def time_escort_vec(
    n_envs: int, steps: int, repeats: int, seed: int = 0, with_state: bool = False
) -> tuple[float, float, float]:
    """Team-steps per second of :class:`envs.escort.EscortVecEnv` (6 UAVs, the compiled step) with random actions.

    :param n_envs: number of env copies
    :param steps: vec steps per timed repeat
    :param repeats: timed repeats (after one warm-up)
    :param seed: seed of the envs and of the actions
    :param with_state: build ``info["state"]`` every step
    :return: median, min and max team-steps per second (``n_envs`` per vec step)
    """
    from envs.escort import EscortVecEnv

    return _time_vec(EscortVecEnv(n_envs, seed=seed, with_state=with_state), steps, repeats, seed)


def scripted_metrics(seeds: list[int]) -> dict[str, list[float]]:
    """Episode metrics of the scripted policy on each seed (on the team view ``EscortEnv-v0``, default scenario).

    :param seeds: evaluation seeds
    :return: metric name -> one value per seed
    """
    results = play(ScriptedActor(), "EscortEnv-v0", seeds)
    return {key: [r.values[key] for r in results] for key in results[0].values if key not in MEASURED}


def small_op_microseconds(repeats: int = 5, calls: int = 100_000) -> float:
    """Median cost of one tiny numpy operation (``a * 2.0`` on a 7 x 8 array), a yardstick of the machine.

    :param repeats: timed repeats
    :param calls: operations per repeat
    :return: microseconds per operation
    """
    a = np.zeros((7, 8))
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        for _ in range(calls):
            a * 2.0
        times.append((time.perf_counter() - start) / calls * 1e6)
    return statistics.median(times)


def lscpu() -> str:
    """The machine as ``lscpu`` describes it (model, cores, caches), or a note when it is missing."""
    try:
        out = subprocess.run(["lscpu"], capture_output=True, text=True, check=True).stdout
    except (OSError, subprocess.CalledProcessError):
        return "lscpu not available"
    keep = ("Architecture", "Model name", "CPU(s)", "Thread(s) per core", "Core(s) per socket", "L2 cache", "L3 cache")
    return "\n".join(line for line in out.splitlines() if line.split(":")[0].strip() in keep)


def main(argv: list[str] | None = None) -> str:
    """Run the benchmark, print the tables and write the results page.

    :param argv: command-line arguments (default: ``sys.argv[1:]``)
    :return: the page's Markdown
    """
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--steps", type=int, default=3000, help="steps per timed repeat (one env)")
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--vec-steps", type=int, default=300, help="vec steps per timed repeat (16 envs, DummyVecEnv)")
    parser.add_argument("--batched-steps", type=int, default=19_200, help="team-steps per timed repeat (EscortVecEnv)")
    parser.add_argument("--seeds", type=int, default=100, help="evaluation seeds of the scripted policy (0: skip)")
    parser.add_argument("--first-seed", type=int, default=10_000)
    parser.add_argument("--out", default="docs/results/escort_env.md")
    args = parser.parse_args(argv)
    torch.set_num_threads(1)

    load_before = os.getloadavg()[0] if hasattr(os, "getloadavg") else float("nan")
    op_us = small_op_microseconds()
    timings: list[tuple[str, int, tuple[float, float, float]]] = []  # (label, copies, (median, min, max))

    def record(label: str, copies: int, result: tuple[float, float, float]) -> float:
        timings.append((label, copies, result))
        print(f"| {label} | {copies} | {result[0]:,.0f} | {result[1]:,.0f} | {result[2]:,.0f} |", flush=True)
        return result[0]

    six = 0.0
    for fast, step_name in ((False, "numpy"), (True, "compiled")):
        for n in (1, 3, 6, 12):
            label = f"ParallelEnv, {step_name} step, {n} UAV{'s' if n > 1 else ''}"
            med = record(label, 1, time_parallel(n, args.steps, args.repeats, fast=fast))
            six = med if n == 6 and fast else six
    label = "`EscortEnv-v0` team view in DummyVecEnv (default step: compiled), 6 UAVs"
    dummy = record(label, 16, time_vec(16, args.vec_steps, args.repeats))
    batched = {}
    for with_state in (False, True):
        for n_envs in (1, 8, 16):
            steps = args.batched_steps // n_envs  # the same team-steps per repeat for every size
            extra = ", with state" if with_state else ""
            label = f"`EscortVecEnv` (compiled, batched C calls), 6 UAVs{extra}"
            batched[n_envs, with_state] = record(
                label, n_envs, time_escort_vec(n_envs, steps, args.repeats, with_state=with_state)
            )
    # The bare env once more, after the VecEnv rows: how much the machine drifted during the run.
    record("ParallelEnv, compiled step, 6 UAVs (again, last)", 1, time_parallel(6, args.steps, args.repeats, fast=True))
    speed_rows = [
        f"| {label} | {copies} | {med:,.0f} | {lo:,.0f} | {hi:,.0f} | {med / six:.2f} |"
        for label, copies, (med, lo, hi) in timings
    ]
    load_after = os.getloadavg()[0] if hasattr(os, "getloadavg") else float("nan")
    print(f"numpy small-op cost {op_us:.2f} us; 1-min load average {load_before:.1f} before, {load_after:.1f} after")

    scripted = ""
    if args.seeds:
        seeds = list(range(args.first_seed, args.first_seed + args.seeds))
        started = time.perf_counter()
        metrics = scripted_metrics(seeds)
        wall = time.perf_counter() - started
        rng = np.random.default_rng(0)
        rows = []
        for key, values in metrics.items():
            lo_ci, hi_ci = bootstrap_ci(values, rng)
            rows.append(f"| {key} | {np.mean(values):.3f} | {sample_std(values):.3f} | [{lo_ci:.3f}, {hi_ci:.3f}] |")
        table = "\n".join(["| metric | mean | std | 95% CI of the mean |", "|---|---|---|---|", *rows])
        print(table)
        scripted = f"""
## Scripted policy (`envs.escort.ScriptedPolicy`)

{args.seeds} evaluation seeds {seeds[0]}-{seeds[-1]} (the policy was tuned on seeds 1000-1029 only), default
scenario (`level="full"`, `variant="paper"`, 6 UAVs, 1000-step episodes); {wall:.0f} s wall time.
Metrics as defined in the env's module docstring; `success` is the share of episodes in which
the bomber released. The paper's Table 1 (MA2DBT: 5.8/7 located, scout efficiency 5.6%,
jamming efficiency 13%, access 2.8 s) and thesis Table 6-2 (success 34.8%) are on the paper's
own scenario, a different scale.

{table}
"""
    ratio = batched[16, False] / six
    ratio_state = batched[16, True] / six
    vec_verdict = (
        f"{'The goal is met' if ratio >= 2 else '**The goal is not met here**'}: 16 copies of `EscortVecEnv` give "
        f"{batched[16, False]:,.0f} team-steps/s, {ratio:.2f}x one bare 6-UAV ParallelEnv ({six:,.0f}), "
        f'{ratio_state:.2f}x with `info["state"]`, against {dummy / six:.2f}x for the DummyVecEnv of team views.'
    )
    if six >= 5000:
        verdict = f"The goal is met: {six:,.0f} team-steps/s for one 6-UAV env with the compiled step."
    else:
        verdict = (
            f"**The goal is not met here: {six:,.0f} team-steps/s for one 6-UAV env with the compiled step** "
            f"({six / 5000:.0%} of 5,000), measured under the load above."
        )
    command = "python -m sb3_ma2dbt.benchmarks.escort_env " + " ".join(argv if argv is not None else sys.argv[1:])
    page = f"""# EscortEnv: speed and the scripted reference

Command: `{command.strip()}`

## Speed (random actions, one core)

Team-steps per second of `step` (one team-step = one joint action of all UAVs), median of
{args.repeats} repeats of {args.steps} steps (one env), {args.vec_steps} vec steps (16 envs in DummyVecEnv) or
{args.batched_steps:,} team-steps (`EscortVecEnv`, `n_envs` per vec step), after a warm-up; the last column divides by
the first row of the bare compiled 6-UAV env. Goals: >= 5,000 team-steps/s for one 6-UAV env (issue 4); 16 copies of
`EscortVecEnv` >= 2x one bare 6-UAV env (issue 13).

| env | copies | team-steps/s (median) | min | max | / bare 6-UAV env |
|---|---|---|---|---|---|
{chr(10).join(speed_rows)}

Yardsticks of the moment: one tiny numpy operation (`a * 2.0`, 7 x 8) cost {op_us:.2f} us; the 1-minute
load average was {load_before:.1f} before and {load_after:.1f} after the timings (on {os.cpu_count()} cores shared with
other jobs). A numpy step is about two hundred such vectorised operations (over agents x radars x
jammers, no Python loop over pairs), so its rate scales with that cost; the compiled step
(`envs/escort/fast_step.py`: the action checks and random draws in Python, the rest in two C calls,
the same trajectories) is bound by Python's per-step overhead instead.
{verdict}

`EscortVecEnv` (`envs/escort/vec_env.py`) steps all its copies with two C calls per vec step (phase 0 of every
copy, then the rest of every copy's step); Python keeps what must follow each copy's own random stream (one
uniform draw per copy, the bearing noises of the copies that captured something, the rare threat-ranking update)
and builds the batch outputs from arrays the C code writes in place; the state comes from C too.
{vec_verdict}
{scripted}
## Machine

```
{lscpu()}
```

{markdown()}
"""
    out = write_page(args.out, page)
    print(f"wrote {out}")
    return page


if __name__ == "__main__":
    main()
