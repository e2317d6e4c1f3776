"""A compiled inference path for :meth:`TeamTransformerPolicy.sample`: one C call per joint decision.

Why. At rollout sizes (batch 1–16, width 64) eager PyTorch costs ~4–12 µs per small op, and a joint decision of
36 DeLighT tokens is ~36 × 50 ops plus an encoder of ~100 ops. Options measured side by side for that decision
(6 agents × sub-actions [5, 3, 3, 7, 4, 3], observation width 64, d_model 64, 1 block, batch 1, one thread; a
2-CPU machine at load ~4, which inflates every number ~2x): the torch path with the cache 57 ms (re-decoding 142 ms;
its encoder and value head alone 3.2 ms); the folded decoder step alone, 36 times, without heads or sampling:
eager 26 ms, ``torch.jit.script`` 16 ms, ``torch.compile`` (inductor) 51 ms after 24 s of compiling its first graph
and a recompilation per position (89 s for the 36), numpy 29 ms (~1–2.5 µs per numpy call, ~125 calls per token);
the eager heads and sampling alone 8 ms. The whole decision in C: 1.2 ms. So the whole decision —
observation embedding, encoder, value head, incremental decoder with its key/value cache, output heads, action
masks and sampling — is one small C function (``_C_SOURCE``), compiled once with the system C compiler (``$CC``,
else ``cc``) into a cache folder (``$SB3_MA2DBT_CACHE``, else ``$XDG_CACHE_HOME/sb3_ma2dbt`` or
``~/.cache/sb3_ma2dbt``, else the temporary folder; 1–2 s, C99 with ``_FLAGS``, no torch headers, no
machine-specific flags) and called through ``ctypes``. Without a working compiler, :func:`load_library` returns
None, a warning is issued once and the policy keeps using the torch path.

Batched. The teams of a batch advance together, ``_TEAM_BLOCK`` at a time, token by token: every linear layer is one
matrix-matrix product whose rows are the block's teams (the decoder) or its teams × agents (the encoder), in register
tiles of 4 rows × 8 columns (GCC's and clang's generic vectors, on any target, each input broadcast once per pass;
plain loops elsewhere, or with ``-DMA2DBT_PLAIN_C``); everything else runs row by row on contiguous features, written
so that the compiler vectorises it (``-fno-trapping-math`` lets it if-convert the clamps of the exponential).
DExTra's group linear layers fold into block-diagonal matrices; their all-zero blocks are skipped
(:func:`_rectangles`). Every output element adds its products in input order whatever the tile it falls in
(``-ffp-contract=off``: no fused multiply-adds), so a team's results do not depend on the teams decoded beside it:
``team_block=1`` (one team at a time, matrix-vector products) gives the same bits. The source is ``-Wall -Wextra``
clean (a test builds it with ``-Werror``).

The maths is that of the torch path (same folded rewrites as ``Decoder.step``, tests check 1e-5 against
``evaluate_actions``), with three implementation choices:

- sampling by inverse CDF: token t takes the first option whose cumulative probability (in double) exceeds U_t·Z,
  an exact draw from its (masked) distribution; masked options have probability exactly 0 and are never taken. The
  uniforms U (float64, one per token) of a whole decision are drawn from torch's global generator in one
  ``torch.rand`` call, so the same ``torch.manual_seed`` gives the same actions (different draws from the torch
  path's ``torch.multinomial``, same distribution);
- masked options get logit −1e8 as in the torch path; deterministic decoding takes the first most likely option;
- the exponentials of swish and of the attention softmax are a vectorisable polynomial (Cephes' ``expf``, within
  ~2 ulp), normalisation statistics are float sums in eight lanes; the sampling softmax is in double (``exp``).

Weights. :class:`FastDecision` snapshots (folds and packs) the parameters into one float32 buffer and repacks before
a decision whenever any parameter changed: it compares every parameter's storage address and ``_version`` counter,
which in-place updates bump (optimizer steps, ``load_state_dict``, ``p.copy_``, ``p.add_``, ``nn.init``), and
assigning ``p.data = ...`` changes the address. The one change it cannot see is an in-place write through ``p.data``
(``p.data.copy_(...)``: ``.data`` is an alias with its own version counter, by PyTorch's design); after such a write
call :meth:`FastDecision.invalidate` (``policy.invalidate_fast_decode()``), or pass ``fast=False``.

Layout of the packed network (written by :class:`_Packer`, read by the C code): ``W`` is one float32 array; ``M`` is
an int32 array whose first ``len(_HEADER)`` entries are the header fields named in ``_HEADER`` (sizes, and offsets
into ``W`` of every parameter), followed by the token table (per token: agent, first head row, option count), the
block table (offset in ``M`` of each block descriptor, encoder blocks then decoder blocks), the block descriptors
(fields ``_BLOCK``), the DExTra layer descriptors (fields ``_LAYER``) and the rectangle lists (``r0, r1, c0, c1``
per rectangle, see :func:`_rectangles`). Matrices are stored row-major with inputs as rows (``x @ W``); a norm is
stored as ``[eps, weight, bias]``.
"""

from __future__ import annotations

import ctypes
import operator
import os
import pathlib
import subprocess
import tempfile
import warnings
import weakref
from typing import TYPE_CHECKING

import numpy as np
import torch as th
import torch.nn.functional as F
from torch import nn

from envs.native import build as _build_source
from envs.native import cache_dir as _cache_dir
from envs.native import compiler as _compiler  # noqa: F401 - kept under its old name
from sb3_ma2dbt.common.transformer import Block

if TYPE_CHECKING:
    from sb3_ma2dbt.ma2dbt.policies import TeamTransformerPolicy

__all__ = ["FastDecision", "load_library"]

