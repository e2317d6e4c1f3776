"""A compiled inference path for :meth:`TeamTransformerPolicy.sample`: one C call per joint decision.

Why. At rollout sizes (batch 1–16, width 64) eager PyTorch costs ~4–12 µs per small op, and a joint decision of
36 DeLighT tokens is ~36 × 50 ops plus an encoder of ~100 ops. Options measured side by side for that decision
(6 agents × sub-actions [5, 3, 3, 7, 4, 3], observation width 64, d_model 64, 1 block, batch 1, one thread; a
2-CPU machine at load ~4, which inflates every number ~2x): the torch path with the cache 57 ms (re-decoding 142 ms;
its encoder and value head alone 3.2 ms); the folded decoder step alone, 36 times, without heads or sampling:
eager 26 ms, ``torch.jit.script`` 16 ms, ``torch.compile`` (inductor) 51 ms after 24 s of compiling its first graph
and a recompilation per position (89 s for the 36), numpy 29 ms (~1–2.5 µs per numpy call, ~125 calls per token);
the eager heads and sampling alone 8 ms. The whole decision in C, as here: 1.2 ms. So the whole decision —
observation embedding, encoder, value head, incremental decoder with its key/value cache, output heads, action
masks and sampling — is one small C function (``_C_SOURCE``), compiled once with the system C compiler (``$CC``,
else ``cc``) into a cache folder (``$SB3_MA2DBT_CACHE``, else ``$XDG_CACHE_HOME/sb3_ma2dbt`` or
``~/.cache/sb3_ma2dbt``, else the temporary folder; 1–2 s, plain C99 with ``-O3``, no torch headers, no SIMD flags:
AVX2/FMA measured no faster) and called through ``ctypes``. Without a working compiler, :func:`load_library`
returns None, a warning is issued once and the policy keeps using the torch path.

The maths is that of the torch path (same folded rewrites as ``Decoder.step``, tests check 1e-5 against
``evaluate_actions``), with two implementation choices:

- sampling by inverse CDF: token t takes the first option whose cumulative probability (in double) exceeds U_t·Z,
  an exact draw from its (masked) distribution; masked options have probability exactly 0 and are never taken. The
  uniforms U (float64, one per token) of a whole decision are drawn from torch's global generator in one
  ``torch.rand`` call, so the same ``torch.manual_seed`` gives the same actions (different draws from the torch
  path's ``torch.multinomial``, same distribution);
- masked options get logit −1e8 as in the torch path; deterministic decoding takes the first most likely option.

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
(fields ``_BLOCK``) and the DExTra layer descriptors (fields ``_LAYER``). Matrices are stored row-major with inputs
as rows (``x @ W``); a norm is stored as ``[eps, weight, bias]``.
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

from sb3_ma2dbt.common.native import build as _build_source
from sb3_ma2dbt.common.native import cache_dir as _cache_dir
from sb3_ma2dbt.common.native import compiler as _compiler  # noqa: F401 - kept under its old name
from sb3_ma2dbt.common.transformer import Block

if TYPE_CHECKING:
    from sb3_ma2dbt.common.policies import TeamTransformerPolicy

__all__ = ["FastDecision", "load_library"]

_C_SOURCE = r"""
/* The whole joint decision of a TeamTransformerPolicy in one call: encoder, value head, incremental decoder with a
 * key/value cache, output heads, masks and sampling. Built and loaded by fast_decode.py (see its docstring for the
 * layout of the float buffer `W` and of the int table `M`, written there by `_Packer`). Float32 arithmetic like the
 * torch path, normalisation statistics and softmax sums in double. No state between calls. */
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
    B_OUT_W, B_DO, B_LAYERS, B_SIZE
};
/* fields of a DExTra layer descriptor */
enum { L_WIDTH, L_GROUPS, L_NORM, L_W, L_PART, L_SIZE };

#define MASKED_LOGIT (-1e8f)

/* y += x W, W row-major (n_in, ldw), columns [0, n_out); four input rows per pass over y */
static void matvec_acc(const f32 *x, int n_in, const f32 *W, int ldw, int n_out, f32 *restrict y) {
    int i = 0;
    for (; i + 4 <= n_in; i += 4) {
        const f32 x0 = x[i], x1 = x[i + 1], x2 = x[i + 2], x3 = x[i + 3];
        const f32 *restrict w0 = W + (size_t)i * ldw, *restrict w1 = w0 + ldw, *restrict w2 = w1 + ldw,
                            *restrict w3 = w2 + ldw;
        for (int o = 0; o < n_out; o++) y[o] += x0 * w0[o] + x1 * w1[o] + x2 * w2[o] + x3 * w3[o];
    }
    for (; i < n_in; i++) {
        const f32 xi = x[i], *restrict w = W + (size_t)i * ldw;
        for (int o = 0; o < n_out; o++) y[o] += xi * w[o];
    }
}

