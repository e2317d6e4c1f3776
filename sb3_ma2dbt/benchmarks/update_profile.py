"""``python -m sb3_ma2dbt.benchmarks.update_profile``: where one minibatch of MA2DBT's PPO update spends its time.

Issue 13 asks, where the throughput goals are missed, where the time goes. ``train_speed`` splits a training run
into rollout and update (the update is ~90% of MA2DBT's time on the escort); this benchmark opens the update. On
MA2DBT's escort policy at its defaults (6 UAVs, 36 decision tokens per team-step, DeLighT blocks unless ``--block``
says otherwise) and one collected rollout of 256 team-steps, it measures one minibatch of 256 team-steps (9,216
decoder tokens), in one process:

* **the parts**: median milliseconds of the teacher-forced forward (``evaluate_actions``), of forward + backward,
  and of the gradient clipping + Adam step, over ``--repeats`` calls;
* **the operators**: ``torch.profiler``'s self CPU time of forward + backward over ``--passes`` passes, per
  operator, in milliseconds per pass. ``aten::cat`` and ``aten::copy_`` are split by the operator that called them
  (a ``cat`` under ``aten::stack`` is DExTra's feature shuffle, one under ``SplitBackward0`` the backward of a
  ``split`` / ``chunk``), and the matrix products (``mm``, ``addmm``, ``bmm``, ``baddbmm``, attention kernels) are
  summed against everything else;
* **bf16 autocast**: forward + backward under ``torch.autocast("cpu", dtype=torch.bfloat16)`` against float32,
  taking turns, with the largest change of a token's log-probability it causes (autocast changes the rounding,
  so it could only ever be an option, never the default);
* **torch.compile** (``--compile``): forward + backward through ``torch.compile(policy.evaluate_actions,
  dynamic=False)`` (inductor; its backward compiled too) against eager, taking turns, with the compile time and the
  largest change of a token's log-probability (issue 13 item 1: an option only where it measures faster).

The tables are printed and written to ``--out`` (``docs/results/update_profile.md``) with the command, the machine
(including whether its CPU has AMX / AVX-512 bf16 units, which bf16 matmuls need to be fast) and its load.
"""

from __future__ import annotations

import argparse
import os
import shlex
import statistics
import sys
import time
from collections import defaultdict
from collections.abc import Callable, Iterable
from dataclasses import dataclass
from typing import Any

import torch as th

from sb3_ma2dbt.common.save_util import write_page
from sb3_ma2dbt.info import markdown

#: Operators counted as matrix products (everything else is memory-bound elementwise, norm, copy or bookkeeping work).
MATMUL_OPS = frozenset(
    {
        "aten::mm",
        "aten::addmm",
        "aten::bmm",
        "aten::baddbmm",
        "aten::_scaled_dot_product_flash_attention_for_cpu",
        "aten::_scaled_dot_product_flash_attention_for_cpu_backward",
    }
)
#: Operators whose time is attributed to the operator that called them (a copy is only as necessary as its caller).
SPLIT_BY_CALLER = frozenset({"aten::cat", "aten::copy_"})


@dataclass
class OpRow:
    """One row of the operator table."""

    label: str  # operator name, "name in caller" for SPLIT_BY_CALLER
    ms_per_pass: float  # self CPU time per pass
    calls_per_pass: float
    share: float  # of the total self CPU time


def op_label(name: str, caller: str | None) -> str:
    """The table label of an operator event: its name, and for ``cat`` / ``copy_`` the operator that called it.

    :param name: the event's operator name (``aten::cat``)
    :param caller: the name of its parent event, or None at the top level
    :return: the label
    """
    if name in SPLIT_BY_CALLER and caller:
        return f"{name} in {caller}"
    return name


def aggregate(events: Iterable[tuple[str, str | None, float]], passes: int) -> list[OpRow]:
    """Self CPU time per label, per pass, largest first.

    :param events: ``(name, caller name or None, self CPU microseconds)`` of every profiled operator call
    :param passes: how many passes the events cover
    :return: the rows; their ``share`` sums to 1 (when any time was recorded)
    """
    if passes <= 0:
        raise ValueError(f"passes must be positive, got {passes}")
    time_us: dict[str, float] = defaultdict(float)
    calls: dict[str, int] = defaultdict(int)
    for name, caller, self_us in events:
        label = op_label(name, caller)
        time_us[label] += self_us
        calls[label] += 1
    total = sum(time_us.values())
    rows = [
        OpRow(label, us / passes / 1e3, calls[label] / passes, us / total if total > 0 else 0.0)
        for label, us in time_us.items()
    ]
    return sorted(rows, key=lambda r: -r.ms_per_pass)


