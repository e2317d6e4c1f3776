"""``python -m sb3_ma2dbt.benchmarks.decision_time``: latency of one joint decision.

What a user waits for, ``policy.predict(obs)`` (sampling, numpy in and out), for 6 agents whose composite
action has the escort UAV's sub-actions [5, 3, 3, 7, 4, 3] (36 tokens), observation width 64, one CPU
thread. Rows: the DeLighT and vanilla actors (split view, 36 tokens) and the MAT view (vanilla, one token
per agent over the 3780-way product); columns: the compiled path (``sb3_ma2dbt.common.fast_decode``, the
default: the whole decision in one C call, key/value-cached), the torch path with the key/value cache
(``sample(fast=False)``), and the torch path re-running the decoder over the whole prefix for every token
(``use_cache=False``, the reference MAT's way). Median of the repeats, with min and max. A second table
shows the batched compiled decision (all teams of the batch advance together, matrix–matrix products) next to
the same kernel deciding one team at a time (``team_block=1``, matrix–vector products) at batch 1, 4, 16, 64;
a third how the cached DeLighT decision grows with the number of agents.
Goals: (issue 2) ≤ 3 ms per joint decision at batch 1 with the cache; the cache ≥ 4× faster than re-decoding;
(issue 13) DeLighT, batch 16 ≤ 5 ms and batch 1 ≤ 2 ms on the compiled path.
"""

from __future__ import annotations

import argparse
import os
import statistics
import time

import numpy as np
import torch as th
from gymnasium import spaces
from stable_baselines3.common.utils import FloatSchedule

from sb3_ma2dbt.common.fast_decode import load_library
from sb3_ma2dbt.ma2dbt.policies import TeamTransformerPolicy
from sb3_ma2dbt.common.save_util import write_page
from sb3_ma2dbt.info import markdown

NVEC = [5, 3, 3, 7, 4, 3]
OBS_DIM = 64
BATCHES = (1, 4, 16, 64)


def build_policy(
    n_agents: int, block: str, split_actions: bool, d_model: int = 64, n_blocks: int = 1
) -> TeamTransformerPolicy:
    """A fresh policy for ``n_agents`` escort-like agents.

    :param n_agents: number of agents
    :param block: ``"delight"`` or ``"vanilla"``
    :param split_actions: split view (True) or MAT's product view (False)
    :param d_model: width
    :param n_blocks: blocks per stack
    :return: the policy in eval mode
    """
    obs_space = spaces.Box(-1.0, 1.0, (n_agents, OBS_DIM), dtype=np.float32)
    act_space = spaces.MultiDiscrete(NVEC * n_agents)
    policy = TeamTransformerPolicy(
        obs_space, act_space, FloatSchedule(1e-3), d_model=d_model, n_blocks=n_blocks, block=block, split_actions=split_actions
    )
    policy.set_training_mode(False)
    return policy


def time_decision(
    policy: TeamTransformerPolicy,
    batch: int,
    use_cache: bool,
    repeats: int,
    calls: int,
    fast: bool = False,
    team_block: int | None = None,
) -> tuple[float, float, float]:
    """Seconds per ``predict`` call: median, min and max over ``repeats`` timings of ``calls`` calls each.

    :param policy: the policy
    :param batch: observations per call
    :param use_cache: decode with the key/value cache
    :param repeats: timed repeats
    :param calls: calls per repeat
    :param fast: the compiled path instead of the torch path (``use_cache=False``: its re-decoding mode)
    :param team_block: the compiled path's teams decoded together (None: its default; 1: one team at a time)
    :return: (median, min, max) seconds per call
    """
    rng = np.random.default_rng(0)
    obs = rng.uniform(-1, 1, (batch, *policy.observation_space.shape)).astype(np.float32)

    def call() -> None:
        with th.no_grad():
            if fast and (not use_cache or team_block is not None):
                policy._fast_decision(policy, th.as_tensor(obs), False, None, not use_cache, team_block)[0].numpy()
            else:
                policy.sample(th.as_tensor(obs), use_cache=use_cache, fast=fast)[0].numpy()

    if use_cache:
        for _ in range(3):
            policy.predict(obs)  # warm-up (and the public path once)
    for _ in range(3):
        call()
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        for _ in range(calls):
            call()
        times.append((time.perf_counter() - start) / calls)
    return statistics.median(times), min(times), max(times)