/* y = b + x W (b may be NULL) */
static void matvec(const f32 *x, int n_in, const f32 *W, int ldw, const f32 *b, int n_out, f32 *restrict y) {
    if (b) memcpy(y, b, sizeof(f32) * (size_t)n_out);
    else memset(y, 0, sizeof(f32) * (size_t)n_out);
    matvec_acc(x, n_in, W, ldw, n_out, y);
}

/* normalise n features with their own statistics; the norm's parameters at W[off]: eps, weight[n_all], bias[n_all],
 * of which features [first, first + n) are used */
static void norm_part(const f32 *x, int n, const f32 *P, int n_all, int first, f32 *y) {
    const double eps = P[0];
    const f32 *w = P + 1 + first, *b = P + 1 + n_all + first;
    double m = 0.0, v = 0.0;
    for (int i = 0; i < n; i++) m += x[i];
    m /= n;
    for (int i = 0; i < n; i++) {
        const double c = x[i] - m;
        v += c * c;
    }
    const double r = 1.0 / sqrt(v / n + eps);
    for (int i = 0; i < n; i++) y[i] = (f32)((x[i] - m) * r) * w[i] + b[i];
}

static void layer_norm(const f32 *x, int n, const f32 *P, f32 *y) { norm_part(x, n, P, n, 0, y); }

static void group_norm(const f32 *x, int n, int groups, const f32 *P, f32 *y) {
    const int c = n / groups;
    for (int g = 0; g < groups; g++) norm_part(x + g * c, c, P, n, g * c, y + g * c);
}

static void silu(f32 *x, int n) {
    for (int i = 0; i < n; i++) x[i] = x[i] / (1.0f + expf(-x[i]));
}

static void gelu_tanh(f32 *x, int n) {
    for (int i = 0; i < n; i++) {
        const f32 v = x[i];
        x[i] = 0.5f * v * (1.0f + tanhf(0.7978845608028654f * (v + 0.044715f * v * v * v)));
    }
}

static void gelu_erf(f32 *x, int n) {
    for (int i = 0; i < n; i++) x[i] = 0.5f * x[i] * (1.0f + erff(x[i] * 0.7071067811865476f));
}

/* softmax of s[0..n) in place */
static void softmax(f32 *s, int n) {
    f32 mx = s[0];
    for (int j = 1; j < n; j++) mx = s[j] > mx ? s[j] : mx;
    double z = 0.0;
    for (int j = 0; j < n; j++) {
        s[j] = expf(s[j] - mx);
        z += s[j];
    }
    const f32 r = (f32)(1.0 / z);
    for (int j = 0; j < n; j++) s[j] *= r;
}

typedef struct {
    const f32 *W;
    const i32 *M;
    int d;
} Net;

static const i32 *block_desc(const Net *net, int index) { return net->M + net->M[net->M[H_BLOCK_TABLE] + index]; }

static int qkv_width(const Net *net, const i32 *bd) { return bd[B_NH] * (2 * bd[B_HS] + net->d); }

/* h (d) -> per head [q / sqrt(hs), k, v W_o,h^T + b_o / nh] (qkv_width); scratch: 2 * maxw + S + d_h floats */
static void project_qkv(const Net *net, const i32 *bd, const f32 *h, f32 *qkv, f32 *scratch, int maxw) {
    const f32 *W = net->W;
    const int d = net->d, F = qkv_width(net, bd);
    if (bd[B_TYPE] == 0) {
        matvec(h, d, W + bd[B_QKV_W], F, W + bd[B_QKV_B], F, qkv);
        return;
    }
    const int d_h = bd[B_DH], S = bd[B_S], depth = bd[B_DEPTH];
    f32 *z = scratch, *parts = z + d_h, *cur = parts + S, *nxt = cur + maxw;
    matvec(h, d, W + bd[B_IN_W], d_h, W + bd[B_IN_B], d_h, z);
    layer_norm(z, d_h, W + bd[B_IN_NORM], z);
    silu(z, d_h);
    matvec(z, d_h, W + bd[B_Z_W], S, W + bd[B_Z_B], S, parts);
    const i32 *layers = net->M + bd[B_LAYERS];
    int prev_w = 0;
    for (int l = 0; l < depth; l++) {
        const i32 *ld = layers + l * L_SIZE;
        const int w = ld[L_WIDTH];
        memcpy(nxt, parts + ld[L_PART], sizeof(f32) * (size_t)w);
        if (l > 0) matvec_acc(cur, prev_w, W + ld[L_W], w, w, nxt);
        group_norm(nxt, w, ld[L_GROUPS], W + ld[L_NORM], cur);
        silu(cur, w);
        prev_w = w;
    }
    memcpy(qkv, parts + S - F, sizeof(f32) * (size_t)F);
    matvec_acc(cur, bd[B_DO], W + bd[B_OUT_W], F, F, qkv);
}