def matmul_share(rows: Iterable[OpRow]) -> float:
    """Share of the self CPU time spent in matrix products (:data:`MATMUL_OPS`)."""
    return sum(r.share for r in rows if r.label in MATMUL_OPS)


def _model(block: str, n_steps: int) -> Any:
    """MA2DBT on one escort env at its defaults (but ``block``), with one rollout of ``n_steps`` collected."""
    import gymnasium as gym

    import envs  # noqa: F401  (registers the env ids)
    from sb3_ma2dbt.ma2dbt import MA2DBT

    env = gym.make("EscortEnv-v0")
    model = MA2DBT("MlpPolicy", env, n_steps=n_steps, batch_size=n_steps, seed=0, device="cpu", policy_kwargs={"block": block})
    model.learn(n_steps)
    return model


def _median_ms(fn: Callable[[], Any], repeats: int) -> float:
    fn()  # warm-up
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        fn()
        times.append((time.perf_counter() - start) * 1e3)
    return statistics.median(times)


def measure(model: Any, repeats: int, passes: int, compile_: bool = False) -> dict[str, Any]:
    """The parts, the operator table, the bf16 and (optionally) the torch.compile comparison of one minibatch.

    :param model: an MA2DBT model whose rollout buffer is full
    :param repeats: timed calls per part (median)
    :param passes: profiled forward + backward passes
    :param compile_: also time forward + backward through ``torch.compile(policy.evaluate_actions)``
    :return: ``forward_ms``, ``backward_ms`` (forward + backward), ``step_ms``, ``rows``, ``fp32_ms``, ``bf16_ms``,
        ``bf16_max_dlogp``, ``tokens``; with ``compile_`` also ``eager_ms``, ``compiled_ms``, ``compile_s`` (the
        first compiled call, compiling included) and ``compiled_max_dlogp``
    """
    from torch.profiler import ProfilerActivity, profile

    policy = model.policy
    policy.set_training_mode(True)
    data = next(iter(model.rollout_buffer.get(model.batch_size)))

    def forward(evaluate: Callable[..., tuple[th.Tensor, th.Tensor, th.Tensor]] = policy.evaluate_actions) -> th.Tensor:
        values, log_prob, entropy = evaluate(data.observations, data.actions, data.action_masks)
        return values.float().mean() + log_prob.float().mean() + entropy.float().mean()

    def forward_backward() -> None:
        policy.optimizer.zero_grad()
        forward().backward()

    def forward_backward_bf16() -> None:
        policy.optimizer.zero_grad()
        with th.autocast("cpu", dtype=th.bfloat16):
            loss = forward()
        loss.backward()

    def step() -> None:
        th.nn.utils.clip_grad_norm_(policy.parameters(), model.max_grad_norm)
        policy.optimizer.step()

    snapshot = {k: v.clone() for k, v in policy.state_dict().items()}
    with th.no_grad():
        forward_ms = _median_ms(forward, repeats)
    backward_ms = _median_ms(forward_backward, repeats)
    forward_backward()
    step_ms = _median_ms(step, repeats)
    policy.load_state_dict(snapshot)  # the steps moved the weights: measure the rest on the rollout's policy

    forward_backward()
    with profile(activities=[ProfilerActivity.CPU]) as prof:
        for _ in range(passes):
            forward_backward()
    events = [(e.name, e.cpu_parent.name if e.cpu_parent is not None else None, e.self_cpu_time_total) for e in prof.events()]
    rows = aggregate(events, passes)

    fp32, bf16 = [], []
    for _ in range(repeats):  # taking turns (a warm-up and 3 timed calls each), so a change of load hits both
        fp32.append(_median_ms(forward_backward, 3))
        bf16.append(_median_ms(forward_backward_bf16, 3))
    with th.no_grad():
        lp32 = policy.evaluate_actions(data.observations, data.actions, data.action_masks)[1]
        with th.autocast("cpu", dtype=th.bfloat16):
            lp16 = policy.evaluate_actions(data.observations, data.actions, data.action_masks)[1]
    policy.optimizer.zero_grad()
    compiled: dict[str, float] = {}
    if compile_:
        evaluate_compiled = th.compile(policy.evaluate_actions, dynamic=False)

        def forward_backward_compiled() -> None:
            policy.optimizer.zero_grad()
            forward(evaluate_compiled).backward()

        start = time.perf_counter()
        forward_backward_compiled()  # compiles the forward and the backward graphs
        compiled["compile_s"] = time.perf_counter() - start
        eager, fast = [], []
        for _ in range(repeats):  # taking turns, as for bf16
            eager.append(_median_ms(forward_backward, 3))
            fast.append(_median_ms(forward_backward_compiled, 3))
        with th.no_grad():
            lp_compiled = evaluate_compiled(data.observations, data.actions, data.action_masks)[1]
        compiled.update(
            eager_ms=statistics.median(eager),
            compiled_ms=statistics.median(fast),
            compiled_max_dlogp=float((lp_compiled - lp32).abs().max()),
        )
        policy.optimizer.zero_grad()
    return {
        **compiled,
        "forward_ms": forward_ms,
        "backward_ms": backward_ms,
        "step_ms": step_ms,
        "rows": rows,
        "fp32_ms": statistics.median(fp32),
        "bf16_ms": statistics.median(bf16),
        "bf16_max_dlogp": float((lp16.float() - lp32).abs().max()),
        "tokens": int(lp32.numel()),
    }