_C_SOURCE = r"""
/* The whole joint decision of a TeamTransformerPolicy in one call: encoder, value head, incremental decoder with a
 * key/value cache, output heads, masks and sampling. Built and loaded by fast_decode.py (see its docstring for the
 * layout of the float buffer `W` and of the int table `M`, written there by `_Packer`). Float32 arithmetic like the
 * torch path, softmax sums in double. No state between calls.
 *
 * Batched: a block of teams advances together, token by token, so every linear layer is one matrix-matrix product
 * (rows: the block's teams in the decoder, its teams x agents in the encoder) and each weight read from memory
 * serves the whole block. Every output element sums its products in input order whatever the tile it falls in, and
 * everything else is computed row by row: a team's results do not depend on the teams decoded beside it. */
#include <math.h>
#include <stdint.h>
#include <stdlib.h>
#include <string.h>

typedef float f32;
typedef int32_t i32;

/* header fields of M */
enum {
    H_D, H_N, H_OBS, H_L, H_MMAX, H_NENC, H_NDEC, H_START,
    H_OBS_LN, H_OBS_W, H_OBS_B, H_AGENT, H_ENC_LNF, H_VAL_W1, H_VAL_B1, H_VAL_W2, H_VAL_B2,
    H_OPT_EMB, H_TOK_POS, H_REP_W, H_REP_B, H_DEC_LNF, H_HEAD_W, H_HEAD_B, H_NOPT,
    H_TOK_TABLE, H_BLOCK_TABLE, H_MAXW, H_SIZE
};
/* fields of a block descriptor */
enum {
    B_TYPE, B_NH, B_HS, B_HID, B_ACT, B_LN1, B_LN2, B_LN3, B_QKV_W, B_QKV_B, B_CQ_W, B_CQ_B, B_CKV_W, B_CKV_B,
    B_CO_W, B_CO_B, B_FC_W, B_FC_B, B_PR_W, B_PR_B, B_DH, B_IN_W, B_IN_B, B_IN_NORM, B_Z_W, B_Z_B, B_S, B_DEPTH,
    B_OUT_W, B_DO, B_LAYERS, B_Z_NRECT, B_Z_RECTS, B_SIZE
};
/* fields of a DExTra layer descriptor */
enum { L_WIDTH, L_GROUPS, L_NORM, L_W, L_PART, L_NRECT, L_RECTS, L_SIZE };

#define MASKED_LOGIT (-1e8f)
/* Y (R, n_out; row stride ldy) += X (R, n_in; ldx) W (n_in, n_out; ldw), W row-major with inputs as rows: tiles of
 * 4 rows x 8 columns (a lone row: 1 x 32, 1 x 8) of accumulators stay in registers while the inputs stream past, so each
 * weight read serves four rows. Each element adds x_i w_io for i = 0, 1, ... in turn, one product and one sum at a
 * time (no fused multiply-add: -ffp-contract=off), the same sequence in every tile and in the remainder loops: a
 * row's results do not depend on the rows beside it. GCC and clang get the tiles as generic vectors (any target);
 * other compilers (or -DMA2DBT_PLAIN_C) get plain loops of the same arithmetic. */
#if (defined(__GNUC__) || defined(__clang__)) && !defined(MA2DBT_PLAIN_C)
typedef f32 v4 __attribute__((vector_size(16)));
static inline v4 load4(const f32 *p) {
    v4 v;
    memcpy(&v, p, sizeof v);
    return v;
}
static inline void store4(f32 *p, v4 v) { memcpy(p, &v, sizeof v); }
static inline v4 splat4(f32 x) { return (v4){x, x, x, x}; }

/* rows y0..y3 (ldy apart), columns [0, 8); xb: the four rows' inputs, each broadcast to a vector, input-major */
static void tile4x8(const v4 *xb, int n_in, const f32 *W, int ldw, f32 *y, int ldy) {
    f32 *y1 = y + ldy, *y2 = y1 + ldy, *y3 = y2 + ldy;
    v4 a0 = load4(y), b0 = load4(y + 4), a1 = load4(y1), b1 = load4(y1 + 4);
    v4 a2 = load4(y2), b2 = load4(y2 + 4), a3 = load4(y3), b3 = load4(y3 + 4);
    for (int i = 0; i < n_in; i++, xb += 4) {
        const f32 *w = W + (size_t)i * ldw;
        const v4 wa = load4(w), wb = load4(w + 4);
        a0 += xb[0] * wa, b0 += xb[0] * wb;
        a1 += xb[1] * wa, b1 += xb[1] * wb;
        a2 += xb[2] * wa, b2 += xb[2] * wb;
        a3 += xb[3] * wa, b3 += xb[3] * wb;
    }
    store4(y, a0), store4(y + 4, b0), store4(y1, a1), store4(y1 + 4, b1);
    store4(y2, a2), store4(y2 + 4, b2), store4(y3, a3), store4(y3 + 4, b3);
}

static void row_rest(const f32 *x, int n_in, const f32 *W, int ldw, int o, int n_out, f32 *restrict y);

#define PANEL 128 /* inputs per pass over a 4-row panel: their broadcasts (8 KiB) stay in L1 */

/* rows y0..y3 += x0..x3 W, all columns: the inputs are broadcast once per pass, not once per column tile */
static void rows4(const f32 *x, int ldx, int n_in, const f32 *W, int ldw, int n_out, f32 *y, int ldy) {
    v4 xb[4 * PANEL];
    for (int i0 = 0; i0 < n_in; i0 += PANEL) {
        const int ni = n_in - i0 < PANEL ? n_in - i0 : PANEL;
        for (int i = 0; i < ni; i++)
            for (int a = 0; a < 4; a++) xb[4 * i + a] = splat4(x[(size_t)a * ldx + i0 + i]);
        const f32 *Wi = W + (size_t)i0 * ldw;
        int o = 0;
        for (; o + 8 <= n_out; o += 8) tile4x8(xb, ni, Wi + o, ldw, y + o, ldy);
        if (o < n_out)
            for (int a = 0; a < 4; a++) row_rest(x + (size_t)a * ldx + i0, ni, Wi, ldw, o, n_out, y + (size_t)a * ldy);
    }
}

/* one row, columns [0, 32) */
static void tile1x32(const f32 *x, int n_in, const f32 *W, int ldw, f32 *y) {
    v4 a[8];
    for (int c = 0; c < 8; c++) a[c] = load4(y + 4 * c);
    for (int i = 0; i < n_in; i++) {
        const f32 *w = W + (size_t)i * ldw;
        const v4 s = splat4(x[i]);
        for (int c = 0; c < 8; c++) a[c] += s * load4(w + 4 * c);
    }
    for (int c = 0; c < 8; c++) store4(y + 4 * c, a[c]);
}

/* one row, columns [0, 8) */
static void tile1x8(const f32 *x, int n_in, const f32 *W, int ldw, f32 *y) {
    v4 a = load4(y), b = load4(y + 4);
    for (int i = 0; i < n_in; i++) {
        const f32 *w = W + (size_t)i * ldw;
        const v4 s = splat4(x[i]);
        a += s * load4(w), b += s * load4(w + 4);
    }
    store4(y, a), store4(y + 4, b);
}
#else
static void tile4x8(const f32 *x, int ldx, int n_in, const f32 *W, int ldw, f32 *y, int ldy) {
    f32 acc[4][8];
    for (int a = 0; a < 4; a++)
        for (int c = 0; c < 8; c++) acc[a][c] = y[(size_t)a * ldy + c];
    for (int i = 0; i < n_in; i++)
        for (int a = 0; a < 4; a++) {
            const f32 xa = x[(size_t)a * ldx + i], *w = W + (size_t)i * ldw;
            for (int c = 0; c < 8; c++) acc[a][c] += xa * w[c];
        }
    for (int a = 0; a < 4; a++)
        for (int c = 0; c < 8; c++) y[(size_t)a * ldy + c] = acc[a][c];
}

static void row_rest(const f32 *x, int n_in, const f32 *W, int ldw, int o, int n_out, f32 *restrict y);

/* rows y0..y3 += x0..x3 W, all columns */
static void rows4(const f32 *x, int ldx, int n_in, const f32 *W, int ldw, int n_out, f32 *y, int ldy) {
    int o = 0;
    for (; o + 8 <= n_out; o += 8) tile4x8(x, ldx, n_in, W + o, ldw, y + o, ldy);
    if (o < n_out)
        for (int a = 0; a < 4; a++) row_rest(x + (size_t)a * ldx, n_in, W, ldw, o, n_out, y + (size_t)a * ldy);
}

static void tile1x32(const f32 *x, int n_in, const f32 *W, int ldw, f32 *y) {
    f32 acc[32];
    for (int c = 0; c < 32; c++) acc[c] = y[c];
    for (int i = 0; i < n_in; i++) {
        const f32 xi = x[i], *w = W + (size_t)i * ldw;
        for (int c = 0; c < 32; c++) acc[c] += xi * w[c];
    }
    for (int c = 0; c < 32; c++) y[c] = acc[c];
}

static void tile1x8(const f32 *x, int n_in, const f32 *W, int ldw, f32 *y) {
    f32 acc[8];
    for (int c = 0; c < 8; c++) acc[c] = y[c];
    for (int i = 0; i < n_in; i++) {
        const f32 xi = x[i], *w = W + (size_t)i * ldw;
        for (int c = 0; c < 8; c++) acc[c] += xi * w[c];
    }
    for (int c = 0; c < 8; c++) y[c] = acc[c];
}
#endif

/* row y += x W, columns [o, n_out) */
static void row_rest(const f32 *x, int n_in, const f32 *W, int ldw, int o, int n_out, f32 *restrict y) {
    for (int i = 0; i < n_in; i++) {
        const f32 xi = x[i], *restrict w = W + (size_t)i * ldw;
        for (int c = o; c < n_out; c++) y[c] += xi * w[c];
    }
}

static void gemm_acc(int R, const f32 *X, int ldx, int n_in, const f32 *W, int ldw, int n_out, f32 *Y, int ldy) {
    int r = 0;
    for (; r + 4 <= R; r += 4) rows4(X + (size_t)r * ldx, ldx, n_in, W, ldw, n_out, Y + (size_t)r * ldy, ldy);
    for (; r < R; r++) {
        const f32 *x = X + (size_t)r * ldx;
        f32 *y = Y + (size_t)r * ldy;
        int o = 0;
        for (; o + 32 <= n_out; o += 32) tile1x32(x, n_in, W + o, ldw, y + o);
        for (; o + 8 <= n_out; o += 8) tile1x8(x, n_in, W + o, ldw, y + o);
        if (o < n_out) row_rest(x, n_in, W, ldw, o, n_out, y);
    }
}

/* Y += X W over the blocks of W that are not all zero, n_rect rectangles (r0, r1, c0, c1): rows [r0, r1), columns
 * [c0, c1), each column's in increasing row order (the products skipped are exact zeros: the same sums) */
static void gemm_rects(int R, const f32 *X, int ldx, const f32 *W, int ldw, const i32 *rects, int n_rect, f32 *Y, int ldy) {
    for (int k = 0; k < n_rect; k++) {
        const i32 *q = rects + 4 * k;
        gemm_acc(R, X + q[0], ldx, q[1] - q[0], W + (size_t)q[0] * ldw + q[2], ldw, q[3] - q[2], Y + q[2], ldy);
    }
}

/* Y = b + X W (b may be NULL: zero) */
static void gemm(int R, const f32 *X, int ldx, int n_in, const f32 *W, int ldw, const f32 *b, int n_out, f32 *Y,
                 int ldy) {
    for (int r = 0; r < R; r++) {
        if (b) memcpy(Y + (size_t)r * ldy, b, sizeof(f32) * (size_t)n_out);
        else memset(Y + (size_t)r * ldy, 0, sizeof(f32) * (size_t)n_out);
    }
    gemm_acc(R, X, ldx, n_in, W, ldw, n_out, Y, ldy);
}

/* e^x within ~2 ulp, in a form compilers vectorise: e^x = 2^k e^r, k = round(x log2 e), |r| <= ln 2 / 2 (Cody-Waite
 * reduction), e^r by Cephes' expf polynomial, 2^k written into the exponent bits, k clamped to [-126, 127] (e^x for
 * x < -87.3 is returned as ~1e-38, for x > 88.7 as a finite number) */
static inline f32 exp_fast(f32 x) {
    const f32 k = (x * 1.44269504088896341f + 12582912.0f) - 12582912.0f; /* round to nearest: 1.5 * 2^23 */
    const f32 r = (x - k * 0.693359375f) - k * -2.12194440e-4f;
    f32 p = 1.9875691500e-4f;
    p = p * r + 1.3981999507e-3f;
    p = p * r + 8.3334519073e-3f;
    p = p * r + 4.1665795894e-2f;
    p = p * r + 1.6666665459e-1f;
    p = p * r + 5.0000001201e-1f;
    p = p * r * r + r + 1.0f;
    f32 kc = k < -126.0f ? -126.0f : k;
    kc = kc > 127.0f ? 127.0f : kc;
    union {
        i32 i;
        f32 f;
    } scale;
    scale.i = ((i32)kc + 127) << 23;
    return p * scale.f;
}

/* sum of x[0..n) in eight lanes (a fixed order), added pairwise */
static inline f32 sum8(const f32 *x, int n) {
    f32 s[8] = {0.0f, 0.0f, 0.0f, 0.0f, 0.0f, 0.0f, 0.0f, 0.0f};
    int i = 0;
    for (; i + 8 <= n; i += 8)
        for (int k = 0; k < 8; k++) s[k] += x[i + k];
    for (int k = 0; i < n; i++, k++) s[k] += x[i];
    return ((s[0] + s[4]) + (s[2] + s[6])) + ((s[1] + s[5]) + (s[3] + s[7]));
}

/* sum of (x - m)^2 over x[0..n), as sum8 */
static inline f32 sum8_sq(const f32 *x, int n, f32 m) {
    f32 s[8] = {0.0f, 0.0f, 0.0f, 0.0f, 0.0f, 0.0f, 0.0f, 0.0f};
    int i = 0;
    for (; i + 8 <= n; i += 8)
        for (int k = 0; k < 8; k++) {
            const f32 c = x[i + k] - m;
            s[k] += c * c;
        }
    for (int k = 0; i < n; i++, k++) {
        const f32 c = x[i] - m;
        s[k] += c * c;
    }
    return ((s[0] + s[4]) + (s[2] + s[6])) + ((s[1] + s[5]) + (s[3] + s[7]));
}

/* normalise features [first, first + n) of each of R rows with their own statistics (two passes); the norm's
 * parameters P: eps, weight[n_all], bias[n_all]. Rows go sixteen at a time through each pass, so that their
 * (latency-bound) reductions overlap */
static void norm_rows(int R, const f32 *X, int ldx, int n, const f32 *P, int n_all, int first, f32 *Y, int ldy) {
    const f32 *w = P + 1 + first, *b = P + 1 + n_all + first, eps = P[0], inv_n = 1.0f / (f32)n;
    f32 mean[16], rstd[16];
    for (int r0 = 0; r0 < R; r0 += 16) {
        const int nr = R - r0 < 16 ? R - r0 : 16;
        for (int r = 0; r < nr; r++) mean[r] = sum8(X + (size_t)(r0 + r) * ldx + first, n) * inv_n;
        for (int r = 0; r < nr; r++) rstd[r] = sum8_sq(X + (size_t)(r0 + r) * ldx + first, n, mean[r]) * inv_n + eps;
        for (int r = 0; r < nr; r++) rstd[r] = 1.0f / sqrtf(rstd[r]);
        for (int r = 0; r < nr; r++) {
            const f32 *x = X + (size_t)(r0 + r) * ldx + first, m = mean[r], q = rstd[r];
            f32 *y = Y + (size_t)(r0 + r) * ldy + first;
            for (int i = 0; i < n; i++) y[i] = (x[i] - m) * q * w[i] + b[i];
        }
    }
}

/* LayerNorm of each of R rows of n features */
static void layer_norm(int R, const f32 *X, int ldx, int n, const f32 *P, f32 *Y, int ldy) {
    norm_rows(R, X, ldx, n, P, n, 0, Y, ldy);
}

/* GroupNorm of each of R rows of n features in `groups` groups */
static void group_norm(int R, const f32 *X, int ldx, int n, int groups, const f32 *P, f32 *Y, int ldy) {
    const int c = n / groups;
    for (int g = 0; g < groups; g++) norm_rows(R, X, ldx, c, P, n, g * c, Y, ldy);
}

static void silu(f32 *x, size_t n) {
    for (size_t i = 0; i < n; i++) x[i] = x[i] / (1.0f + exp_fast(-x[i]));
}

/* GELU, tanh form: tanh(u) = 1 - 2 / (1 + e^(2u)) */
static void gelu_tanh(f32 *x, size_t n) {
    for (size_t i = 0; i < n; i++) {
        const f32 v = x[i], u = 0.7978845608028654f * (v + 0.044715f * v * v * v);
        x[i] = 0.5f * v * (2.0f - 2.0f / (1.0f + exp_fast(2.0f * u)));
    }
}

static void gelu_erf(f32 *x, size_t n) {
    for (size_t i = 0; i < n; i++) x[i] = 0.5f * x[i] * (1.0f + erff(x[i] * 0.7071067811865476f));
}

/* softmax of s[0..n) in place */
static void softmax(f32 *s, int n) {
    f32 mx = s[0];
    for (int j = 1; j < n; j++) mx = s[j] > mx ? s[j] : mx;
    for (int j = 0; j < n; j++) s[j] = exp_fast(s[j] - mx);
    double z = 0.0;
    for (int j = 0; j < n; j++) z += s[j];
    const f32 r = (f32)(1.0 / z);
    for (int j = 0; j < n; j++) s[j] *= r;
}

/* key slots are padded to a multiple of 8 (the matrix product's column tile) */
static int padded(int count) { return (count + 7) & ~7; }

/* out[0..dv) += sum_j softmax_j(q . k_j) v_j over j < count: two one-row matrix products. Keys transposed, Kt (hs,
 * ldk): column j is key j, ldk >= padded(count), the padding columns finite (their scores are ignored); values V
 * (count, ldv); scores: padded(count) floats */
static void attend(const f32 *q, int hs, const f32 *Kt, int ldk, int count, const f32 *V, int ldv, int dv, f32 *out,
                   f32 *scores) {
    gemm(1, q, hs, hs, Kt, ldk, NULL, padded(count), scores, 0);
    softmax(scores, count);
    gemm_acc(1, scores, count, count, V, ldv, dv, out, 0);
}

typedef struct {
    const f32 *W;
    const i32 *M;
    int d, maxw;
    f32 *z, *parts, *cur, *vec, *tmp; /* row buffers: rows x maxw floats each */
    f32 *scores;                      /* padded(L) + padded(n) floats */
} Net;

static const i32 *block_desc(const Net *net, int index) { return net->M + net->M[net->M[H_BLOCK_TABLE] + index]; }

static int qkv_width(const Net *net, const i32 *bd) { return bd[B_NH] * (2 * bd[B_HS] + net->d); }

/* rows h (R, d; ld d) -> per head [q / sqrt(hs), k, v W_o,h^T + b_o / nh] (qkv_width); returns the rows (row
 * stride *ld) in net->parts */
static const f32 *project_qkv(const Net *net, const i32 *bd, int R, const f32 *h, int *ld) {
    const f32 *W = net->W;
    const int d = net->d, F = qkv_width(net, bd);
    if (bd[B_TYPE] == 0) {
        gemm(R, h, d, d, W + bd[B_QKV_W], F, W + bd[B_QKV_B], F, net->parts, F);
        *ld = F;
        return net->parts;
    }
    const int d_h = bd[B_DH], S = bd[B_S], depth = bd[B_DEPTH];
    f32 *z = net->z, *parts = net->parts, *cur = net->cur;
    gemm(R, h, d, d, W + bd[B_IN_W], d_h, W + bd[B_IN_B], d_h, z, d_h);
    layer_norm(R, z, d_h, d_h, W + bd[B_IN_NORM], z, d_h);
    silu(z, (size_t)R * d_h);
    for (int r = 0; r < R; r++) memcpy(parts + (size_t)r * S, W + bd[B_Z_B], sizeof(f32) * (size_t)S);
    gemm_rects(R, z, d_h, W + bd[B_Z_W], S, net->M + bd[B_Z_RECTS], bd[B_Z_NRECT], parts, S); /* layer 1: block-diagonal */
    const i32 *layers = net->M + bd[B_LAYERS];
    int prev_w = 0;
    for (int l = 0; l < depth; l++) { /* layer l: its part of z W_z, plus the previous layer's output times W_l */
        const i32 *ld_ = layers + l * L_SIZE;
        const int w = ld_[L_WIDTH];
        f32 *part = parts + ld_[L_PART];
        if (l > 0) gemm_rects(R, cur, prev_w, W + ld_[L_W], w, net->M + ld_[L_RECTS], ld_[L_NRECT], part, S);
        group_norm(R, part, S, w, ld_[L_GROUPS], W + ld_[L_NORM], cur, w);
        silu(cur, (size_t)R * w);
        prev_w = w;
    }
    gemm_acc(R, cur, bd[B_DO], bd[B_DO], W + bd[B_OUT_W], F, F, parts + S - F, S);
    *ld = S;
    return parts + S - F;
}

/* rows x (R, d) += FFN(LN_3(x)) */
static void feed_forward(const Net *net, const i32 *bd, int R, f32 *x) {
    const f32 *W = net->W;
    const int d = net->d, hid = bd[B_HID];
    f32 *h = net->vec, *u = net->tmp;
    layer_norm(R, x, d, d, W + bd[B_LN3], h, d);
    gemm(R, h, d, d, W + bd[B_FC_W], hid, W + bd[B_FC_B], hid, u, hid);
    if (bd[B_ACT] == 0) silu(u, (size_t)R * hid);
    else gelu_tanh(u, (size_t)R * hid);
    gemm_acc(R, u, hid, hid, W + bd[B_PR_W], d, d, x, d);
    const f32 *b = W + bd[B_PR_B];
    for (int r = 0; r < R; r++)
        for (int i = 0; i < d; i++) x[(size_t)r * d + i] += b[i];
}

/* a decoder block's key/value cache for R teams: self-attention keys Kt (R, nh, hs, padded(L)) and projected values
 * VO (R, nh, L, d); the encoder output's keys CKt (R, nh, hs, padded(n)) and values CV (R, nh, n, hs) */
typedef struct {
    f32 *Kt, *VO, *CKt, *CV;
} Cache;

/* rows x (R, d) += W_o (attention of LN_2(x) to the encoder output) + b_o */
static void cross_attend(const Net *net, const i32 *bd, const Cache *c, int R, int n, f32 *x) {
    const f32 *W = net->W;
    const int nh = bd[B_NH], hs = bd[B_HS], d = net->d, da = nh * hs;
    f32 *xq = net->vec, *q = net->z, *y = net->cur, *o = net->tmp;
    layer_norm(R, x, d, d, W + bd[B_LN2], xq, d);
    gemm(R, xq, d, d, W + bd[B_CQ_W], da, W + bd[B_CQ_B], da, q, da); /* the 1/sqrt(hs) scale is folded in */
    memset(y, 0, sizeof(f32) * (size_t)R * da);
    for (int r = 0; r < R; r++)
        for (int hh = 0; hh < nh; hh++) {
            const size_t th = (size_t)r * nh + hh;
            attend(q + (size_t)r * da + hh * hs, hs, c->CKt + th * hs * padded(n), padded(n), n, c->CV + th * n * hs, hs,
                   hs, y + (size_t)r * da + hh * hs, net->scores);
        }
    gemm(R, y, da, da, W + bd[B_CO_W], d, W + bd[B_CO_B], d, o, d);
    for (size_t i = 0; i < (size_t)R * d; i++) x[i] += o[i];
}

/* decoder token t for R teams with input options prev (R) into h (R, d); reads cache slots < t of every decoder
 * block and writes slot t; rp: the agent parts of the token inputs (R, n, d) */
static void decode_token(const Net *net, int R, int t, const int *prev, const f32 *rp, Cache *caches, f32 *h) {
    const f32 *W = net->W;
    const i32 *M = net->M;
    const int d = net->d, n = M[H_N], L = M[H_L], n_enc = M[H_NENC], n_dec = M[H_NDEC];
    const i32 agent = M[M[H_TOK_TABLE] + 3 * t];
    const f32 *tp = W + M[H_TOK_POS] + (size_t)t * d;
    for (int r = 0; r < R; r++) {
        const f32 *e = W + M[H_OPT_EMB] + (size_t)prev[r] * d, *ra = rp + ((size_t)r * n + agent) * d;
        for (int k = 0; k < d; k++) h[(size_t)r * d + k] = e[k] + (tp[k] + ra[k]);
    }
    for (int b = 0; b < n_dec; b++) {
        const i32 *bd = block_desc(net, n_enc + b);
        const int nh = bd[B_NH], hs = bd[B_HS];
        const Cache *c = caches + b;
        int ld;
        layer_norm(R, h, d, d, W + bd[B_LN1], net->vec, d);
        const f32 *qkv = project_qkv(net, bd, R, net->vec, &ld);
        for (int r = 0; r < R; r++)
            for (int hh = 0; hh < nh; hh++) {
                const f32 *q = qkv + (size_t)r * ld + hh * (2 * hs + d), *k = q + hs, *vo = k + hs;
                const size_t th = (size_t)r * nh + hh;
                f32 *Kt = c->Kt + th * hs * padded(L), *VO = c->VO + th * L * d;
                for (int i = 0; i < hs; i++) Kt[(size_t)i * padded(L) + t] = k[i];
                memcpy(VO + (size_t)t * d, vo, sizeof(f32) * (size_t)d);
                attend(q, hs, Kt, padded(L), t + 1, VO, d, d, h + (size_t)r * d, net->scores);
            }
        cross_attend(net, bd, c, R, n, h);
        feed_forward(net, bd, R, h);
    }
}

/* encoder, value head and the decoder's per-decision inputs for R teams: values (R, n); rp (R, n, d): the agent parts
 * of the token inputs; every decoder block's encoder keys and values */
static void encode(const Net *net, int R, const f32 *obs, f32 *x, f32 *rep, f32 *values, f32 *rp, Cache *caches) {
    const f32 *W = net->W;
    const i32 *M = net->M;
    const int d = net->d, n = M[H_N], obs_dim = M[H_OBS], n_enc = M[H_NENC], n_dec = M[H_NDEC], E = R * n;
    /* encoder input: GELU(Linear(LayerNorm(obs))) + agent embedding, one row per agent of every team */
    layer_norm(E, obs, obs_dim, obs_dim, W + M[H_OBS_LN], net->vec, obs_dim);
    gemm(E, net->vec, obs_dim, obs_dim, W + M[H_OBS_W], d, W + M[H_OBS_B], d, x, d);
    gelu_erf(x, (size_t)E * d);
    for (int e = 0; e < E; e++) {
        const f32 *a = W + M[H_AGENT] + (size_t)(e % n) * d;
        for (int k = 0; k < d; k++) x[(size_t)e * d + k] += a[k];
    }
    /* encoder blocks: bidirectional attention over each team's n agents */
    for (int b = 0; b < n_enc; b++) {
        const i32 *bd = block_desc(net, b);
        const int nh = bd[B_NH], hs = bd[B_HS], stride = 2 * hs + d;
        int ld;
        layer_norm(E, x, d, d, W + bd[B_LN1], net->vec, d);
        const f32 *qkv = project_qkv(net, bd, E, net->vec, &ld);
        f32 *Kt = net->tmp, *VO = Kt + (size_t)hs * padded(n); /* one team's keys and values for one head */
        memset(Kt, 0, sizeof(f32) * (size_t)hs * padded(n));
        for (int r = 0; r < R; r++)
            for (int hh = 0; hh < nh; hh++) {
                const f32 *rows = qkv + (size_t)r * n * ld + hh * stride;
                for (int j = 0; j < n; j++) {
                    for (int i = 0; i < hs; i++) Kt[(size_t)i * padded(n) + j] = rows[(size_t)j * ld + hs + i];
                    memcpy(VO + (size_t)j * d, rows + (size_t)j * ld + 2 * hs, sizeof(f32) * (size_t)d);
                }
                for (int i = 0; i < n; i++)
                    attend(rows + (size_t)i * ld, hs, Kt, padded(n), n, VO, d, d, x + ((size_t)r * n + i) * d,
                           net->scores);
            }
        feed_forward(net, bd, E, x);
    }
    layer_norm(E, x, d, d, W + M[H_ENC_LNF], rep, d);
    /* value head: Linear, GELU, Linear(d, 1) */
    gemm(E, rep, d, d, W + M[H_VAL_W1], d, W + M[H_VAL_B1], d, net->vec, d);
    gelu_erf(net->vec, (size_t)E * d);
    gemm(E, net->vec, d, d, W + M[H_VAL_W2], 1, W + M[H_VAL_B2], 1, values, 1);
    /* agent part of the token inputs, the encoder output's keys and values for every decoder block */
    gemm(E, rep, d, d, W + M[H_REP_W], d, W + M[H_REP_B], d, rp, d);
    for (int b = 0; b < n_dec; b++) {
        const i32 *bd = block_desc(net, n_enc + b);
        const int nh = bd[B_NH], hs = bd[B_HS], da = nh * hs;
        f32 *kv = net->tmp;
        gemm(E, rep, d, d, W + bd[B_CKV_W], 2 * da, W + bd[B_CKV_B], 2 * da, kv, 2 * da);
        for (int r = 0; r < R; r++)
            for (int hh = 0; hh < nh; hh++) {
                const size_t th = (size_t)r * nh + hh;
                f32 *CKt = caches[b].CKt + th * hs * padded(n), *CV = caches[b].CV + th * n * hs;
                for (int j = 0; j < n; j++) {
                    const f32 *row = kv + ((size_t)r * n + j) * 2 * da;
                    for (int i = 0; i < hs; i++) CKt[(size_t)i * padded(n) + j] = row[hh * hs + i];
                    memcpy(CV + (size_t)j * hs, row + da + hh * hs, sizeof(f32) * (size_t)hs);
                }
            }
    }
}

/* the option of token t for one team from its logits (m), in place of masked ones MASKED_LOGIT; writes the choice
 * and its log-probability */
static void choose(f32 *logits, int m, const uint8_t *valid, const double *u, double *probs, int64_t *choice,
                   f32 *log_prob) {
    if (valid)
        for (int k = 0; k < m; k++)
            if (!valid[k]) logits[k] = MASKED_LOGIT;
    f32 mx = logits[0];
    for (int k = 1; k < m; k++) mx = logits[k] > mx ? logits[k] : mx;
    double z = 0.0;
    for (int k = 0; k < m; k++) {
        probs[k] = exp((double)(logits[k] - mx)); /* masked options: exactly 0 */
        z += probs[k];
    }
    const f32 lse = (f32)(mx + log(z));
    int best = 0;
    if (u) { /* inverse CDF: the first option whose cumulative probability exceeds u */
        const double target = *u * z;
        double cum = 0.0;
        best = -1;
        for (int k = 0; k < m; k++) {
            cum += probs[k];
            if (probs[k] > 0.0) {
                best = k; /* the last option with p > 0, should rounding leave cum <= target */
                if (cum > target) break;
            }
        }
        if (best < 0) best = 0;
    } else {
        for (int k = 1; k < m; k++)
            if (logits[k] > logits[best]) best = k;
    }
    *choice = best;
    *log_prob = logits[best] - lse;
}

/*
 * One joint decision for each of B teams, `block` teams at a time (<= 0: all together; 1: one team at a time, with
 * matrix-vector products; the results are the same).
 * obs (B, n, obs_dim); valid (B, L, m_max) bytes or NULL (all valid); uniform (B, L) in [0, 1) or NULL
 * (deterministic: each token's most likely option); outputs values (B, n), choices (B, L) within each token's
 * options, log_prob (B, L). redecode != 0 re-runs the decoder over the whole prefix for every token, as without a
 * cache (same results, for benchmarks). Returns 0, or -1 when memory runs out.
 */
int ma2dbt_decide(const f32 *W, const i32 *M, int B, const f32 *obs, const uint8_t *valid, const double *uniform,
                  f32 *values, int64_t *choices, f32 *log_prob, int redecode, int block) {
    const int d = M[H_D], n = M[H_N], obs_dim = M[H_OBS], L = M[H_L], m_max = M[H_MMAX];
    const int n_enc = M[H_NENC], n_dec = M[H_NDEC], maxw = M[H_MAXW], n_opt = M[H_NOPT];
    const i32 *tok = M + M[H_TOK_TABLE]; /* per token: agent, first head row, options */
    if (B <= 0) return 0;
    const int Rmax = block <= 0 || block > B ? B : block;
    const size_t E = (size_t)Rmax * n, rows = E + 8; /* + 8: an encoder head's padded keys fit in tmp */
    Net net = {W, M, d, maxw, NULL, NULL, NULL, NULL, NULL, NULL};
    size_t cache_floats = 0;
    for (int b = 0; b < n_dec; b++) {
        const i32 *bd = block_desc(&net, n_enc + b);
        cache_floats += (size_t)Rmax * bd[B_NH] * ((size_t)(padded(L) + L) * bd[B_HS] + (size_t)L * d +
                                                    (size_t)(padded(n) + n) * bd[B_HS]);
    }
    /* row buffers z, parts, cur, vec, tmp; encoder activations, representations, agent parts; h, logits, scores */
    const size_t total = 5 * rows * maxw + 3 * E * d + cache_floats + (size_t)Rmax * (d + m_max) + padded(L) + padded(n);
    f32 *mem = (f32 *)malloc(sizeof(f32) * total);
    Cache *caches = (Cache *)malloc(sizeof(Cache) * (size_t)(n_dec > 0 ? n_dec : 1));
    double *probs = (double *)malloc(sizeof(double) * (size_t)m_max);
    int *inputs = (int *)malloc(sizeof(int) * (size_t)Rmax * L);
    if (!mem || !caches || !probs || !inputs) {
        free(mem);
        free(caches);
        free(probs);
        free(inputs);
        return -1;
    }
    f32 *p = mem;
    net.z = p, p += rows * maxw;
    net.parts = p, p += rows * maxw;
    net.cur = p, p += rows * maxw;
    net.vec = p, p += rows * maxw;
    net.tmp = p, p += rows * maxw;
    f32 *x = p, *rep = x + E * d, *rp = rep + E * d, *h = rp + E * d, *logits = h + (size_t)Rmax * d;
    net.scores = logits + (size_t)Rmax * m_max;
    p = net.scores + padded(L) + padded(n);
    memset(p, 0, sizeof(f32) * cache_floats); /* the key caches' padding slots stay finite */
    for (int b = 0; b < n_dec; b++) {
        const i32 *bd = block_desc(&net, n_enc + b);
        const size_t heads = (size_t)Rmax * bd[B_NH], hs = (size_t)bd[B_HS];
        caches[b].Kt = p, p += heads * hs * padded(L);
        caches[b].VO = p, p += heads * L * d;
        caches[b].CKt = p, p += heads * hs * padded(n);
        caches[b].CV = p, p += heads * n * hs;
    }

    for (int b0 = 0; b0 < B; b0 += Rmax) {
        const int R = B - b0 < Rmax ? B - b0 : Rmax;
        encode(&net, R, obs + (size_t)b0 * n * obs_dim, x, rep, values + (size_t)b0 * n, rp, caches);
        /* the decoder, one token at a time for all R teams */
        for (int r = 0; r < R; r++) inputs[r] = M[H_START];
        for (int t = 0; t < L; t++) {
            if (redecode) /* without the cache's benefit: recompute the keys and values of the whole prefix */
                for (int s = 0; s < t; s++) decode_token(&net, R, s, inputs + (size_t)s * Rmax, rp, caches, h);
            decode_token(&net, R, t, inputs + (size_t)t * Rmax, rp, caches, h);
            layer_norm(R, h, d, d, W + M[H_DEC_LNF], net.vec, d);
            const int lo = tok[3 * t + 1], m = tok[3 * t + 2];
            gemm(R, net.vec, d, d, W + M[H_HEAD_W] + lo, n_opt, W + M[H_HEAD_B] + lo, m, logits, m);
            for (int r = 0; r < R; r++) {
                const size_t bt = (size_t)(b0 + r) * L + t;
                choose(logits + (size_t)r * m, m, valid ? valid + bt * m_max : NULL, uniform ? uniform + bt : NULL,
                       probs, choices + bt, log_prob + bt);
                if (t + 1 < L) inputs[(size_t)(t + 1) * Rmax + r] = lo + (int)choices[bt];
            }
        }
    }
    free(mem);
    free(caches);
    free(probs);
    free(inputs);
    return 0;
}
"""

