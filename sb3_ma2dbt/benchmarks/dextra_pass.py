"""``python -m sb3_ma2dbt.benchmarks.dextra_pass``: the DExTra training pass against three rewrites of it.

DExTra's teacher-forced forward and backward over the decoder's tokens is the largest single cost of MA2DBT's
PPO update (issue 13): one minibatch of 256 team-steps on EscortEnv-v0 is 9,216 decoder tokens (6 UAVs x 6
sub-actions each), and a profile of :meth:`~sb3_ma2dbt.common.transformer.DExTra.forward` plus its backward puts
~14% of the time in the feature shuffle's ``stack`` (a strided copy) and more in the ``cat`` / ``copy_`` of the
splits' backward. This benchmark times the pass against rewrites that remove the shuffle copy, each with the same
maths (equal outputs and gradients up to float rounding; ``tests/test_dextra_pass.py``):

* ``current``: ``DExTra.forward`` (one ``addmm`` + fused ``layer_norm`` per group, the shuffle as a ``stack``);
* ``no shuffle copy``: every group's output stays its own tensor; group k' of the next layer reads, from each
  previous group k, the contiguous column block it receives after the shuffle (a strided view, no copy) against
  the rows k, k+g, ... of its weight, and accumulates the g products with ``addmm``;
* ``block-diagonal``: each layer is one dense ``addmm`` with the block-diagonal weight whose rows absorb the
  previous shuffle (as :meth:`DExTra.step_weights` does for decoding), twice the multiply-adds at two groups; the
  per-group LayerNorm is ``layer_norm`` over a (M, g, c) view and the per-feature affine one ``addcmul``;
* ``torch.compile``: ``torch.compile(DExTra.forward)`` (inductor, static shapes; compile time not counted).

The table (median milliseconds of forward + backward over ``--repeats`` timed passes, per torch thread count) is
printed and written to ``--out`` (``docs/results/dextra_pass.md``) with the command, the machine and its load.
"""

from __future__ import annotations

import argparse
import os
import statistics
import sys
import time
from collections.abc import Callable

import torch
import torch.nn.functional as F
from torch import Tensor

from sb3_ma2dbt.common.save_util import write_page
from sb3_ma2dbt.common.transformer import DExTra, _shuffle_index, dextra_layout
from sb3_ma2dbt.info import markdown


def _input_and_mixer(unit: DExTra, x: Tensor) -> tuple[Tensor, Tensor, list[Tensor], list[Tensor]]:
    """X = swish(LN(in_proj(x))), the output Linear's last-layer weight, and the input-mixer weights and biases.

    :param unit: the DExTra unit
    :param x: (..., d_m)
    :return: X (M, d_h); the out_proj columns that see the last layer (d_o, d_o); the mixer weights (d_h, w_i) and
        the flat biases of layers 2..N, followed by the X columns of out_proj (d_h, d_o) and its bias
    """
    d_h, d_o = unit.layout.d_hidden, unit.layout.d_out
    z = F.silu(unit.in_norm(unit.in_proj(x.reshape(-1, x.shape[-1]))))  # (M, d_h)
    w_last, w_z = unit.out_proj.weight.split([d_o, d_h], dim=1)
    weights = [layer.weight[:, layer.in_group - d_h :].transpose(0, 1).reshape(d_h, -1) for layer in unit.layers[1:]]
    biases = [layer.bias.reshape(-1) for layer in unit.layers[1:]]
    return z, w_last, [*weights, w_z.t()], [*biases, unit.out_proj.bias]