/* store token j's keys and projected values into the cache: slot j holds per head [k (hs), vo (d)] */
static void cache_store(const Net *net, const i32 *bd, const f32 *qkv, f32 *cache, int j) {
    const int nh = bd[B_NH], hs = bd[B_HS], d = net->d, stride = hs + d;
    for (int hh = 0; hh < nh; hh++)
        memcpy(cache + ((size_t)j * nh + hh) * stride, qkv + hh * (2 * hs + d) + hs, sizeof(f32) * (size_t)stride);
}

/* x += sum over heads of softmax(q k_j) vo_j, j < count; scores: count floats */
static void self_attend(const Net *net, const i32 *bd, const f32 *qkv, const f32 *cache, int count, f32 *x, f32 *scores) {
    const int nh = bd[B_NH], hs = bd[B_HS], d = net->d, stride = hs + d;
    for (int hh = 0; hh < nh; hh++) {
        const f32 *q = qkv + hh * (2 * hs + d);
        for (int j = 0; j < count; j++) {
            const f32 *k = cache + ((size_t)j * nh + hh) * stride;
            f32 s = 0.0f;
            for (int i = 0; i < hs; i++) s += q[i] * k[i];
            scores[j] = s;
        }
        softmax(scores, count);
        for (int j = 0; j < count; j++) {
            const f32 a = scores[j], *vo = cache + ((size_t)j * nh + hh) * stride + hs;
            for (int i = 0; i < d; i++) x[i] += a * vo[i];
        }
    }
}

/* x += W_o (attention of LN_2(x) to the encoder output) + b_o; kv: (n, 2 * d_attn) keys then values */
static void cross_attend(const Net *net, const i32 *bd, const f32 *kv, int n, f32 *x, f32 *scratch) {
    const f32 *W = net->W;
    const int nh = bd[B_NH], hs = bd[B_HS], d = net->d, da = nh * hs;
    f32 *xq = scratch, *q = xq + d, *y = q + da, *scores = y + da;
    layer_norm(x, d, W + bd[B_LN2], xq);
    matvec(xq, d, W + bd[B_CQ_W], da, W + bd[B_CQ_B], da, q);  /* the 1/sqrt(hs) scale is folded in */
    for (int hh = 0; hh < nh; hh++) {
        for (int j = 0; j < n; j++) {
            const f32 *k = kv + (size_t)j * 2 * da + hh * hs;
            f32 s = 0.0f;
            for (int i = 0; i < hs; i++) s += q[hh * hs + i] * k[i];
            scores[j] = s;
        }
        softmax(scores, n);
        for (int i = 0; i < hs; i++) y[hh * hs + i] = 0.0f;
        for (int j = 0; j < n; j++) {
            const f32 a = scores[j], *v = kv + (size_t)j * 2 * da + da + hh * hs;
            for (int i = 0; i < hs; i++) y[hh * hs + i] += a * v[i];
        }
    }
    f32 *o = scores + n;
    matvec(y, da, W + bd[B_CO_W], d, W + bd[B_CO_B], d, o);
    for (int i = 0; i < d; i++) x[i] += o[i];
}

/* x += FFN(LN_3(x)) */
static void feed_forward(const Net *net, const i32 *bd, f32 *x, f32 *scratch) {
    const f32 *W = net->W;
    const int d = net->d, hid = bd[B_HID];
    f32 *h = scratch, *u = h + d;
    layer_norm(x, d, W + bd[B_LN3], h);
    matvec(h, d, W + bd[B_FC_W], hid, W + bd[B_FC_B], hid, u);
    if (bd[B_ACT] == 0) silu(u, hid);
    else gelu_tanh(u, hid);
    matvec_acc(u, hid, W + bd[B_PR_W], d, d, x);
    const f32 *b = W + bd[B_PR_B];
    for (int i = 0; i < d; i++) x[i] += b[i];
}