# field names of the C enums, in order (tests check that they match the C source)
_HEADER = (
    "D N OBS L MMAX NENC NDEC START OBS_LN OBS_W OBS_B AGENT ENC_LNF VAL_W1 VAL_B1 VAL_W2 VAL_B2 "
    "OPT_EMB TOK_POS REP_W REP_B DEC_LNF HEAD_W HEAD_B NOPT TOK_TABLE BLOCK_TABLE MAXW"
).split()
_BLOCK = (
    "TYPE NH HS HID ACT LN1 LN2 LN3 QKV_W QKV_B CQ_W CQ_B CKV_W CKV_B CO_W CO_B FC_W FC_B PR_W PR_B "
    "DH IN_W IN_B IN_NORM Z_W Z_B S DEPTH OUT_W DO LAYERS Z_NRECT Z_RECTS"
).split()
_LAYER = "WIDTH GROUPS NORM W PART NRECT RECTS".split()

_VERSION = operator.attrgetter("_version")
_LIBRARY: ctypes.CDLL | None = None
_LOAD_TRIED = False


_TEAM_BLOCK = 32  # teams decoded together: their rows of every matrix product, and their caches, stay in L2
_FLAGS = ["-O3", "-std=c99", "-ffp-contract=off", "-fno-trapping-math", "-Wall", "-fPIC", "-shared"]