def _cpu_bf16_units() -> str:
    """Which of the CPU's bf16 matmul units Linux reports (``amx_bf16``, ``avx512_bf16``), or why it cannot tell."""
    try:
        with open("/proc/cpuinfo") as f:
            flags = next((line.split(":", 1)[1].split() for line in f if line.startswith("flags")), [])
    except OSError:
        return "unknown (no /proc/cpuinfo)"
    found = [flag for flag in ("amx_bf16", "avx512_bf16") if flag in flags]
    return ", ".join(found) if found else "none"


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0], formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--threads", type=int, nargs="+", default=[1, 2])
    parser.add_argument("--block", choices=["delight", "vanilla"], default="delight")
    parser.add_argument("--n-steps", type=int, default=256, help="team-steps of the rollout and of the minibatch")
    parser.add_argument("--repeats", type=int, default=9, help="timed calls per part (median)")
    parser.add_argument("--passes", type=int, default=5, help="profiled forward + backward passes")
    parser.add_argument("--top", type=int, default=20, help="operator rows shown per thread count")
    parser.add_argument("--out", default="docs/results/update_profile.md")
    parser.add_argument("--note", default="", help="a paragraph for the page (e.g. what else the machine ran)")
    parser.add_argument("--compile", action="store_true", help="also time torch.compile(evaluate_actions) against eager")
    args = parser.parse_args(argv)
    command = "python -m sb3_ma2dbt.benchmarks.update_profile " + shlex.join(argv if argv is not None else sys.argv[1:])
    load = os.getloadavg()
    start = time.perf_counter()
    model = _model(args.block, args.n_steps)
    parts = [
        "| threads | forward ms | forward + backward ms | clip + Adam step ms "
        "| matrix products' share of forward + backward |",
        "|---:|---:|---:|---:|---:|",
    ]
    precision = [
        "| threads | float32 forward + backward ms | bf16 autocast ms | bf16 vs float32 | largest change of a token's log π |",
        "|---:|---:|---:|---:|---:|",
    ]
    compiling = [
        "| threads | eager forward + backward ms | compiled ms | compiled vs eager | compile s "
        "| largest change of a token's log π |",
        "|---:|---:|---:|---:|---:|---:|",
    ]
    sections = []
    tokens = 0
    for threads in args.threads:
        th.set_num_threads(threads)
        result = measure(model, args.repeats, args.passes, compile_=args.compile)
        tokens = result["tokens"]
        rows = result["rows"]
        parts.append(
            f"| {threads} | {result['forward_ms']:.1f} | {result['backward_ms']:.1f} | {result['step_ms']:.2f} | "
            f"{matmul_share(rows):.0%} |"
        )
        precision.append(
            f"| {threads} | {result['fp32_ms']:.1f} | {result['bf16_ms']:.1f} | "
            f"{result['fp32_ms'] / result['bf16_ms']:.2f}x | {result['bf16_max_dlogp']:.2e} |"
        )
        if args.compile:
            compiling.append(
                f"| {threads} | {result['eager_ms']:.1f} | {result['compiled_ms']:.1f} | "
                f"{result['eager_ms'] / result['compiled_ms']:.2f}x | {result['compile_s']:.0f} | "
                f"{result['compiled_max_dlogp']:.2e} |"
            )
        total = sum(r.ms_per_pass for r in rows)
        table = ["| operator | ms per pass | calls per pass | share |", "|---|---:|---:|---:|"]
        table += [f"| `{r.label}` | {r.ms_per_pass:.2f} | {r.calls_per_pass:g} | {r.share:.1%} |" for r in rows[: args.top]]
        rest = rows[args.top :]
        if rest:
            rest_ms, rest_share = sum(r.ms_per_pass for r in rest), sum(r.share for r in rest)
            table.append(f"| {len(rest)} other operators | {rest_ms:.2f} | – | {rest_share:.1%} |")
        sections.append(f"### {threads} thread(s): {total:.1f} ms of self CPU time per profiled pass\n\n" + "\n".join(table))
        print(f"threads {threads}: forward + backward {result['backward_ms']:.1f} ms, bf16 {result['bf16_ms']:.1f} ms")
    elapsed = time.perf_counter() - start
    parts_table, precision_table = "\n".join(parts), "\n".join(precision)
    print(parts_table)
    print(precision_table)
    compile_section = ""
    if args.compile:
        print("\n".join(compiling))
        compile_section = f"""
## torch.compile

Forward + backward through `torch.compile(policy.evaluate_actions, dynamic=False)` (inductor, the backward graph
compiled too) against eager, taking {args.repeats} turns of a warm-up and 3 timed calls each, the median of the
turns' medians; "compile s" is the first compiled call, compiling included. Above 1x: compiled faster.

{chr(10).join(compiling)}
"""
    page = f"""# Where one minibatch of MA2DBT's PPO update spends its time

Produced by `{command}` ({elapsed:.0f} s).

Load average before the run: {load[0]:.2f}, {load[1]:.2f}, {load[2]:.2f} on {os.cpu_count()} CPUs. CPU bf16 units
reported by Linux: {_cpu_bf16_units()}.{chr(10) * 2 + args.note if args.note else ""}

MA2DBT's escort policy at its defaults (`block={args.block!r}`, 6 UAVs), one rollout of {args.n_steps} team-steps
collected, and one minibatch of {args.n_steps} team-steps ({tokens:,} decision tokens) of it. The PPO update of
`train()` is this forward + backward and one clip + Adam step per minibatch, plus the loss arithmetic. The parts:
median milliseconds over {args.repeats} calls. The share of matrix products is the self CPU time of
{", ".join(f"`{op}`" for op in sorted(MATMUL_OPS))} in the profile below.

{parts_table}

## bf16 autocast

Forward + backward under `torch.autocast("cpu", dtype=torch.bfloat16)` against float32, taking {args.repeats}
turns of a warm-up and 3 timed calls each, the median of the turns' medians; the last column is the largest
difference of a token's log-probability between the two forward passes, which shows that autocast changes the
maths (rounding), so it could be an option but never the default. Above 1x: bf16 faster.

{precision_table}
{compile_section}
## The operators

`torch.profiler`'s self CPU time of forward + backward over {args.passes} passes, per pass, the {args.top} largest
rows. `aten::cat` and `aten::copy_` are split by the operator that called them: under `aten::stack` it is DExTra's
feature shuffle, under `SplitBackward0` / `SplitWithSizesBackward0` the backward of a `split` / `chunk`, under
`AddmmBackward0` etc. the copies of a product's backward.

{(chr(10) * 2).join(sections)}

## Machine

{markdown()}
"""
    print(f"wrote {write_page(args.out, page)}")


if __name__ == "__main__":
    main()
