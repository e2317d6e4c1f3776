"""``python -m sb3_ma2dbt.benchmarks.threads``: how much one competing busy process slows a short training run.

torch uses one intra-op thread per core by default. On a 2-core machine a second CPU-bound process then makes
torch's threads wait for each other at every op (a thread descheduled while its partner spins), and a short
MA2DBT training run slows down many times over beside one other busy process (``docs/performance.md``). This
benchmark times ``MA2DBT.learn`` on ``EscortEnv-v0`` (``--n-envs`` copies, ``n_steps * n_envs = --batch``
team-steps per rollout, batch ``--batch``, ``--epochs`` epochs; ``--timesteps`` team-steps after one untimed
rollout and update) in a fresh process per run, for each torch thread count (``--threads``, 0 = torch's default) alone and
beside one competitor started just before it:

* ``python``: one process spinning a pure-Python loop (one core busy);
* ``torch``: one process multiplying 512 x 512 matrices with torch's default threads (every core busy, the way
  a second training run or a notebook is).

The slowdown of a row is its median time over the same thread count's median alone. Goal (issue 11):
<= 2.5x beside one busy process for the defaults (``python -m sb3_ma2dbt``, ``sb3_ma2dbt.train``, ``evaluate``:
one thread); 2x is fair sharing of 2 cores. The table is printed and written to ``--out``
(``docs/results/threads.md``) with the command, the machine and its load before the run.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import time

COMPETITORS = {
    "none": None,
    "python": "while True:\n    pass\n",
    "torch": "import torch\na = torch.randn(512, 512)\nwhile True:\n    a = torch.tanh(a @ a)\n",
}


def child(threads: int, timesteps: int, n_envs: int, batch: int, epochs: int, seed: int) -> float:
    """Seconds of ``learn(timesteps)`` in this process (after a warm-up rollout and update).

    :param threads: torch intra-op threads (0 or less: torch's default)
    :param timesteps: timed team-steps
    :param n_envs: env copies (DummyVecEnv)
    :param batch: team-steps per rollout and per minibatch
    :param epochs: PPO epochs per rollout
    :param seed: the seed of the envs and the model
    :return: wall-clock seconds
    """
    import torch as th
    from stable_baselines3.common.env_util import make_vec_env

    from sb3_ma2dbt import MA2DBT

    if threads > 0:
        th.set_num_threads(threads)
    venv = make_vec_env("EscortEnv-v0", n_envs=n_envs, seed=seed)
    model = MA2DBT("MlpPolicy", venv, n_steps=batch // n_envs, batch_size=batch, n_epochs=epochs, seed=seed)
    model.learn(batch)  # warm-up: compiles the decision path, allocates
    start = time.perf_counter()
    model.learn(timesteps, reset_num_timesteps=False)
    return time.perf_counter() - start


def timed_run(args: argparse.Namespace, threads: int, competitor: str) -> float:
    """One training run in a fresh process, beside ``competitor`` (a key of :data:`COMPETITORS`).

    :return: the run's seconds of ``learn``
    """
    rival = None
    if COMPETITORS[competitor] is not None:
        rival = subprocess.Popen([sys.executable, "-c", COMPETITORS[competitor]])
        time.sleep(1.0)  # let it reach its loop
    try:
        command = [sys.executable, "-m", "sb3_ma2dbt.benchmarks.threads", "--child", "--threads", str(threads)]
        for flag in ("timesteps", "n_envs", "batch", "epochs", "seed"):
            command += [f"--{flag.replace('_', '-')}", str(getattr(args, flag))]
        out = subprocess.run(command, capture_output=True, text=True, check=True, timeout=3600)
        return float(json.loads(out.stdout.strip().splitlines()[-1])["seconds"])
    finally:
        if rival is not None:
            rival.kill()
            rival.wait()


def main(argv: list[str] | None = None) -> None:
    """Time every (threads, competitor) cell, print the table and write the page.

    :param argv: command-line arguments (None: ``sys.argv``)
    """
    parser = argparse.ArgumentParser(prog="python -m sb3_ma2dbt.benchmarks.threads", description=__doc__.split("\n\n")[0])
    parser.add_argument("--threads", type=int, nargs="+", default=[1, 2, 0], help="torch threads to compare (0: default)")
    parser.add_argument("--competitors", nargs="+", default=list(COMPETITORS), choices=list(COMPETITORS))
    parser.add_argument("--timesteps", type=int, default=1024, help="timed team-steps per run")
    parser.add_argument("--n-envs", type=int, default=4)
    parser.add_argument("--batch", type=int, default=256, help="team-steps per rollout and per minibatch")
    parser.add_argument("--epochs", type=int, default=4)
    parser.add_argument("--repeats", type=int, default=3, help="runs per cell (median, min, max)")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--out", default="docs/results/threads.md")
    parser.add_argument("--child", action="store_true", help=argparse.SUPPRESS)
    args = parser.parse_args(argv)
    if args.child:
        seconds = child(args.threads[0], args.timesteps, args.n_envs, args.batch, args.epochs, args.seed)
        print(json.dumps({"seconds": seconds}))
        return
    if "none" not in args.competitors:
        parser.error("--competitors must include none (the baseline of every slowdown)")
    load = os.getloadavg()[0]
    rows = []
    for threads in args.threads:
        medians = {}
        for competitor in args.competitors:
            times = [timed_run(args, threads, competitor) for _ in range(args.repeats)]
            medians[competitor] = statistics.median(times)
            rows.append((threads, competitor, medians[competitor], min(times), max(times), times))
            print(
                f"threads {threads or 'default'}, beside {competitor}: median {medians[competitor]:.1f} s "
                f"(min {min(times):.1f}, max {max(times):.1f}), slowdown {medians[competitor] / medians['none']:.2f}x",
                flush=True,
            )
    from sb3_ma2dbt.common.save_util import write_page

    page = render(args, rows, load, argv)
    print(page)
    write_page(args.out, page)


def render(args: argparse.Namespace, rows: list, load: float, argv: list[str] | None) -> str:
    """The results page (Markdown).

    :param args: the parsed arguments
    :param rows: ``(threads, competitor, median, min, max, times)`` per cell
    :param load: the 1-minute load average before the first run
    :param argv: the arguments as given (for the command line on the page)
    :return: the page
    """
    from sb3_ma2dbt.info import markdown

    alone = {threads: median for threads, competitor, median, *_ in rows if competitor == "none"}
    lines = [
        "# Training beside a busy process: torch threads",
        "",
        "Produced by:",
        "",
        "```bash",
        " ".join(["python -m sb3_ma2dbt.benchmarks.threads", *(argv if argv is not None else sys.argv[1:])]).strip(),
        "```",
        "",
        f"`MA2DBT.learn({args.timesteps})` on `EscortEnv-v0` after one untimed rollout and update; {args.n_envs} env "
        f"copies, {args.batch} team-steps per rollout and per minibatch, {args.epochs} epochs, seed {args.seed}; "
        f"each run in a fresh process; {args.repeats} runs per cell (median, min, max in seconds). Competitors: "
        "`python` spins a pure-Python loop (one core), `torch` multiplies 512 x 512 matrices with torch's default "
        "threads (every core). Slowdown = the cell's median over the same thread count alone. Goal (issue 11): "
        "<= 2.5x beside one busy process with the default of our commands (1 thread).",
        "",
        "| torch threads | beside | median s | min s | max s | team-steps/s | slowdown |",
        "|---|---|---|---|---|---|---|",
    ]
    for threads, competitor, median, low, high, _ in rows:
        lines.append(
            f"| {threads or 'default'} | {competitor} | {median:.1f} | {low:.1f} | {high:.1f} | "
            f"{args.timesteps / median:.0f} | {median / alone[threads]:.2f}x |"
        )
    if 1 in alone:
        worst = max(median / alone[1] for threads, _, median, *_ in rows if threads == 1)
        verdict = (
            f"Goal {'met' if worst <= 2.5 else 'missed'}: the worst slowdown with 1 thread is {worst:.2f}x (goal <= 2.5x)."
        )
    else:
        verdict = "No verdict: 1 thread (the default) was not measured."
    lines += [
        "",
        verdict,
        "",
        f"Load average before the run: {load:.2f} (the benchmark's own competitors aside, the machine was otherwise idle "
        "only if this is near 0).",
        "",
        "## Machine",
        "",
        markdown(),
        "",
    ]
    return "\n".join(lines)


if __name__ == "__main__":
    main()