def _build(directory: pathlib.Path) -> pathlib.Path:
    """Compile ``_C_SOURCE`` into ``directory`` (once per source, compiler and flags) and return the library's path."""
    return _build_source(_C_SOURCE, "ma2dbt_decide", directory, _FLAGS)


def load_library() -> ctypes.CDLL | None:
    """The compiled decision function, built on first use; None (with one warning) when it cannot be built.

    :return: the loaded library, or None
    """
    global _LIBRARY, _LOAD_TRIED
    if _LOAD_TRIED:
        return _LIBRARY
    _LOAD_TRIED = True
    errors = []
    user = os.getuid() if hasattr(os, "getuid") else 0
    for directory in (_cache_dir(), pathlib.Path(tempfile.gettempdir()) / f"sb3_ma2dbt-{user}"):
        try:
            lib = ctypes.CDLL(str(_build(directory)))
        except (OSError, RuntimeError, subprocess.SubprocessError) as error:
            errors.append(f"{directory}: {error}")
            continue
        fn = lib.ma2dbt_decide
        fn.restype = ctypes.c_int
        fn.argtypes = [ctypes.c_void_p, ctypes.c_void_p, ctypes.c_int] + [ctypes.c_void_p] * 6 + [ctypes.c_int] * 2
        _LIBRARY = lib
        return lib
    warnings.warn(
        "sb3_ma2dbt: the compiled decision path could not be built, so the policy uses the (slower) torch path. "
        + "; ".join(errors),
        RuntimeWarning,
        stacklevel=2,
    )
    return None