def forward_no_shuffle_copy(unit: DExTra, x: Tensor) -> Tensor:
    """``unit(x)`` with the feature shuffle read through strided views of the groups' outputs instead of copied.

    After the shuffle, group k' of layer i reads features [k'·s, (k'+1)·s) of the shuffled order j·g + k (feature j
    of previous group k; s = w_{i-1}/g'): from every previous group k a contiguous column block of j, whose rows in
    its weight are every g-th one. So its pre-activation is Σ_k h_k[:, j0:j1] @ W_k'[r_k::g][: j1 - j0].

    :param unit: the DExTra unit whose parameters are used
    :param x: (..., d_m)
    :return: (..., d_o), equal to ``unit(x)`` up to float rounding
    """
    lead = x.shape[:-1]
    d_h, d_o = unit.layout.d_hidden, unit.layout.d_out
    z, w_last, mix_weights, mix_biases = _input_and_mixer(unit, x)
    mix = torch.addmm(torch.cat(mix_biases), z, torch.cat(mix_weights, dim=1))
    mix_parts = mix.split([*unit.layout.widths[1:], d_o], dim=1)
    hs: list[Tensor] = [z]
    for i, (layer, norm) in enumerate(zip(unit.layers, unit.norms, strict=True)):
        g, c = layer.n_groups, layer.out_group
        if i == 0:
            inputs = z.chunk(g, dim=1)
            pre = [torch.addmm(layer.bias[k], inputs[k], layer.weight[k]) for k in range(g)]
        else:
            g_prev, c_prev = len(hs), hs[0].shape[1]
            biases = mix_parts[i - 1].chunk(g, dim=1)
            w_prev = layer.weight[:, : layer.in_group - d_h]  # (g, w_{i-1}/g, c): rows in the shuffled order
            span = w_prev.shape[1]  # shuffled features per group of this layer
            pre = []
            for k in range(g):
                a = biases[k]
                for kp in range(g_prev):  # features j of group kp with k·span <= j·g_prev + kp < (k+1)·span
                    j0 = -(-(k * span - kp) // g_prev)
                    j1 = min(c_prev, -(-((k + 1) * span - kp) // g_prev))
                    if j1 > j0:
                        rows = w_prev[k, j0 * g_prev + kp - k * span :: g_prev][: j1 - j0]
                        a = torch.addmm(a, hs[kp][:, j0:j1], rows)
                pre.append(a)
        norm_w, norm_b = norm.weight.view(g, c), norm.bias.view(g, c)
        hs = [F.silu(F.layer_norm(pre[k], (c,), norm_w[k], norm_b[k], norm.eps)) for k in range(g)]
    out, c = mix_parts[-1], unit.layers[-1].out_group
    for k, h in enumerate(hs):  # the last layer is not shuffled: group-major columns of the output Linear
        out = torch.addmm(out, h, w_last[:, k * c : (k + 1) * c].t())
    return out.view(*lead, -1)


def forward_block_diagonal(unit: DExTra, x: Tensor) -> Tensor:
    """``unit(x)`` with every group linear layer as one dense matmul of its block-diagonal weight.

    :param unit: the DExTra unit whose parameters are used
    :param x: (..., d_m)
    :return: (..., d_o), equal to ``unit(x)`` up to float rounding
    """
    lead = x.shape[:-1]
    d_h, d_o = unit.layout.d_hidden, unit.layout.d_out
    z, w_last, mix_weights, mix_biases = _input_and_mixer(unit, x)
    m = z.shape[0]
    first = unit.layers[0]
    mix = torch.addmm(
        torch.cat([first.bias.reshape(-1), *mix_biases]), z, torch.cat([torch.block_diag(*first.weight), *mix_weights], dim=1)
    )
    parts = mix.split([*unit.layout.widths, d_o], dim=1)
    h = z
    for i, (layer, norm) in enumerate(zip(unit.layers, unit.norms, strict=True)):
        g, c = layer.n_groups, layer.out_group
        if i == 0:
            a = parts[0]
        else:
            prev = unit.layers[i - 1]
            dense = torch.block_diag(*layer.weight[:, : layer.in_group - d_h])  # rows in the shuffled order
            a = torch.addmm(parts[i], h, dense[_shuffle_index(prev.n_groups, prev.out_group, dense.device)])
        if g == 1:
            h = F.layer_norm(a, (c,), norm.weight, norm.bias, norm.eps)
        else:
            normed = F.layer_norm(a.view(m, g, c), (c,), None, None, norm.eps)
            h = torch.addcmul(norm.bias.view(g, c), normed, norm.weight.view(g, c)).view(m, g * c)
        h = F.silu(h)  # group-major: the next layer's rows absorb the shuffle
    return torch.addmm(parts[-1], h, w_last.t()).view(*lead, -1)


def time_pass(fn: Callable[[Tensor], Tensor], x: Tensor, repeats: int) -> float:
    """Median milliseconds of ``fn(x).backward(grad)`` over ``repeats`` passes after three untimed ones.

    :param fn: the forward pass
    :param x: its input (requires grad)
    :param repeats: timed passes
    :return: median milliseconds
    """
    grad = torch.randn_like(fn(x))
    for _ in range(3):
        fn(x).backward(grad)
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        fn(x).backward(grad)
        times.append((time.perf_counter() - start) * 1e3)
    return statistics.median(times)


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0], formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument(
        "--tokens", type=int, default=9216, help="rows M of the pass (default: one minibatch of decoder tokens)"
    )
    parser.add_argument("--d-model", type=int, default=64)
    parser.add_argument("--depth", type=int, default=4, help="DExTra depth N (the default one-block stack: N_min = 4)")
    parser.add_argument("--width-mult", type=float, default=2.0)
    parser.add_argument("--threads", type=int, nargs="+", default=[1, 2])
    parser.add_argument("--repeats", type=int, default=30)
    parser.add_argument("--no-compile", action="store_true", help="skip the torch.compile row")
    parser.add_argument("--out", default="docs/results/dextra_pass.md")
    args = parser.parse_args(argv)
    command = "python -m sb3_ma2dbt.benchmarks.dextra_pass " + " ".join(argv if argv is not None else sys.argv[1:])
    load = os.getloadavg()
    torch.manual_seed(0)
    unit = DExTra(dextra_layout(args.d_model, args.depth, args.width_mult))
    x = torch.randn(args.tokens, args.d_model, requires_grad=True)
    variants: dict[str, Callable[[Tensor], Tensor]] = {
        "current": unit,
        "no shuffle copy": lambda t: forward_no_shuffle_copy(unit, t),
        "block-diagonal": lambda t: forward_block_diagonal(unit, t),
    }
    if not args.no_compile:
        variants["torch.compile"] = torch.compile(unit.forward, dynamic=False)
    rows = {name: [] for name in variants}
    for threads in args.threads:
        torch.set_num_threads(threads)
        for name, fn in variants.items():
            rows[name].append(time_pass(fn, x, args.repeats))
    header = "| pass | " + " | ".join(f"{t} thread{'s' * (t > 1)}: ms | vs current" for t in args.threads) + " |"
    lines = [header, "|---|" + "---:|---:|" * len(args.threads)]
    for name, times in rows.items():
        cells = " | ".join(f"{ms:.1f} | {ms / base:.2f}x" for ms, base in zip(times, rows["current"], strict=True))
        lines.append(f"| {name} | {cells} |")
    table = "\n".join(lines)
    fastest = [min(rows, key=lambda name: rows[name][i]) for i in range(len(args.threads))]
    verdict = "; ".join(f"{t} thread{'s' * (t > 1)}: {name}" for t, name in zip(args.threads, fastest, strict=True))
    table += f"\n\nFastest pass: {verdict}."
    print(table)
    layout = unit.layout
    page = f"""# The DExTra training pass: three rewrites of the feature shuffle, measured

Produced by `{command}`.

Load average before the run: {load[0]:.2f}, {load[1]:.2f}, {load[2]:.2f} on {os.cpu_count()} CPUs.

DExTra forward + backward over M = {args.tokens:,} rows (one minibatch of decoder tokens at MA2DBT's defaults on
EscortEnv-v0), d_model {args.d_model}, depth {args.depth}, width multiplier {args.width_mult} (groups
{list(layout.groups)}, widths {list(layout.widths)}); median of {args.repeats} timed passes. The rewrites are
described in `sb3_ma2dbt/benchmarks/dextra_pass.py` and checked equal to `DExTra.forward` (outputs and gradients)
in `tests/test_dextra_pass.py`; `torch.compile` excludes its compile time.

{table}

## Machine

{markdown()}
"""
    print(f"wrote {write_page(args.out, page)}")


if __name__ == "__main__":
    main()
