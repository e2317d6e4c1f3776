"""``python -m sb3_ma2dbt.benchmarks.train_speed``: training throughput (team-steps per second) on EscortEnv-v0.

What a user waits for, ``model.learn``, split into the rollout (``collect_rollouts``: decisions and env steps)
and the update (``train``: the PPO epochs, or MADDPG's gradient steps). Every algorithm runs on the same
envs with the same ``n_envs`` / ``n_steps`` / ``batch_size`` / ``n_epochs`` (where it has them), each run in
its own subprocess (peak resident memory = that process's ``ru_maxrss``: the interpreter, torch and the run).

Rows of the main table: ``MA2DBT`` (DeLighT blocks, split actions: the defaults), ``MA2DBT, block=vanilla``,
``MAT`` (the preset: vanilla post-LN blocks, one token per agent over the product of its sub-actions),
``MAPPO``, ``IPPO`` (SB3's PPO over SuperSuit, ``n_copies = n_envs``, batch ``batch_size · n_agents``
agent-steps so that a minibatch holds the same team-steps), ``MADDPG`` (``batch_size`` transitions per
gradient step, its default update every 100 steps, learning from the first step timed) and SB3's ``PPO``
on the team view (``MlpPolicy`` over the flat observation, one ``MultiDiscrete`` action). A second table
shows how MA2DBT and PPO grow with the agents and the envs at 1 and 2 threads.

Each run trains ``--timesteps`` team-steps and drops its first iteration (one rollout and one update: C
compilation, allocation); team-steps/s = team-steps of the kept iterations / their rollout + update time.
``--before DIR`` also times the update per minibatch of MA2DBT (DeLighT and vanilla) and MAT with the package
found in ``DIR`` (a copy of an older version of the code, e.g. ``git archive <commit> sb3_ma2dbt envs | tar -x -C
DIR``), side by side with this version (``--before-rows`` picks the policies, ``--before-label`` names the copy).
Goals (issue 13): MA2DBT / PPO ≥ 0.5 at identical settings; MA2DBT's defaults ≥ 500 team-steps/s.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import pathlib
import resource
import shlex
import statistics
import subprocess
import sys
import time
from collections.abc import Callable
from typing import Any

ENV_ID = "EscortEnv-v0"
#: The paper's escort budget (team-steps per run, thesis 6.3): the main table says how long it takes at each rate.
PAPER_BUDGET = 5_000_000
ALGOS = ("MA2DBT", "MA2DBT-vanilla", "MAT", "MAPPO", "IPPO", "MADDPG", "PPO")
LABELS = {
    "MA2DBT": "MA2DBT (DeLighT, split)",
    "MA2DBT-vanilla": "MA2DBT, block=vanilla",
    "MAT": "MAT (preset)",
    "MAPPO": "MAPPO",
    "IPPO": "IPPO",
    "MADDPG": "MADDPG",
    "PPO": "SB3 PPO (team view)",
}
BEFORE_ROWS = {"delight": "MA2DBT, DeLighT", "vanilla": "MA2DBT, vanilla", "mat": "MAT (preset)"}


def build(
    algo: str,
    n_agents: int,
    n_envs: int,
    n_steps: int,
    batch_size: int,
    n_epochs: int,
    seed: int = 0,
    device: str = "cpu",
    rollout_device: str | None = None,
) -> Any:
    """A fresh model of one algorithm on ``n_envs`` escort team views.

    :param algo: one of :data:`ALGOS`
    :param n_agents: UAVs per team (the escort env's ``n_agents``)
    :param n_envs: env copies
    :param n_steps: steps per env in one rollout
    :param batch_size: team-steps per minibatch (MADDPG: transitions per gradient step)
    :param n_epochs: passes over each rollout
    :param seed: the seed
    :param device: the torch device every algorithm trains on
    :param rollout_device: MA2DBT's and MAT's ``rollout_device`` (None: they decide on ``device``)
    :return: the model
    """
    import gymnasium as gym
    from stable_baselines3 import PPO
    from stable_baselines3.common.vec_env import DummyVecEnv

    import envs  # noqa: F401  (registers the env ids)
    from sb3_ma2dbt.ippo import IPPO
    from sb3_ma2dbt.ma2dbt import MA2DBT, MAT
    from sb3_ma2dbt.maddpg import MADDPG
    from sb3_ma2dbt.mappo import MAPPO

    common = {"seed": seed, "device": device}
    ppo = {"n_steps": n_steps, "batch_size": batch_size, "n_epochs": n_epochs, **common}
    transformer = {**ppo, "rollout_device": rollout_device}
    if algo == "IPPO":
        return IPPO(ENV_ID, n_copies=n_envs, env_kwargs={"n_agents": n_agents}, **{**ppo, "batch_size": batch_size * n_agents})
    venv = DummyVecEnv([lambda: gym.make(ENV_ID, n_agents=n_agents) for _ in range(n_envs)])
    if algo == "MA2DBT":
        return MA2DBT("MlpPolicy", venv, **transformer)
    if algo == "MA2DBT-vanilla":
        return MA2DBT("MlpPolicy", venv, policy_kwargs={"block": "vanilla"}, **transformer)
    if algo == "MAT":
        return MAT("MlpPolicy", venv, **transformer)
    if algo == "MAPPO":
        return MAPPO("MlpPolicy", venv, **ppo)
    if algo == "PPO":
        return PPO("MlpPolicy", venv, **ppo)
    if algo == "MADDPG":
        return MADDPG("MlpPolicy", venv, batch_size=batch_size, learning_starts=0, **common)
    raise ValueError(f"Unknown algorithm {algo!r}; choose from {ALGOS}.")


def _timed(record: list[float], method: Callable[..., Any], sync: Callable[[], None] | None = None) -> Callable[..., Any]:
    """``method`` that appends the seconds of each call to ``record`` (``sync``: wait for queued GPU work first)."""

    def wrapper(*args: Any, **kwargs: Any) -> Any:
        if sync is not None:
            sync()
        start = time.perf_counter()
        try:
            return method(*args, **kwargs)
        finally:
            if sync is not None:
                sync()
            record.append(time.perf_counter() - start)

    return wrapper


def run_cell(
    algo: str,
    n_agents: int,
    n_envs: int,
    n_steps: int,
    batch_size: int,
    n_epochs: int,
    timesteps: int,
    threads: int,
    device: str = "cpu",
    rollout_device: str | None = None,
) -> dict[str, float]:
    """Train one model and time it (in this process).

    :param algo: one of :data:`ALGOS`
    :param n_agents: UAVs per team
    :param n_envs: env copies
    :param n_steps: steps per env in one rollout
    :param batch_size: team-steps per minibatch
    :param n_epochs: passes over each rollout
    :param timesteps: team-steps to train (at least two rollouts: the first is dropped)
    :param threads: ``torch.set_num_threads``
    :param device: the training device (``"cuda"``: the times wait for the GPU's queued work)
    :param rollout_device: MA2DBT's and MAT's ``rollout_device``
    :return: team-steps/s, rollout and update seconds per 1000 kept team-steps, update ms per minibatch, peak MB
        (and, on CUDA, the peak GPU memory allocated)
    """
    import torch as th

    th.set_num_threads(threads)
    model = build(algo, n_agents, n_envs, n_steps, batch_size, n_epochs, device=device, rollout_device=rollout_device)
    rollouts: list[float] = []
    updates: list[float] = []
    cuda = th.device(device).type == "cuda"
    sync = th.cuda.synchronize if cuda else None
    model.collect_rollouts = _timed(rollouts, model.collect_rollouts, sync)
    model.train = _timed(updates, model.train, sync)
    per_team_step = n_agents if algo == "IPPO" else 1  # IPPO counts agent-steps
    # team-steps of one collect_rollouts call (MADDPG: its train_freq of 100 vec-env steps)
    rollout_size = (100 if algo == "MADDPG" else n_steps) * n_envs
    iterations = max(2, math.ceil(timesteps / rollout_size))
    model.learn(iterations * rollout_size * per_team_step)
    kept_rollouts, kept_updates = rollouts[1:], updates[1:]
    steps = rollout_size * len(kept_rollouts)
    rollout_s, update_s = sum(kept_rollouts), sum(kept_updates)
    minibatches = n_epochs * math.ceil(rollout_size / batch_size) if algo != "MADDPG" else 1
    result = {
        "steps_per_s": steps / (rollout_s + update_s),
        "rollout_s": rollout_s,
        "update_s": update_s,
        "steps": steps,
        "update_ms_per_minibatch": 1e3 * statistics.median(kept_updates) / minibatches if kept_updates else float("nan"),
        "peak_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024,
    }
    if cuda:
        result["peak_gpu_mb"] = th.cuda.max_memory_allocated() / 2**20
    return result


def time_update(
    block: str | None, threads: int, repeats: int, n_agents: int = 6, algo: str = "MA2DBT", rollout: int = 256
) -> dict[str, float]:
    """``train()`` per minibatch (10 epochs over one rollout, minibatches of ``min(256, rollout)`` team-steps), in
    this process, for MA2DBT with a block or the MAT preset (its product view: one token per agent).

    :param block: ``"delight"`` or ``"vanilla"`` for MA2DBT; ``None`` for MAT (the preset's own blocks)
    :param threads: ``torch.set_num_threads``
    :param repeats: timed ``train()`` calls (after one warm-up call)
    :param n_agents: UAVs per team
    :param algo: ``"MA2DBT"`` or ``"MAT"``
    :param rollout: team-steps per rollout (one env)
    :return: median, min and max milliseconds per minibatch
    """
    import gymnasium as gym
    import torch as th

    import envs  # noqa: F401
    from sb3_ma2dbt.ma2dbt import MA2DBT, MAT

    if algo not in ("MA2DBT", "MAT") or (algo == "MAT") != (block is None):
        raise ValueError(f"time_update: MA2DBT with a block or MAT without one, got {algo!r} with block {block!r}")
    th.set_num_threads(threads)
    env = gym.make(ENV_ID, n_agents=n_agents)
    batch = min(256, rollout)
    settings = {"n_steps": rollout, "batch_size": batch, "n_epochs": 10, "seed": 0, "device": "cpu"}
    if algo == "MAT":
        model = MAT("MlpPolicy", env, **settings)
    else:
        model = MA2DBT("MlpPolicy", env, policy_kwargs={"block": block}, **settings)
    model.learn(rollout)
    minibatches = 10 * math.ceil(rollout / batch)  # the last minibatch of a rollout may be shorter
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        model.train()
        times.append((time.perf_counter() - start) / minibatches * 1e3)
    return {"median": statistics.median(times), "min": min(times), "max": max(times)}


def in_subprocess(task: dict[str, Any], pythonpath: str | None = None, in_process: bool = False) -> dict[str, float]:
    """Run one ``task`` (a :func:`run_cell` or :func:`time_update` call) in a fresh interpreter.

    :param task: ``{"fn": "cell" | "update", "kwargs": {...}}``
    :param pythonpath: a folder put first on ``PYTHONPATH`` (an older copy of the package)
    :param in_process: run it here instead (fast, for tests; the peak memory is then this process's so far)
    :return: the task's result
    """
    if in_process and pythonpath is None:
        return _TASKS[task["fn"]](**task["kwargs"])
    env = dict(os.environ)
    if pythonpath is not None:
        env["PYTHONPATH"] = os.pathsep.join([pythonpath, env.get("PYTHONPATH", "")]).rstrip(os.pathsep)
    # Run as a script: ``python -m`` would put the working directory (this checkout) before PYTHONPATH.
    out = subprocess.run(
        [sys.executable, str(pathlib.Path(__file__).resolve()), "--worker", json.dumps(task)],
        check=True,
        capture_output=True,
        text=True,
        env=env,
    )
    return json.loads(out.stdout.strip().splitlines()[-1])


_TASKS: dict[str, Callable[..., dict[str, float]]] = {"cell": run_cell, "update": time_update}


def _worker(spec: str) -> None:
    task = json.loads(spec)
    print(json.dumps(_TASKS[task["fn"]](**task["kwargs"])))


def _load() -> str:
    """The machine's load averages (timings on a busy machine are inflated)."""
    if not hasattr(os, "getloadavg"):
        return "n/a"
    return ", ".join(f"{x:.2f}" for x in os.getloadavg()) + f" on {os.cpu_count()} CPUs"


def _placement(device: str, rollout_device: str | None) -> str:
    """Where the runs trained and decided, in words (the GPU's name on CUDA).

    :param device: ``--device``
    :param rollout_device: ``--rollout-device``
    :return: e.g. ``"device cpu"`` or ``"device cuda (NVIDIA H100 80GB HBM3), MA2DBT and MAT deciding on cpu"``
    """
    import torch as th

    text = f"device {device}"
    if th.device(device).type == "cuda":
        text += f" ({th.cuda.get_device_name(th.device(device))}, torch {th.__version__}, CUDA {th.version.cuda})"
    if rollout_device is not None:
        text += f", MA2DBT and MAT deciding on {rollout_device} (`rollout_device`)"
    return text


def main_table(results: dict[str, dict[str, float]]) -> str:
    """The markdown table of the main run (one row per algorithm; a peak GPU memory column where a run had one)."""
    gpu = any("peak_gpu_mb" in r for r in results.values())
    lines = [
        "| algorithm | team-steps/s | rollout s / 1k steps | update s / 1k steps | update share | update ms / minibatch "
        f"| hours for {PAPER_BUDGET / 1e6:.0f}M team-steps | peak MB |" + (" peak GPU MB |" if gpu else ""),
        "|---|---|---|---|---|---|---|---|" + ("---|" if gpu else ""),
    ]
    for algo, r in results.items():
        k = 1000 / r["steps"]
        share = r["update_s"] / (r["rollout_s"] + r["update_s"])
        lines.append(
            f"| {LABELS[algo]} | {r['steps_per_s']:.0f} | {r['rollout_s'] * k:.2f} | {r['update_s'] * k:.2f} | {share:.0%} "
            f"| {r['update_ms_per_minibatch']:.1f} | {PAPER_BUDGET / r['steps_per_s'] / 3600:.1f} | {r['peak_mb']:.0f} |"
            + (f" {r['peak_gpu_mb']:.0f} |" if gpu else "")
        )
    return "\n".join(lines)


def scale_table(rows: list[tuple[int, int, int, dict[str, float], dict[str, float] | None]]) -> str:
    """The markdown table over agents, envs and threads (MA2DBT and PPO side by side)."""
    lines = [
        "| agents | envs | threads | MA2DBT team-steps/s | MA2DBT update share | MA2DBT update ms / minibatch "
        "| MA2DBT peak MB | PPO team-steps/s | MA2DBT / PPO |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for n_agents, n_envs, threads, m, p in rows:
        share = m["update_s"] / (m["rollout_s"] + m["update_s"])
        ppo = f"{p['steps_per_s']:.0f} | {m['steps_per_s'] / p['steps_per_s']:.2f}" if p else "– | –"
        lines.append(
            f"| {n_agents} | {n_envs} | {threads} | {m['steps_per_s']:.0f} | {share:.0%} | {m['update_ms_per_minibatch']:.1f} "
            f"| {m['peak_mb']:.0f} | {ppo} |"
        )
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> None:
    """Run the benchmark, print the tables and write ``docs/results/train_speed.md``.

    :param argv: command-line arguments
    """
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--timesteps", type=int, default=1024, help="team-steps per run of the main table")
    parser.add_argument("--n-envs", type=int, default=8, help="envs of the main table")
    parser.add_argument("--n-steps", type=int, default=32, help="steps per env per rollout, main table")
    parser.add_argument("--batch-size", type=int, default=256)
    parser.add_argument("--n-epochs", type=int, default=10)
    parser.add_argument("--threads", type=int, nargs="+", default=[1, 2], help="thread counts of the scale table")
    parser.add_argument("--main-threads", type=int, default=1, help="threads of the main table")
    parser.add_argument("--device", default="cpu", help="the torch device every algorithm trains on (e.g. cuda)")
    parser.add_argument(
        "--rollout-device", default=None, help="MA2DBT's and MAT's rollout_device (default: decide on --device)"
    )
    parser.add_argument("--algos", nargs="+", default=list(ALGOS), choices=ALGOS)
    parser.add_argument("--agents", type=int, nargs="+", default=[2, 6, 12], help="n_agents of the scale table")
    parser.add_argument("--envs", type=int, nargs="+", default=[1, 8, 16], help="n_envs of the scale table")
    parser.add_argument("--scale-rollout", type=int, default=512, help="team-steps per rollout in the scale table")
    parser.add_argument("--scale-timesteps", type=int, default=1024, help="team-steps per run of the scale table")
    parser.add_argument("--no-scale", action="store_true", help="skip the scale table")
    parser.add_argument("--before", default=None, help="a folder holding an older sb3_ma2dbt (and envs) to time side by side")
    parser.add_argument("--update-repeats", type=int, default=5)
    parser.add_argument(
        "--before-rows", nargs="+", default=list(BEFORE_ROWS), choices=BEFORE_ROWS, help="policies timed before/after"
    )
    parser.add_argument("--before-label", default="an older copy", help="what the --before package is, for the page")
    parser.add_argument("--update-rollout", type=int, default=256, help="team-steps per rollout of the before/after timing")
    parser.add_argument(
        "--in-process", action="store_true", help="run every cell in this process (tests; no memory isolation)"
    )
    parser.add_argument("--out", default="docs/results/train_speed.md")
    parser.add_argument("--worker", default=None, help=argparse.SUPPRESS)
    args = parser.parse_args(argv)
    if args.worker is not None:
        _worker(args.worker)
        return
    from sb3_ma2dbt.common.devices import check_device

    try:
        check_device(args.device)
        if args.rollout_device is not None:
            check_device(args.rollout_device)
    except ValueError as error:
        parser.error(str(error))
    if args.update_rollout < 1:
        parser.error(f"--update-rollout must be at least 1 team-step, got {args.update_rollout}")
    load_start, started = _load(), time.perf_counter()
    settings = {"n_steps": args.n_steps, "batch_size": args.batch_size, "n_epochs": args.n_epochs}
    placement = {"device": args.device, "rollout_device": args.rollout_device}

    results = {}
    for algo in args.algos:
        kwargs = {"algo": algo, "n_agents": 6, "n_envs": args.n_envs, "timesteps": args.timesteps, **settings, **placement}
        results[algo] = in_subprocess(
            {"fn": "cell", "kwargs": {**kwargs, "threads": args.main_threads}}, in_process=args.in_process
        )
        print(f"{algo}: {results[algo]['steps_per_s']:.0f} team-steps/s", flush=True)
    table = main_table(results)
    print(table)
    verdict = ""
    if "MA2DBT" in results and "PPO" in results:
        ratio = results["MA2DBT"]["steps_per_s"] / results["PPO"]["steps_per_s"]
        rate = results["MA2DBT"]["steps_per_s"]
        defaults = (args.n_envs, args.n_steps, args.batch_size, args.n_epochs) == (1, 256, 256, 10)
        verdict = (
            f"MA2DBT / PPO = {ratio:.2f} in team-steps/s (goal ≥ 0.5: {'met' if ratio >= 0.5 else 'missed'}); "
            f"MA2DBT {rate:.0f} team-steps/s (goal ≥ 500 with the defaults n_envs=1, n_steps=256, batch 256, "
            f"10 epochs: {'met' if rate >= 500 else 'missed'}"
            f"{'' if defaults else '; these are not those settings'})."
        )
        print(verdict)

    scale_rows = []
    if not args.no_scale:
        # a cross, not the full grid: the agents vary at the middle envs value, the envs at the middle agents value
        mid_agents, mid_envs = args.agents[len(args.agents) // 2], args.envs[len(args.envs) // 2]
        cells = sorted({(a, mid_envs) for a in args.agents} | {(mid_agents, e) for e in args.envs})
        for n_agents, n_envs in cells:
            n_steps = max(1, args.scale_rollout // n_envs)
            for threads in args.threads:
                kwargs = {
                    "n_agents": n_agents,
                    "n_envs": n_envs,
                    "n_steps": n_steps,
                    "batch_size": args.batch_size,
                    "n_epochs": args.n_epochs,
                    "timesteps": args.scale_timesteps,
                    "threads": threads,
                    **placement,
                }
                m = in_subprocess({"fn": "cell", "kwargs": {"algo": "MA2DBT", **kwargs}}, in_process=args.in_process)
                p = None
                if "PPO" in args.algos:
                    p = in_subprocess({"fn": "cell", "kwargs": {"algo": "PPO", **kwargs}}, in_process=args.in_process)
                scale_rows.append((n_agents, n_envs, threads, m, p))
                print(f"agents {n_agents} envs {n_envs} threads {threads}: MA2DBT {m['steps_per_s']:.0f}", flush=True)
    scale = scale_table(scale_rows) if scale_rows else ""
    if scale:
        print(scale)

    before = ""
    if args.before is not None:
        lines = ["| policy | threads | before ms / minibatch | after ms / minibatch | speed-up |", "|---|---|---|---|---|"]
        for row in args.before_rows:
            algo, block = ("MAT", None) if row == "mat" else ("MA2DBT", row)
            for threads in args.threads:
                kwargs = {"block": block, "algo": algo, "threads": threads, "repeats": args.update_repeats}
                kwargs["rollout"] = args.update_rollout
                old = in_subprocess({"fn": "update", "kwargs": kwargs}, pythonpath=str(pathlib.Path(args.before).resolve()))
                new = in_subprocess({"fn": "update", "kwargs": kwargs}, in_process=args.in_process)
                lines.append(
                    f"| {BEFORE_ROWS[row]} | {threads} | {old['median']:.1f} ({old['min']:.1f}–{old['max']:.1f}) "
                    f"| {new['median']:.1f} ({new['min']:.1f}–{new['max']:.1f}) | {old['median'] / new['median']:.2f}× |"
                )
        before = "\n".join(lines)
        print(before)

    from sb3_ma2dbt.common.save_util import write_page
    from sb3_ma2dbt.info import markdown

    command = "python -m sb3_ma2dbt.benchmarks.train_speed " + shlex.join(sys.argv[1:] if argv is None else argv)
    page = f"""# Training throughput on {ENV_ID}

Command: `{command.strip()}` ({time.perf_counter() - started:.0f} s).

Team-steps per second of `model.learn` (rollout + update) for every algorithm on the escort env with the same
settings: {args.n_envs} env(s), n_steps {args.n_steps}, batch {args.batch_size} team-steps, {args.n_epochs} epochs
(MA2DBT's defaults when these are 1, 256, 256, 10), 6 UAVs (36 tokens per decision), {args.main_threads} thread(s),
{_placement(args.device, args.rollout_device)}.
Each run: {args.timesteps} team-steps in its own process, its first iteration (a rollout and an update: C compilation,
allocation) dropped; the columns are per 1000 kept team-steps. These are short budgets (seconds per run):
one timing each, not a median; the machine is shared, so read ratios within a table, not absolute numbers across
pages. IPPO trains with `n_copies = n_envs` and a minibatch of `batch · n_agents` agent-steps (the same
team-steps); MADDPG with `batch_size` {args.batch_size}, its default update every 100 steps (one gradient step),
learning from the first step (its "update ms / minibatch" is per gradient step); MAT is the preset with
`n_steps`, `batch_size`, `n_epochs` set as above. Peak MB: the run's process `ru_maxrss` (interpreter and
torch included).
Load average (1, 5, 15 min) at the start: {load_start}; at the end: {_load()}.

{table}

{verdict}
"""
    if scale:
        page += f"""
## How it grows with the agents, the envs and the threads

MA2DBT (defaults otherwise) and SB3 PPO side by side, rollouts of {args.scale_rollout} team-steps
(n_steps = {args.scale_rollout} / envs), batch {args.batch_size}, {args.n_epochs} epochs, {args.scale_timesteps}
team-steps per run, first iteration dropped. The agents vary at {args.envs[len(args.envs) // 2]} envs, the envs at
{args.agents[len(args.agents) // 2]} agents.

{scale}
"""
    if before:
        page += f"""
## The update per minibatch, before and after

`train()` on one {args.update_rollout}-step rollout of 6 UAVs, 10 epochs of minibatches of
{min(256, args.update_rollout)} team-steps (MA2DBT: 36 tokens per team-step, MAT: 6, one per UAV over its
composite actions): median of {args.update_repeats} calls (min–max), milliseconds per minibatch; "before" runs
the package in `{args.before}` ({args.before_label}), "after" this one, one after the other in this run.

{before}
"""
    page += f"""
## Machine

{markdown()}
"""
    out = write_page(args.out, page)
    print(f"wrote {out}")


if __name__ == "__main__":
    main()