class _Packer:
    """Collects float32 arrays into one buffer, returning each one's offset."""

    def __init__(self) -> None:
        self.parts: list[np.ndarray] = []
        self.size = 0

    def add(self, tensor: th.Tensor | np.ndarray) -> int:
        array = tensor.detach().cpu().numpy() if isinstance(tensor, th.Tensor) else np.asarray(tensor)
        array = np.ascontiguousarray(array, dtype=np.float32).reshape(-1)
        offset = self.size
        self.parts.append(array)
        self.size += array.size
        return offset

    def norm(self, module: nn.LayerNorm | nn.GroupNorm) -> int:
        if module.weight is None or module.bias is None:
            raise ValueError("the compiled path needs norms with affine parameters")
        return self.add(th.cat([module.weight.new_tensor([module.eps]), module.weight, module.bias]))

    def buffer(self) -> np.ndarray:
        return np.concatenate(self.parts) if self.parts else np.zeros(0, dtype=np.float32)


def _is_gelu(module: nn.Module, approximate: str) -> bool:
    return isinstance(module, nn.GELU) and module.approximate == approximate


_STRUCTURE = [0]  # bumped whenever any module registers a parameter or a submodule (attribute assignment included)
_HOOKS: list = []


def _structure_changed(*_args: object) -> None:
    _STRUCTURE[0] += 1


