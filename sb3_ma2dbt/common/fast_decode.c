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
    H_TOK_TABLE, H_BLOCK_TABLE, H_MAXW, H_LOCAL, H_SIZE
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

/* out[0..dv) += sum_j softmax_j(q . k_j) v_j over first <= j < count: two one-row matrix products. Keys transposed,
 * Kt (hs, ldk): column j is key j, ldk >= padded(count), the padding columns finite (their scores are ignored);
 * values V (count, ldv); scores: padded(count) floats */
static void attend_from(const f32 *q, int hs, const f32 *Kt, int ldk, int first, int count, const f32 *V, int ldv,
                        int dv, f32 *out, f32 *scores) {
    gemm(1, q, hs, hs, Kt, ldk, NULL, padded(count), scores, 0);
    softmax(scores + first, count - first);
    gemm_acc(1, scores + first, count - first, count - first, V + (size_t)first * ldv, ldv, dv, out, 0);
}

static void attend(const f32 *q, int hs, const f32 *Kt, int ldk, int count, const f32 *V, int ldv, int dv, f32 *out,
                   f32 *scores) {
    attend_from(q, hs, Kt, ldk, 0, count, V, ldv, dv, out, scores);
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

/* rows x (R, d) += W_o (attention of LN_2(x) to the encoder output) + b_o; agent >= 0: to that agent's row only
 * (attention to one row is its value) */
static void cross_attend(const Net *net, const i32 *bd, const Cache *c, int R, int n, int agent, f32 *x) {
    const f32 *W = net->W;
    const int nh = bd[B_NH], hs = bd[B_HS], d = net->d, da = nh * hs;
    f32 *xq = net->vec, *q = net->z, *y = net->cur, *o = net->tmp;
    layer_norm(R, x, d, d, W + bd[B_LN2], xq, d);
    gemm(R, xq, d, d, W + bd[B_CQ_W], da, W + bd[B_CQ_B], da, q, da); /* the 1/sqrt(hs) scale is folded in */
    memset(y, 0, sizeof(f32) * (size_t)R * da);
    for (int r = 0; r < R; r++)
        for (int hh = 0; hh < nh; hh++) {
            const size_t th = (size_t)r * nh + hh;
            if (agent >= 0)
                memcpy(y + (size_t)r * da + hh * hs, c->CV + (th * n + agent) * hs, sizeof(f32) * (size_t)hs);
            else
                attend(q + (size_t)r * da + hh * hs, hs, c->CKt + th * hs * padded(n), padded(n), n, c->CV + th * n * hs,
                       hs, hs, y + (size_t)r * da + hh * hs, net->scores);
        }
    gemm(R, y, da, da, W + bd[B_CO_W], d, W + bd[B_CO_B], d, o, d);
    for (size_t i = 0; i < (size_t)R * d; i++) x[i] += o[i];
}

/* decoder token t for R teams with input options prev (R) into h (R, d); reads cache slots < t of every decoder
 * block and writes slot t; rp: the agent parts of the token inputs (R, n, d). M[H_LOCAL]: token t attends only to
 * its agent's tokens (the slots from its agent's first) and to its agent's encoder row */
static void decode_token(const Net *net, int R, int t, const int *prev, const f32 *rp, Cache *caches, f32 *h) {
    const f32 *W = net->W;
    const i32 *M = net->M;
    const int d = net->d, n = M[H_N], L = M[H_L], n_enc = M[H_NENC], n_dec = M[H_NDEC];
    const i32 *tok = M + M[H_TOK_TABLE];
    const i32 agent = tok[3 * t];
    int first = 0;
    if (M[H_LOCAL])
        for (first = t; first > 0 && tok[3 * (first - 1)] == agent;) first--;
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
                attend_from(q, hs, Kt, padded(L), first, t + 1, VO, d, d, h + (size_t)r * d, net->scores);
            }
        cross_attend(net, bd, c, R, n, M[H_LOCAL] ? agent : -1, h);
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
    /* encoder blocks: bidirectional attention over each team's n agents (M[H_LOCAL]: each agent to itself only,
     * whose attention output is its own value) */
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
                for (int i = 0; i < n; i++) {
                    f32 *out = x + ((size_t)r * n + i) * d;
                    if (M[H_LOCAL])
                        for (int k = 0; k < d; k++) out[k] += VO[(size_t)i * d + k];
                    else
                        attend(rows + (size_t)i * ld, hs, Kt, padded(n), n, VO, d, d, out, net->scores);
                }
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
                if (t + 1 < L) /* team_attention=False: an agent's first token starts from the start token */
                    inputs[(size_t)(t + 1) * Rmax + r] =
                        M[H_LOCAL] && tok[3 * (t + 1)] != tok[3 * t] ? M[H_START] : lo + (int)choices[bt];
            }
        }
    }
    free(mem);
    free(caches);
    free(probs);
    free(inputs);
    return 0;
}