/* decoder token t with input option `prev` into h (d floats); reads cache slots < t of every decoder block and
 * writes slot t; pos: the agent and position parts of the token inputs (L, d); ckv: each block's encoder keys/values */
static void decode_token(const Net *net, int t, int prev, const f32 *pos, f32 *cache, const f32 *ckv, f32 *h, f32 *vec,
                         f32 *qkv, f32 *scratch) {
    const f32 *W = net->W;
    const i32 *M = net->M;
    const int d = net->d, n = M[H_N], L = M[H_L], n_enc = M[H_NENC], n_dec = M[H_NDEC];
    const f32 *e = W + M[H_OPT_EMB] + (size_t)prev * d, *p = pos + (size_t)t * d;
    for (int k = 0; k < d; k++) h[k] = e[k] + p[k];
    for (int b = 0; b < n_dec; b++) {
        const i32 *bd = block_desc(net, n_enc + b);
        layer_norm(h, d, W + bd[B_LN1], vec);
        project_qkv(net, bd, vec, qkv, scratch, M[H_MAXW]);
        cache_store(net, bd, qkv, cache, t);
        self_attend(net, bd, qkv, cache, t + 1, h, scratch);
        cross_attend(net, bd, ckv, n, h, scratch);
        feed_forward(net, bd, h, scratch);
        cache += (size_t)L * bd[B_NH] * (bd[B_HS] + d);
        ckv += (size_t)n * 2 * bd[B_NH] * bd[B_HS];
    }
}

/* scratch floats a step needs */
static size_t scratch_size(const i32 *M) {
    const size_t w = (size_t)M[H_MAXW];
    return 8 * w + 64;
}

/*
 * One joint decision for each of B teams.
 * obs (B, n, obs_dim); valid (B, L, m_max) bytes or NULL (all valid); uniform (B, L) in [0, 1) or NULL
 * (deterministic: each token's most likely option); outputs values (B, n), choices (B, L) within each token's
 * options, log_prob (B, L). redecode != 0 re-runs the decoder over the whole prefix for every token, as without a
 * cache (same results, for benchmarks). Returns 0, or -1 when memory runs out.
 */