def _install_hooks() -> None:
    if not _HOOKS:
        _HOOKS.append(nn.modules.module.register_module_parameter_registration_hook(_structure_changed))
        _HOOKS.append(nn.modules.module.register_module_module_registration_hook(_structure_changed))


class FastDecision:
    """The compiled joint decision of one :class:`~sb3_ma2dbt.ma2dbt.policies.TeamTransformerPolicy`.

    Holds only numpy arrays and the policy's parameter list (no library handle), so the policy stays picklable and
    deep-copyable; the policy is passed to every call. See the module docstring for when the snapshot is refreshed.
    Listing a module's parameters costs ~0.2–0.6 ms, so the list is kept and listed again only when some module
    registered a parameter or a submodule since (torch's global registration hooks); comparing the kept
    parameters' addresses and versions costs ~20–40 µs per decision.
    """

    def __init__(self) -> None:
        _install_hooks()
        self._owner: weakref.ref | None = None  # the policy the kept parameter list belongs to
        self._structure = -1
        self._params: list[nn.Parameter] = []
        self._key: list[int] | None = None
        self._supported = False
        self._weights: np.ndarray | None = None
        self._meta: np.ndarray | None = None
        self._tables: dict[str, np.ndarray] = {}
        self._pointers = (0, 0)

    def __getstate__(self) -> dict:
        return {"snapshot": None}  # a copy repacks from its own parameters

    def __setstate__(self, state: dict) -> None:
        self.__init__()  # type: ignore[misc]

    def invalidate(self) -> None:
        """Forget the snapshot: the next decision repacks the parameters."""
        self._key = None

    def _parameters_key(self, policy: TeamTransformerPolicy) -> list[int]:
        if self._structure != _STRUCTURE[0] or self._owner is None or self._owner() is not policy:
            self._params = list(policy.parameters())
            self._owner = weakref.ref(policy)
            self._structure = _STRUCTURE[0]
            self._key = None
        return [*map(_VERSION, self._params), *map(th.Tensor.data_ptr, self._params)]

    def refresh(self, policy: TeamTransformerPolicy) -> bool:
        """Repack the parameters if any changed since the last snapshot (or there is none).

        :param policy: the policy
        :return: whether the compiled path can run this policy (CPU float32 parameters of the supported layers)
        """
        key = self._parameters_key(policy)
        if key != self._key:
            self._supported = all(p.device.type == "cpu" and p.dtype == th.float32 for p in self._params)
            self._weights = self._meta = None
            if self._supported:
                try:
                    with th.no_grad():
                        self._weights, self._meta = _pack(policy)
                except ValueError:  # a layer the C code does not implement (e.g. a replaced activation)
                    self._supported = False
            if self._supported:
                assert self._weights is not None and self._meta is not None
                self._pointers = (self._weights.ctypes.data, self._meta.ctypes.data)
                self._tables = {
                    "tok_env_index": policy.tok_env_index.cpu().numpy(),
                    "digits": policy.digits.cpu().numpy(),
                }
            self._key = key
        return self._supported

    def __call__(
        self,
        policy: TeamTransformerPolicy,
        obs: th.Tensor,
        deterministic: bool,
        action_masks: th.Tensor | None,
        redecode: bool = False,
        team_block: int | None = None,
    ) -> tuple[th.Tensor, th.Tensor, th.Tensor]:
        """:meth:`decide`, raising ``RuntimeError`` where the compiled path cannot run."""
        out = self.decide(policy, obs, deterministic, action_masks, redecode, team_block)
        if out is None:
            raise RuntimeError("the compiled decision path is not available for this policy")
        return out

    def decide(
        self,
        policy: TeamTransformerPolicy,
        obs: th.Tensor,
        deterministic: bool,
        action_masks: th.Tensor | None,
        redecode: bool = False,
        team_block: int | None = None,
    ) -> tuple[th.Tensor, th.Tensor, th.Tensor] | None:
        """One joint decision per observation, like ``policy.sample(obs, deterministic, action_masks)``.

        :param policy: the policy (its parameters are repacked first if they changed)
        :param obs: ``(B, n, obs_dim)`` on the CPU
        :param deterministic: each token's most likely option instead of sampling
        :param action_masks: ``(B, n * sum(nvec_agent))`` or None
        :param redecode: re-run the decoder over the whole prefix for every token instead of using the key/value
            cache (the same results, slower: for benchmarks)
        :param team_block: how many teams advance together through the decision (default ``_TEAM_BLOCK``; 1: one
            team at a time, with matrix-vector products; the results are the same, bit for bit)
        :return: flat env actions ``(B, n * d)`` (int64), values ``(B, n)``, per-token log_prob ``(B, L)``; None
            where the compiled path cannot run (no C compiler, parameters not CPU float32, an unsupported layer, MAT's
            ``norm="post"`` or ``cross_attention="mat"``: the caller falls back to torch)
        """
        lib = load_library()
        if lib is None or obs.device.type != "cpu" or not self.refresh(policy):
            return None
        batch, n_tokens = obs.shape[0], policy.n_tokens
        obs_np = np.ascontiguousarray(obs.detach().numpy(), dtype=np.float32)
        valid_ptr = uniform_ptr = None
        if action_masks is not None:
            valid = np.ascontiguousarray(policy.token_masks(action_masks, batch).numpy()).view(np.uint8)
            valid_ptr = valid.ctypes.data
        if not deterministic:
            uniform = th.rand(batch, n_tokens, dtype=th.float64).numpy()  # the decision's noise: one uniform per token
            uniform_ptr = uniform.ctypes.data
        values = np.empty((batch, policy.n_agents), dtype=np.float32)
        choices = np.empty((batch, n_tokens), dtype=np.int64)
        log_prob = np.empty((batch, n_tokens), dtype=np.float32)
        status = lib.ma2dbt_decide(
            *self._pointers,
            batch,
            obs_np.ctypes.data,
            valid_ptr,
            uniform_ptr,
            values.ctypes.data,
            choices.ctypes.data,
            log_prob.ctypes.data,
            int(redecode),
            _TEAM_BLOCK if team_block is None else int(team_block),
        )
        if status != 0:
            raise MemoryError("the compiled decision path ran out of memory")
        if policy.split_actions:
            actions = np.empty_like(choices)
            actions[:, self._tables["tok_env_index"]] = choices
        else:
            actions = self._tables["digits"][choices].reshape(batch, -1)
        return th.from_numpy(actions), th.from_numpy(values), th.from_numpy(log_prob)


