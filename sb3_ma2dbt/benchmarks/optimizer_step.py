"""``python -m sb3_ma2dbt.benchmarks.optimizer_step``: Adam's per-tensor loop against its ``foreach`` and ``fused`` forms.

The policies build their optimizers with ``foreach=True`` (``sb3_ma2dbt/common/optim.py``; torch picks the loop on
the CPU). This benchmark measures what that buys, on MA2DBT's escort policy (defaults, 6 UAVs), in one process:

* the optimizer step alone: median milliseconds of ``--steps`` Adam steps on fixed random gradients, for the
  loop, ``foreach`` and ``fused`` forms, the forms taking turns over ``--repeats`` repeats;
* the whole update: ``train()`` on one 256-step rollout (10 epochs of one 256-team-step minibatch), milliseconds
  per minibatch, for two models that differ only in ``foreach`` (same seed, same rollout), taking turns.

The table is printed and written to ``--out`` (``docs/results/optimizer_step.md``) with the command, the machine and
its load.
"""

from __future__ import annotations

import argparse
import os
import statistics
import sys
import time
from typing import Any

import torch as th

from sb3_ma2dbt.common.save_util import write_page
from sb3_ma2dbt.info import markdown

FORMS: dict[str, dict[str, bool]] = {"loop": {"foreach": False}, "foreach": {"foreach": True}, "fused": {"fused": True}}


def _model(optimizer_kwargs: dict[str, Any], n_steps: int, n_agents: int) -> Any:
    """An MA2DBT model on one escort env, with one rollout of ``n_steps`` collected."""
    import gymnasium as gym

    import envs  # noqa: F401  (registers the env ids)
    from sb3_ma2dbt.ma2dbt import MA2DBT

    env = gym.make("EscortEnv-v0", n_agents=n_agents)
    kwargs = {"eps": 1e-5, **optimizer_kwargs}
    settings = {"n_steps": n_steps, "batch_size": n_steps, "n_epochs": 10, "seed": 0, "device": "cpu"}
    model = MA2DBT("MlpPolicy", env, policy_kwargs={"optimizer_kwargs": kwargs}, **settings)
    model.learn(n_steps)
    return model


def time_steps(params: list[th.nn.Parameter], steps: int, repeats: int) -> dict[str, float]:
    """Median milliseconds per Adam step of each form over ``repeats`` turns of ``steps`` steps.

    :param params: the parameters (their ``.grad`` is set to fixed random values here)
    :param steps: timed steps per repeat
    :param repeats: turns per form
    :return: form → median ms per step (forms this torch cannot run left out)
    """
    generator = th.Generator().manual_seed(0)
    for p in params:
        p.grad = th.randn(p.shape, generator=generator)
    snapshot = [p.detach().clone() for p in params]
    optimizers = {}
    for name, kw in FORMS.items():
        try:  # torch < 2.4 has no fused Adam on the CPU: that form is left out
            optimizer = th.optim.Adam(params, lr=1e-4, eps=1e-5, **kw)
            optimizer.step()  # allocate the state
        except RuntimeError:
            continue
        optimizers[name] = optimizer
    times: dict[str, list[float]] = {name: [] for name in optimizers}
    for _ in range(repeats):
        for name, optimizer in optimizers.items():
            start = time.perf_counter()
            for _ in range(steps):
                optimizer.step()
            times[name].append((time.perf_counter() - start) / steps * 1e3)
    with th.no_grad():  # leave the parameters as they were
        for p, q in zip(params, snapshot, strict=True):
            p.copy_(q)
    return {name: statistics.median(v) for name, v in times.items()}


def time_updates(repeats: int, n_steps: int = 256, n_agents: int = 6) -> dict[str, float]:
    """Median milliseconds per minibatch of ``train()`` for the loop and ``foreach`` forms, taking turns.

    :param repeats: ``train()`` calls per form
    :param n_steps: team-steps of the rollout (one minibatch of them, 10 epochs)
    :param n_agents: UAVs per team
    :return: form → median ms per minibatch
    """
    models = {name: _model(FORMS[name], n_steps, n_agents) for name in ("loop", "foreach")}
    for model in models.values():
        model.train()  # warm-up
    times: dict[str, list[float]] = {name: [] for name in models}
    for _ in range(repeats):
        for name, model in models.items():
            start = time.perf_counter()
            model.train()
            times[name].append((time.perf_counter() - start) / 10 * 1e3)
    return {name: statistics.median(v) for name, v in times.items()}


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0], formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--threads", type=int, nargs="+", default=[1, 2])
    parser.add_argument("--steps", type=int, default=50, help="optimizer steps per timed repeat")
    parser.add_argument("--repeats", type=int, default=7, help="turns per form (steps) and train() calls per form")
    parser.add_argument("--out", default="docs/results/optimizer_step.md")
    args = parser.parse_args(argv)
    command = "python -m sb3_ma2dbt.benchmarks.optimizer_step " + " ".join(argv if argv is not None else sys.argv[1:])
    load = os.getloadavg()
    params = list(_model({}, 256, 6).policy.parameters())
    lines = [
        "| threads | Adam step, loop ms | foreach ms | fused ms | train() per minibatch, loop ms | foreach ms "
        "| foreach vs loop |",
        "|---:|---:|---:|---:|---:|---:|---:|",
    ]
    for threads in args.threads:
        th.set_num_threads(threads)
        step = time_steps(params, args.steps, args.repeats)
        update = time_updates(args.repeats)
        lines.append(
            f"| {threads} | {step['loop']:.2f} | {step['foreach']:.2f} | {step.get('fused', float('nan')):.2f} | "
            f"{update['loop']:.1f} | "
            f"{update['foreach']:.1f} | {update['loop'] / update['foreach']:.2f}x |"
        )
    table = "\n".join(lines)
    print(table)
    page = f"""# Adam's loop, foreach and fused forms on MA2DBT's escort policy

Produced by `{command}`.

Load average before the run: {load[0]:.2f}, {load[1]:.2f}, {load[2]:.2f} on {os.cpu_count()} CPUs.

MA2DBT's escort policy at its defaults ({len(params)} parameter tensors, {sum(p.numel() for p in params):,} parameters).
*Adam step*: median milliseconds per step over {args.repeats} turns of {args.steps} steps on fixed random gradients,
the three forms taking turns. *train()*: median milliseconds per minibatch over {args.repeats} calls, each one
rollout of 256 team-steps, 10 epochs of one 256-team-step minibatch, two models that differ only in `foreach`,
taking turns. The loop and `foreach` forms give bitwise the same parameters (`tests/test_optim.py`); `fused`
rounds differently. "foreach vs loop": the loop's time over `foreach`'s (above 1: `foreach` faster).

{table}

## Machine

{markdown()}
"""
    print(f"wrote {write_page(args.out, page)}")


if __name__ == "__main__":
    main()