def _load() -> str:
    """The machine's load averages, for the page (timings on a busy machine are inflated)."""
    if not hasattr(os, "getloadavg"):
        return "n/a"
    return ", ".join(f"{x:.2f}" for x in os.getloadavg()) + f" on {os.cpu_count()} CPUs"


def main(argv: list[str] | None = None) -> None:
    """Run the benchmark, print the tables and write ``docs/results/decision_time.md``.

    :param argv: command-line arguments
    """
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--repeats", type=int, default=7)
    parser.add_argument("--calls", type=int, default=10)
    parser.add_argument("--out", default="docs/results/decision_time.md")
    args = parser.parse_args(argv)
    if load_library() is None:
        raise SystemExit("the compiled decision path could not be built (no C compiler?): nothing to compare")
    th.set_num_threads(1)
    th.manual_seed(0)
    load_start = _load()

    rows = []
    actors = [
        ("DeLighT (split)", "delight", True),
        ("vanilla (split)", "vanilla", True),
        ("MAT view (vanilla, product)", "vanilla", False),
    ]
    for name, block, split in actors:
        policy = build_policy(6, block, split)
        for batch in (1, 16):
            fast = time_decision(policy, batch, True, args.repeats, args.calls * 10, fast=True)
            fast_uncached = time_decision(policy, batch, False, args.repeats, args.calls, fast=True)
            cached = time_decision(policy, batch, True, args.repeats, args.calls)
            uncached = time_decision(policy, batch, False, args.repeats, max(1, args.calls // 3))
            rows.append((name, policy.n_tokens, batch, fast, fast_uncached, cached, uncached))
    batched = []
    for name, block, split in actors:
        policy = build_policy(6, block, split)
        for batch in BATCHES:
            calls = max(2, args.calls * 10 // batch)
            together = time_decision(policy, batch, True, args.repeats, calls, fast=True)
            alone = time_decision(policy, batch, True, args.repeats, calls, fast=True, team_block=1)
            batched.append((name, batch, together, alone))
    scale = []
    for n_agents in (2, 4, 6, 8, 12):
        policy = build_policy(n_agents, "delight", True)
        fast = time_decision(policy, 1, True, args.repeats, args.calls * 10, fast=True)
        scale.append((n_agents, policy.n_tokens, fast, time_decision(policy, 1, True, args.repeats, args.calls)))

    def ms(t: tuple[float, float, float]) -> str:
        return f"{t[0] * 1e3:.2f} ({t[1] * 1e3:.2f}–{t[2] * 1e3:.2f})"

    lines = [
        "| actor | tokens | batch | compiled cached ms | compiled re-decoding ms | torch cached ms | torch re-decoding ms "
        "| compiled: cache speed-up | torch: cache speed-up | compiled cached vs torch cached "
        "| compiled cached vs torch re-decoding |",
        "|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for name, tokens, batch, fast, fast_uncached, cached, uncached in rows:
        lines.append(
            f"| {name} | {tokens} | {batch} | {ms(fast)} | {ms(fast_uncached)} | {ms(cached)} | {ms(uncached)} "
            f"| {fast_uncached[0] / fast[0]:.1f}× | {uncached[0] / cached[0]:.1f}× | {cached[0] / fast[0]:.1f}× "
            f"| {uncached[0] / fast[0]:.1f}× |"
        )
    batch_lines = [
        "| actor | batch | compiled, batched ms | per team ms | compiled, one team at a time ms | per team ms "
        "| batched speed-up |",
        "|---|---|---|---|---|---|---|",
    ]
    for name, batch, together, alone in batched:
        batch_lines.append(
            f"| {name} | {batch} | {ms(together)} | {together[0] * 1e3 / batch:.3f} | {ms(alone)} "
            f"| {alone[0] * 1e3 / batch:.3f} | {alone[0] / together[0]:.2f}× |"
        )
    scale_lines = [
        "| agents | tokens | compiled ms, batch 1 | compiled ms per token | torch cached ms, batch 1 | torch ms per token |",
        "|---|---|---|---|---|---|",
    ]
    for n_agents, tokens, fast, t in scale:
        scale_lines.append(
            f"| {n_agents} | {tokens} | {ms(fast)} | {fast[0] * 1e3 / tokens:.3f} | {ms(t)} | {t[0] * 1e3 / tokens:.3f} |"
        )
    table, batch_table, scale_table = "\n".join(lines), "\n".join(batch_lines), "\n".join(scale_lines)
    print(table)
    print()
    print(batch_table)
    print()
    print(scale_table)

    _, _, _, fast, fast_uncached, cached, uncached = rows[0]
    delight_b1 = fast[0] * 1e3
    speedup = fast_uncached[0] / fast[0]
    verdict = (
        f"DeLighT, batch 1, compiled path with the cache (the default): {delight_b1:.2f} ms per joint decision "
        f"(goal ≤ 3 ms: {'met' if delight_b1 <= 3 else f'missed by {delight_b1 - 3:.2f} ms'}); the cache is "
        f"{speedup:.1f}× faster than re-decoding the prefix in the same implementation (goal ≥ 4×: "
        f"{'met' if speedup >= 4 else 'missed'}) and {uncached[0] / fast[0]:.0f}× faster than torch re-decoding. "
        f"The torch path with the cache takes {cached[0] * 1e3:.2f} ms, only {uncached[0] / cached[0]:.1f}× faster "
        "than torch re-decoding: in eager PyTorch the per-op overhead, not the prefix arithmetic the cache saves, "
        'dominates. The paper reports 0.087 s per decision for MA2DBT (its Table 1, "singular decision"; another '
        "implementation and machine)."
    )
    delight = {batch: together[0] * 1e3 for name, batch, together, _ in batched if name == actors[0][0]}
    batch_verdict = (
        f"DeLighT, compiled, batched: batch 16 {delight[16]:.2f} ms (goal ≤ 5 ms: "
        f"{'met' if delight[16] <= 5 else f'missed by {delight[16] - 5:.2f} ms'}), batch 1 {delight[1]:.2f} ms "
        f"(goal ≤ 2 ms: {'met' if delight[1] <= 2 else f'missed by {delight[1] - 2:.2f} ms'})."
    )
    print()
    print(verdict)
    print(batch_verdict)
    page = f"""# Decision time per joint decision

Command: `python -m sb3_ma2dbt.benchmarks.decision_time --repeats {args.repeats} --calls {args.calls}`

6 agents × sub-actions {NVEC} (36 tokens in the split view, 6 tokens over 3780 options in the MAT
view), observation width {OBS_DIM}, d_model 64, 1 block per stack, sampling (not deterministic), one CPU thread
(`torch.set_num_threads(1)`). Each cell: median milliseconds per call over {args.repeats} repeats of
{args.calls} calls (compiled cached: {args.calls * 10} calls; torch re-decoding: {max(1, args.calls // 3)} calls),
(min–max).
Compiled = `sb3_ma2dbt.common.fast_decode`, the policy's default inference path: encoder, value head,
key/value-cached decoder, heads, masks and sampling in one C call (same distribution as the torch path);
compiled re-decoding = the same C code recomputing the whole prefix for every token (bit-identical results);
torch cached = `sample(fast=False)`, key/value-cached incremental decoding in eager PyTorch; re-decoding =
`sample(use_cache=False)`, the decoder re-run over the whole prefix for every token.
Load average (1, 5, 15 min) at the start of the run: {load_start}; at the end: {_load()}.

{table}

{verdict}

## Batched decisions

A batch of teams on the compiled path, sampling. Batched = `policy.sample(obs)`, the default: all teams of the batch
advance together token by token (blocks of up to 32 teams; every linear layer one matrix–matrix product); one team
at a time = the same kernel through `policy._fast_decision(..., team_block=1)` (matrix–vector products, the results
bit-identical; it skips `sample`'s few checks, so the speed-up is if anything understated). Median of
{args.repeats} repeats of max(2, {args.calls * 10} / batch) calls (min–max).

{batch_table}

{batch_verdict}

The kernel before batching, which decided one team at a time with matrix–vector products, and what it took when it
was measured: `docs/performance.md`, "The compiled decision".

## How it grows with the team

{scale_table}

## Machine

{markdown()}
"""
    out = write_page(args.out, page)
    print(f"wrote {out}")


if __name__ == "__main__":
    main()