def _rectangles(weight: th.Tensor, limit: int = 64) -> list[int]:
    """The blocks of a folded matrix that are not all zero, as rectangles ``r0, r1, c0, c1`` (flat).

    DExTra's group linear layers fold into block-diagonal matrices (rows permuted by the feature shuffle): about half
    of their products are exact zeros, which the C code skips. Runs of columns with the same zero pattern, then runs
    of nonzero rows in each, in increasing order (the order the products of a column are added in). Beyond ``limit``
    rectangles (scattered zeros) the whole matrix is one rectangle.

    :param weight: ``(n_in, n_out)``
    :param limit: most rectangles
    :return: ``4 * k`` ints
    """
    nonzero = (weight != 0).cpu().numpy()
    n_in, n_out = nonzero.shape
    starts = np.flatnonzero(np.r_[True, (nonzero[:, 1:] != nonzero[:, :-1]).any(axis=0)])
    rects: list[int] = []
    for c0, c1 in zip(starts, [*starts[1:], n_out]):
        edges = np.diff(np.r_[0, nonzero[:, c0].astype(np.int8), 0])
        for r0, r1 in zip(np.flatnonzero(edges == 1), np.flatnonzero(edges == -1)):
            rects += [int(r0), int(r1), int(c0), int(c1)]
    return rects if len(rects) <= 4 * limit else [0, n_in, 0, n_out]