int ma2dbt_decide(const f32 *W, const i32 *M, int B, const f32 *obs, const uint8_t *valid, const double *uniform,
                  f32 *values, int64_t *choices, f32 *log_prob, int redecode) {
    Net net = {W, M, M[H_D]};
    const int d = M[H_D], n = M[H_N], obs_dim = M[H_OBS], L = M[H_L], m_max = M[H_MMAX];
    const int n_enc = M[H_NENC], n_dec = M[H_NDEC], maxw = M[H_MAXW];
    const i32 *tok = M + M[H_TOK_TABLE];  /* per token: agent, first head row, options */
    size_t cache_floats = 0, ckv_floats = 0;
    for (int b = 0; b < n_enc + n_dec; b++) {
        const i32 *bd = block_desc(&net, b);
        const size_t len = b < n_enc ? (size_t)n : (size_t)L;
        cache_floats += len * bd[B_NH] * (bd[B_HS] + d);
        if (b >= n_enc) ckv_floats += (size_t)n * 2 * bd[B_NH] * bd[B_HS];
    }
    const size_t qkv_all = (size_t)n * maxw;
    const size_t total = (size_t)n * d * 2 + (size_t)L * d + cache_floats + ckv_floats + qkv_all + 2 * (size_t)maxw +
                         scratch_size(M) + (size_t)m_max + (size_t)d * 4;
    f32 *mem = (f32 *)malloc(sizeof(f32) * total);
    double *probs = (double *)malloc(sizeof(double) * (size_t)m_max);
    int *inputs = (int *)malloc(sizeof(int) * (size_t)L);
    if (!mem || !probs || !inputs) {
        free(mem);
        free(probs);
        free(inputs);
        return -1;
    }
    f32 *x = mem, *rep = x + (size_t)n * d, *pos = rep + (size_t)n * d, *caches = pos + (size_t)L * d;
    f32 *ckv = caches + cache_floats, *qkv = ckv + ckv_floats, *vec = qkv + qkv_all;
    f32 *scratch = vec + 2 * (size_t)maxw, *logits = scratch + scratch_size(M), *tmp = logits + m_max;

    for (int bi = 0; bi < B; bi++) {
        /* encoder input: GELU(Linear(LayerNorm(obs))) + agent embedding */
        for (int i = 0; i < n; i++) {
            const f32 *o = obs + ((size_t)bi * n + i) * obs_dim;
            layer_norm(o, obs_dim, W + M[H_OBS_LN], vec);
            matvec(vec, obs_dim, W + M[H_OBS_W], d, W + M[H_OBS_B], d, x + (size_t)i * d);
            gelu_erf(x + (size_t)i * d, d);
            const f32 *a = W + M[H_AGENT] + (size_t)i * d;
            for (int k = 0; k < d; k++) x[(size_t)i * d + k] += a[k];
        }
        /* encoder blocks: bidirectional attention over the n agents */
        f32 *cache = caches;
        for (int b = 0; b < n_enc; b++) {
            const i32 *bd = block_desc(&net, b);
            const int F = qkv_width(&net, bd);
            for (int i = 0; i < n; i++) {
                layer_norm(x + (size_t)i * d, d, W + bd[B_LN1], vec);
                project_qkv(&net, bd, vec, qkv + (size_t)i * F, scratch, maxw);
                cache_store(&net, bd, qkv + (size_t)i * F, cache, i);
            }
            for (int i = 0; i < n; i++) {
                self_attend(&net, bd, qkv + (size_t)i * F, cache, n, x + (size_t)i * d, scratch);
                feed_forward(&net, bd, x + (size_t)i * d, scratch);
            }
            cache += (size_t)n * bd[B_NH] * (bd[B_HS] + d);
        }
        for (int i = 0; i < n; i++) {
            f32 *r = rep + (size_t)i * d;
            layer_norm(x + (size_t)i * d, d, W + M[H_ENC_LNF], r);
            /* value head: Linear, GELU, Linear(d, 1) */
            matvec(r, d, W + M[H_VAL_W1], d, W + M[H_VAL_B1], d, vec);
            gelu_erf(vec, d);
            matvec(vec, d, W + M[H_VAL_W2], 1, W + M[H_VAL_B2], 1, values + (size_t)bi * n + i);
            /* agent part of the token inputs, the encoder output's keys and values for every decoder block */
            matvec(r, d, W + M[H_REP_W], d, W + M[H_REP_B], d, x + (size_t)i * d);
        }
        for (int t = 0; t < L; t++) {
            const f32 *tp = W + M[H_TOK_POS] + (size_t)t * d, *ra = x + (size_t)tok[3 * t] * d;
            for (int k = 0; k < d; k++) pos[(size_t)t * d + k] = tp[k] + ra[k];
        }
        f32 *kv = ckv;
        for (int b = 0; b < n_dec; b++) {
            const i32 *bd = block_desc(&net, n_enc + b);
            const int da2 = 2 * bd[B_NH] * bd[B_HS];
            for (int j = 0; j < n; j++)
                matvec(rep + (size_t)j * d, d, W + bd[B_CKV_W], da2, W + bd[B_CKV_B], da2, kv + (size_t)j * da2);
            kv += (size_t)n * da2;
        }
        /* the decoder, one token at a time */
        int prev = M[H_START];
        for (int t = 0; t < L; t++) {
            f32 *h = tmp;
            if (redecode) /* without the cache's benefit: recompute the keys and values of the whole prefix */
                for (int s = 0; s < t; s++) decode_token(&net, s, inputs[s], pos, cache, ckv, h, vec, qkv, scratch);
            inputs[t] = prev;
            decode_token(&net, t, prev, pos, cache, ckv, h, vec, qkv, scratch);
            layer_norm(h, d, W + M[H_DEC_LNF], vec);
            const int lo = tok[3 * t + 1], m = tok[3 * t + 2], n_opt = M[H_NOPT];
            matvec(vec, d, W + M[H_HEAD_W] + lo, n_opt, W + M[H_HEAD_B] + lo, m, logits);
            const size_t row = ((size_t)bi * L + t) * m_max;
            if (valid)
                for (int k = 0; k < m; k++)
                    if (!valid[row + k]) logits[k] = MASKED_LOGIT;
            f32 mx = logits[0];
            for (int k = 1; k < m; k++) mx = logits[k] > mx ? logits[k] : mx;
            double z = 0.0;
            for (int k = 0; k < m; k++) {
                probs[k] = exp((double)(logits[k] - mx));  /* masked options: exactly 0 */
                z += probs[k];
            }
            const f32 lse = (f32)(mx + log(z));
            int best = 0;
            if (uniform) { /* inverse CDF: the first option whose cumulative probability exceeds u */
                const double target = uniform[(size_t)bi * L + t] * z;
                double cum = 0.0;
                best = -1;
                for (int k = 0; k < m; k++) {
                    cum += probs[k];
                    if (probs[k] > 0.0) {
                        best = k;  /* the last option with p > 0, should rounding leave cum <= target */
                        if (cum > target) break;
                    }
                }
                if (best < 0) best = 0;
            } else {
                for (int k = 1; k < m; k++)
                    if (logits[k] > logits[best]) best = k;
            }
            choices[(size_t)bi * L + t] = best;
            log_prob[(size_t)bi * L + t] = logits[best] - lse;
            prev = lo + best;
        }
    }
    free(mem);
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
    "DH IN_W IN_B IN_NORM Z_W Z_B S DEPTH OUT_W DO LAYERS"
).split()
_LAYER = "WIDTH GROUPS NORM W PART".split()