def _block_descriptor(block: Block, packer: _Packer, layers: list[list[int]], rects: list[int], d: int) -> list[int]:
    """Fold and pack one block; DExTra layer descriptors are appended to ``layers``, their rectangles to ``rects``."""
    attn = block.attn
    nh, hs = attn.n_head, attn.d_attn // attn.n_head
    desc = dict.fromkeys(_BLOCK, 0)
    desc.update(TYPE=0 if block.dextra is None else 1, NH=nh, HS=hs, HID=block.mlp.c_fc.out_features)
    if block.mlp.act is F.silu:
        desc["ACT"] = 0
    elif getattr(block.mlp.act, "__name__", "") == "gelu_tanh":
        desc["ACT"] = 1
    else:
        raise ValueError(f"the compiled path has no FFN activation {block.mlp.act!r}")
    desc.update(LN1=packer.norm(block.ln_1), LN3=packer.norm(block.ln_3))
    desc.update(FC_W=packer.add(block.mlp.c_fc.weight.t()), FC_B=packer.add(block.mlp.c_fc.bias))
    desc.update(PR_W=packer.add(block.mlp.c_proj.weight.t()), PR_B=packer.add(block.mlp.c_proj.bias))
    if block.cross_attn is not None:
        cross, scale = block.cross_attn, hs**-0.5
        desc["LN2"] = packer.norm(block.ln_2)
        desc.update(CQ_W=packer.add(cross.q_proj.weight.t() * scale), CQ_B=packer.add(cross.q_proj.bias * scale))
        desc.update(CKV_W=packer.add(cross.kv_proj.weight.t()), CKV_B=packer.add(cross.kv_proj.bias))
        desc.update(CO_W=packer.add(cross.c_proj.weight.t()), CO_B=packer.add(cross.c_proj.bias))
    weight, bias = attn.step_projection()  # (F, d_in): per head [q / sqrt(hs), k, v W_o^T + b_o / nh]
    if block.dextra is None:
        desc.update(QKV_W=packer.add(weight.t()), QKV_B=packer.add(bias))
        return [desc[name] for name in _BLOCK]
    dextra = block.dextra
    sw = dextra.step_weights(weight, bias)
    layout = dextra.layout
    desc.update(DH=layout.d_hidden, DO=layout.d_out, S=int(sw.z_weight.shape[1]), DEPTH=layout.depth, LAYERS=len(layers))
    desc.update(IN_W=packer.add(sw.in_weight), IN_B=packer.add(dextra.in_proj.bias), IN_NORM=packer.norm(dextra.in_norm))
    desc.update(Z_W=packer.add(sw.z_weight), Z_B=packer.add(sw.z_bias), OUT_W=packer.add(sw.out_weight))
    z_rects = _rectangles(sw.z_weight)
    desc.update(Z_NRECT=len(z_rects) // 4, Z_RECTS=len(rects))
    rects += z_rects
    part = 0
    for i, (norm, width) in enumerate(zip(dextra.norms, layout.widths)):
        layer = dict.fromkeys(_LAYER, 0)
        layer.update(WIDTH=width, GROUPS=norm.num_groups, NORM=packer.norm(norm), PART=part)
        if i > 0:
            layer["W"] = packer.add(sw.layer_weights[i - 1])
            layer_rects = _rectangles(sw.layer_weights[i - 1])
            layer.update(NRECT=len(layer_rects) // 4, RECTS=len(rects))
            rects += layer_rects
        layers.append([layer[name] for name in _LAYER])
        part += width
    return [desc[name] for name in _BLOCK]


def _pack(policy: TeamTransformerPolicy) -> tuple[np.ndarray, np.ndarray]:
    """Fold and pack a policy's parameters into the float buffer and int table the C code reads."""
    cfg = policy.decoder.config
    if cfg.norm != "pre" or cfg.cross_attention != "standard" or policy.encoder.config.norm != "pre":
        # the C code implements pre-norm blocks with standard cross-attention only: MAT's options use torch
        raise ValueError(f"the compiled path has no norm={cfg.norm!r} / cross_attention={cfg.cross_attention!r}")
    ln, lin, act = policy.obs_embed
    v1, v_act, v2 = policy.value_head
    if not (isinstance(ln, nn.LayerNorm) and isinstance(lin, nn.Linear) and _is_gelu(act, "none") and _is_gelu(v_act, "none")):
        raise ValueError("the compiled path expects obs_embed = LayerNorm, Linear, GELU and value_head = Linear, GELU, Linear")
    p = _Packer()
    d, n, n_tokens = policy.d_model, policy.n_agents, policy.n_tokens
    head = dict.fromkeys(_HEADER, 0)
    head.update(D=d, N=n, OBS=policy.obs_dim, L=n_tokens, MMAX=policy.m_max, START=policy.start_index)
    head.update(NENC=len(policy.encoder.blocks), NDEC=len(policy.decoder.blocks), NOPT=policy.n_options)
    head.update(OBS_LN=p.norm(ln), OBS_W=p.add(lin.weight.t()), OBS_B=p.add(lin.bias), AGENT=p.add(policy.agent_embed))
    head.update(ENC_LNF=p.norm(policy.encoder.ln_f), DEC_LNF=p.norm(policy.decoder.ln_f))
    head.update(VAL_W1=p.add(v1.weight.t()), VAL_B1=p.add(v1.bias), VAL_W2=p.add(v2.weight.t()), VAL_B2=p.add(v2.bias))
    head.update(OPT_EMB=p.add(policy.option_embed.weight), TOK_POS=p.add(policy.token_pos_embed))
    head.update(REP_W=p.add(policy.rep_proj.weight.t()), REP_B=p.add(policy.rep_proj.bias))
    head.update(HEAD_W=p.add(policy.action_head.weight.t()), HEAD_B=p.add(policy.action_head.bias))
    layers: list[list[int]] = []
    rects: list[int] = []
    blocks = [_block_descriptor(b, p, layers, rects, d) for b in (*policy.encoder.blocks, *policy.decoder.blocks)]
    widths = [d, policy.obs_dim, n, n_tokens]
    for desc in blocks:
        f = dict(zip(_BLOCK, desc))
        widths += [f["NH"] * (2 * f["HS"] + d), 2 * f["NH"] * f["HS"], f["HID"], f["S"], f["DH"]]
    widths += [layer[0] for layer in layers]
    head["MAXW"] = max(widths)
    tok_lo = policy.tok_type_offset.cpu().numpy()
    tok_m = policy.type_sizes[policy.tok_type.cpu().numpy()]
    tok_table = np.stack([policy.tok_agent.cpu().numpy(), tok_lo, tok_m], axis=1).reshape(-1)
    head["TOK_TABLE"] = len(_HEADER)
    head["BLOCK_TABLE"] = len(_HEADER) + tok_table.size
    block_start = head["BLOCK_TABLE"] + len(blocks)
    layer_start = block_start + len(blocks) * len(_BLOCK)
    rect_start = layer_start + len(layers) * len(_LAYER)
    i_layers, i_rects, i_layer_rects = _BLOCK.index("LAYERS"), _BLOCK.index("Z_RECTS"), _LAYER.index("RECTS")
    for desc in blocks:
        if desc[0] == 1:
            desc[i_layers] = layer_start + desc[i_layers] * len(_LAYER)
            desc[i_rects] += rect_start
    for layer in layers:
        layer[i_layer_rects] += rect_start
    meta = np.concatenate(
        [
            np.array([head[name] for name in _HEADER], dtype=np.int64),
            tok_table.astype(np.int64),
            block_start + len(_BLOCK) * np.arange(len(blocks), dtype=np.int64),
            np.array(blocks, dtype=np.int64).reshape(-1),
            np.array(layers, dtype=np.int64).reshape(-1),
            np.array(rects, dtype=np.int64),
        ]
    )
    weights = p.buffer()
    if weights.size >= 2**31 or np.abs(meta).max() >= 2**31:
        raise ValueError("the network is too large for the compiled path's int32 offsets")
    return weights, meta.astype(np.int32)