_VERSION = operator.attrgetter("_version")
_LIBRARY: ctypes.CDLL | None = None
_LOAD_TRIED = False


_FLAGS = ["-O3", "-std=c99", "-fPIC", "-shared"]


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
        fn.argtypes = [ctypes.c_void_p, ctypes.c_void_p, ctypes.c_int] + [ctypes.c_void_p] * 6 + [ctypes.c_int]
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
    """The compiled joint decision of one :class:`~sb3_ma2dbt.common.policies.TeamTransformerPolicy`.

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
    ) -> tuple[th.Tensor, th.Tensor, th.Tensor]:
        """:meth:`decide`, raising ``RuntimeError`` where the compiled path cannot run."""
        out = self.decide(policy, obs, deterministic, action_masks, redecode)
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
    ) -> tuple[th.Tensor, th.Tensor, th.Tensor] | None:
        """One joint decision per observation, like ``policy.sample(obs, deterministic, action_masks)``.

        :param policy: the policy (its parameters are repacked first if they changed)
        :param obs: ``(B, n, obs_dim)`` on the CPU
        :param deterministic: each token's most likely option instead of sampling
        :param action_masks: ``(B, n * sum(nvec_agent))`` or None
        :param redecode: re-run the decoder over the whole prefix for every token instead of using the key/value
            cache (the same results, slower: for benchmarks)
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
        )
        if status != 0:
            raise MemoryError("the compiled decision path ran out of memory")
        if policy.split_actions:
            actions = np.empty_like(choices)
            actions[:, self._tables["tok_env_index"]] = choices
        else:
            actions = self._tables["digits"][choices].reshape(batch, -1)
        return th.from_numpy(actions), th.from_numpy(values), th.from_numpy(log_prob)


def _block_descriptor(block: Block, packer: _Packer, layers: list[list[int]], d: int) -> list[int]:
    """Fold and pack one block; DExTra layer descriptors are appended to ``layers``."""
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
    part = 0
    for i, (norm, width) in enumerate(zip(dextra.norms, layout.widths)):
        layer = dict.fromkeys(_LAYER, 0)
        layer.update(WIDTH=width, GROUPS=norm.num_groups, NORM=packer.norm(norm), PART=part)
        if i > 0:
            layer["W"] = packer.add(sw.layer_weights[i - 1])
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
    blocks = [_block_descriptor(b, p, layers, d) for b in (*policy.encoder.blocks, *policy.decoder.blocks)]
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
    i_layers = _BLOCK.index("LAYERS")
    for desc in blocks:
        if desc[0] == 1:
            desc[i_layers] = layer_start + desc[i_layers] * len(_LAYER)
    meta = np.concatenate(
        [
            np.array([head[name] for name in _HEADER], dtype=np.int64),
            tok_table.astype(np.int64),
            block_start + len(_BLOCK) * np.arange(len(blocks), dtype=np.int64),
            np.array(blocks, dtype=np.int64).reshape(-1),
            np.array(layers, dtype=np.int64).reshape(-1),
        ]
    )
    weights = p.buffer()
    if weights.size >= 2**31 or np.abs(meta).max() >= 2**31:
        raise ValueError("the network is too large for the compiled path's int32 offsets")
    return weights, meta.astype(np.int32)
