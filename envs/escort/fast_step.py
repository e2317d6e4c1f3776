"""A compiled fast path for :meth:`envs.escort.env.EscortEnv.step`: the common path of a step in two C calls.

Why. A step of the numpy implementation is ~200 small numpy operations (~1.6 us each on a 2-core machine), so it
cannot go much below ~350 us whatever the vectorisation; the goal is 200 us (5,000 team-steps/s for 6 UAVs). Here
the whole step except the action checks and the random draws is plain C99 (``_C_SOURCE``), compiled once with the
system C compiler by :func:`envs.native.build` into the package's cache folder and called through
``ctypes``. Without a compiler :func:`load_library` returns None with one warning and the env uses numpy.

What runs where, per step (the numpy methods of the env named in brackets):

1. Python: the action checks (``_parse_actions``, unchanged), then the step's uniforms from the env's own
   ``np_random`` (``random(out=...)``: the same draws as the numpy path's ``random(size)``);
2. C, phase 0: flight and scan, jamming orders (``_decode_jamming``), the radar picture (``_radar_picture``,
   eqs. 7-10 with the same table interpolation as ``np.interp``), the safe streak, looks, tracks, fire and kills
   (``_looks_and_fire``) and the capture mask; it returns the number of captures ``e``;
3. Python: ``e`` Gaussian bearing noises from ``np_random`` (as the numpy path draws them);
4. C, phase 1: cross-location and knowledge (``_reconnaissance``, with ``_update_coverage``), then the bomber,
   success, metrics, reward, observations and action masks. When a radar joins the threat ranking it stops
   before the bomber; Python runs ``_update_ranking`` (numpy, rare) and C phase 2 finishes the step.

Equivalence. The C code performs the numpy path's floating-point operations in the same order, with numpy's ``mod``
and pairwise-summation rules, ``-ffp-contract=off`` (no fused multiply-adds) and the C library's ``sin``, ``cos``,
``atan2``, ``acos``, ``hypot``, ``log10``, ``exp`` and ``pow``, which numpy's float64 loops call too on x86-64
without AVX-512 (checked bit for bit on the development machine; numpy's SVML loops on AVX-512 may differ in the
last bit). The one sum whose order numpy does not pin is the ``einsum`` over the jammers of a radar (its inner loop
depends on strides and the SIMD build): C sums even and odd jammers in two lanes, as numpy 2.4 does on AVX2 for
up to seven jammers. On the development machine the two paths agree bit for bit in every trajectory of
``tests/test_escort_fast.py``; the tests still allow 1e-12 on float64 values (one float32 rounding on observations)
and require everything discrete to be equal. A last-bit difference could flip a random comparison only with a
probability of ~1e-16 per comparison.

State. The env's per-episode state arrays (``uav_pos``, ``alive``, ``track_streak``, the reconnaissance rings, ...)
are bound at ``reset`` to buffers owned by :class:`FastStep` and updated in place by C; scalars (``t``,
``point_safe``, ``bomber_phase``, ...) are copied back to the env after each step, and ``env._m`` becomes a live
view of C's counters (:class:`Counters`). Numpy code that rebinds an attribute (``_update_ranking``) is followed by
:meth:`FastStep.adopt`, which copies the new arrays into the buffers. So, in the compiled path, a state array read
from the env is a live view (copy it to keep a snapshot), and tests that edit the state must do it in place
(``env.uav_pos[:] = ...``, as the numpy path allows too).

Layout: C reads one int64 table ``P`` of addresses (named by ``_POINTERS``) whose ``KD``, ``KI``, ``S``, ``SD`` and
``M`` entries point at the double constants (``_KD``), int constants (``_KI``), int scalars (``_S``), double scalars
(``_SD``) and counters (``_M``); the C ``#define`` lines for all these names are generated from the Python tuples, so
the two sides cannot disagree.
"""

from __future__ import annotations

import ctypes
import os
import pathlib
import subprocess
import tempfile
import warnings
from collections.abc import Iterator, MutableMapping
from typing import TYPE_CHECKING

import numpy as np

from envs import native

if TYPE_CHECKING:
    from envs.escort.env import EscortEnv

__all__ = ["Counters", "FastStep", "load_library"]

# Names of the C tables' entries (each becomes a ``#define`` in the C source, in this order).
_KD = (
    "HALF INV_DIAG START_X START_Y REL_X REL_Y WAY_X WAY_Y NOISE INV_NOISE C_JAM G_T BW HALF_BW SIDE_K SAFE_PD "
    "SCAN_DEPTH COS_HALF RECON_Q CROSS_LO CROSS_HI FIRE_RANGE KILL_P RELOAD_S BOMBER_SPEED SAFE_TIME INV_TOP_SPEED "
    "INV_TOP_POWER JAM_RANGE INV_HOLD R_CLOSING R_HOLD R_RECON R_JAM R_SAFE R_LOSS R_SUCCESS COV_R COV_R2 COV_BIG "
    "COV_BB COV_SBIG COV_DISC COV_PI_BB_DISC TABLE_X0 TABLE_STEP DIAG TOP_SPEED JAM_POWER_MAX BAND_CAPS_F"
).split()
_KI = (
    "N R F K NSLOTS OBS_DIM TAIL NACT MASK_W HAS_RECON HAS_JAM PAPER COL_SCAN COL_JAM OFF_JAM SMOOTH CONFIRM "
    "BAND_CAPS MAX_CYCLES LEVEL_RECON TABLE_LEN STATE_DIM"
).split()
_S = (
    "T POINT_SAFE SAFE_STREAK MAX_STREAK PHASE ALL_ALIVE ANY_ALIVE ANY_JAM RELOADING AT_EDGE NRANK SUCCESS "
    "TERMINATED TRUNCATED KILLED NEWLY EVENTS"
).split()
_SD = ["REWARD", "JAM_SUM"]
#: the env's counters (``env._m``) kept by C, in ``_M`` order, then the float one in ``SD``
_M = (
    "recon_results results_used fixes fixes_cooperative blue_guided_fire jammed_radar_steps cooperative_jam_steps "
    "uav_losses success"
).split()
#: env attribute -> dtype: the state arrays C updates in place (bound to FastStep's buffers at reset)
_STATE = {
    "uav_pos": np.float64,
    "scan_dir": np.float64,
    "_scan_u": np.float64,
    "heading": np.int64,
    "speed": np.float64,
    "alive": np.bool_,
    "jam_target": np.int64,
    "jam_power": np.float64,
    "jam_band": np.int64,
    "jam_effective": np.bool_,
    "_jam_any_row": np.bool_,
    "fire_reload": np.float64,
    "bomber_pos": np.float64,
    "track_streak": np.int64,
    "tracked": np.bool_,
    "warned": np.bool_,
    "captured_now": np.bool_,
    "captures": np.int64,
    "_buf_pos": np.float64,
    "_buf_u": np.float64,
    "_buf_uav": np.int64,
    "_buf_used": np.bool_,
    "_buf_valid": np.bool_,
    "_buf_next": np.int64,
    "_fix_sum": np.float64,
    "_fix_count": np.int64,
    "estimate": np.float64,
    "located": np.bool_,
    "band_known": np.bool_,
    "ranked": np.bool_,
    "_rank_lookup": np.int64,
    "_slot_template": np.float64,
    "coverage": np.float64,
    "_est_to_point": np.float64,
    "jam_effect": np.float64,
    "pd_point": np.float64,
    "pd_bomber": np.float64,
    "_nearest": np.float64,
    "radar_pos": np.float64,
    "_band_ext": np.int64,
    "fire_pos": np.float64,
    "covers": np.bool_,
}
_CONST = ["SPEED_TABLE", "MOVE_TABLE", "ROT_TABLE", "JAM_POWERS", "SIGNAL_UNIT", "TABLE_DB", "TABLE_PD", "OFFSETS", "DIRS"]
_IO = ["KD", "KI", "S", "SD", "M", "ACT", "U", "NOISE_IN", "OBS", "MASK", "RANK"]
_SCRATCH = ["W_PD", "W_RT", "W_DT", "W_ACTIVE", "W_EV", "W_OBSP", "W_OBSU", "W_NFIX", "W_SX", "W_SY", "W_USED",
            "W_OK", "W_ROWX", "W_ROWY", "W_BIN", "W_VALID", "W_KILLED", "W_PER"]  # fmt: skip
_POINTERS = [name.upper().lstrip("_") for name in _STATE] + _CONST + _IO + _SCRATCH

_BODY = r"""
#include <math.h>
#include <stdint.h>
#include <string.h>

typedef int64_t i64;
typedef uint8_t u8;

#define NPY_PI 3.141592653589793238462643383279502884
#define DEG2RAD (NPY_PI / 180.0)
#define RAD2DEG (180.0 / NPY_PI)
#define HOVER 4
#define PHASE_HOLD 0
#define PHASE_INGRESS 1
#define PHASE_AT_POINT 2
#define PHASE_RELEASED 3
#define SLOT 11
#define OWN 10
#define PTR(type, name) ((type *)(intptr_t)P[P_##name])

/* np.mod for float64 (npy_divmod's remainder) */
static double np_mod(double a, double b) {
    double mod = fmod(a, b);
    if (!b) return mod;
    if (mod) {
        if ((b < 0) != (mod < 0)) mod += b;
    } else {
        mod = copysign(0.0, b);
    }
    return mod;
}

/* np.add.reduce of a contiguous float64 array (numpy's pairwise summation) */
static double pw_sum(const double *a, i64 n) {
    if (n < 8) {
        double res = -0.0;
        for (i64 i = 0; i < n; i++) res += a[i];
        return res;
    }
    if (n <= 128) {
        double r[8];
        i64 i;
        for (int j = 0; j < 8; j++) r[j] = a[j];
        for (i = 8; i < n - (n % 8); i += 8)
            for (int j = 0; j < 8; j++) r[j] += a[i + j];
        double res = ((r[0] + r[1]) + (r[2] + r[3])) + ((r[4] + r[5]) + (r[6] + r[7]));
        for (; i < n; i++) res += a[i];
        return res;
    }
    i64 n2 = n / 2;
    n2 -= n2 % 8;
    return pw_sum(a, n2) + pw_sum(a + n2, n - n2);
}

/* np.interp(x, xp, fp) on the table (xp increasing, nearly uniform from x0 in steps of `step`) */
static double interp(double x, const double *xp, const double *fp, i64 len, double x0, double step) {
    if (isnan(x)) return x;
    if (x > xp[len - 1]) return fp[len - 1];
    if (x < xp[0]) return fp[0];
    double g = (x - x0) / step;
    i64 j = g < 0.0 ? 0 : (g >= (double)(len - 1) ? len - 1 : (i64)g);
    while (j > 0 && xp[j] > x) j--;
    while (j < len - 1 && xp[j + 1] <= x) j++;
    if (j == len - 1 || xp[j] == x) return fp[j];
    const double slope = (fp[j + 1] - fp[j]) / (xp[j + 1] - xp[j]);
    double res = slope * (x - xp[j]) + fp[j];
    if (isnan(res)) {
        res = slope * (x - xp[j + 1]) + fp[j + 1];
        if (isnan(res) && fp[j] == fp[j + 1]) res = fp[j];
    }
    return res;
}

/* physics.antenna_gain (eq. 10) */
static double antenna_gain(double theta_deg, const double *KD, int smooth) {
    const double theta = fabs(np_mod(theta_deg + 180.0, 360.0) - 180.0);
    const double safe = theta >= 1e-12 ? theta : 1e-12;
    const double q = KD[KD_BW] / (safe <= 90.0 ? safe : 90.0);
    const double side = KD[KD_SIDE_K] * (q * q) * KD[KD_G_T];
    if (smooth) {
        const double z = theta / KD[KD_BW];
        const double main_lobe = KD[KD_G_T] * exp(-2.776 * (z * z));
        const double other = theta <= KD[KD_HALF_BW] ? 0.0 : side;
        return main_lobe >= other ? main_lobe : other;
    }
    return theta <= KD[KD_HALF_BW] ? KD[KD_G_T] : side;
}

/* physics.cross_locate_units for one pair; returns validity, writes the point */
static int cross_locate(const double *p1, const double *u1, const double *p2, const double *u2, double lo, double hi,
                        double *px, double *py) {
    const double ax = u1[0], ay = u1[1], bx = u2[0], by = u2[1];
    const double cross = ax * by - ay * bx;
    const double dot = ax * bx + ay * by;
    const double dx = p2[0] - p1[0], dy = p2[1] - p1[1];
    const double inv = 1.0 / (cross + (cross == 0.0 ? 1.0 : 0.0));
    const double s1 = (dx * by - dy * bx) * inv;
    const double s2 = (dx * ay - dy * ax) * inv;
    *px = p1[0] + s1 * ax;
    *py = p1[1] + s1 * ay;
    return dot <= lo && dot >= hi && s1 > 0.0 && s2 > 0.0 && cross != 0.0;
}

/* physics.disc_coverage_fraction(d, bomber range, release area radius) */
static double disc_coverage(double d, const double *KD) {
    const double r = KD[KD_COV_R], r2 = KD[KD_COV_R2], big = KD[KD_COV_BIG], bb = KD[KD_COV_BB];
    const double sd = d >= 1e-12 ? d : 1e-12;
    double c1 = (sd * sd + r2 - bb) / (2.0 * sd * r);
    c1 = c1 < -1.0 ? -1.0 : (c1 > 1.0 ? 1.0 : c1);
    double c2 = (sd * sd + bb - r2) / (2.0 * sd * KD[KD_COV_SBIG]);
    c2 = c2 < -1.0 ? -1.0 : (c2 > 1.0 ? 1.0 : c2);
    const double a1 = acos(c1), a2 = acos(c2);
    double prod = (-d + r + big) * (d + r - big) * (d - r + big) * (d + r + big);
    prod = prod >= 0.0 ? prod : 0.0;
    const double tri = 0.5 * sqrt(prod);
    const double lens = r2 * a1 + bb * a2 - tri;
    double out;
    if (d + r <= big) out = 1.0;
    else if (d >= big + r) out = 0.0;
    else if (d + big <= r) out = KD[KD_COV_PI_BB_DISC];
    else out = lens / KD[KD_COV_DISC];
    return out < 0.0 ? 0.0 : (out > 1.0 ? 1.0 : out);
}

/* a UAV's jam order: slot of the ranking, level (0 none), band (-2: the target's own, variant "reduced") */
static void decode_jam(const i64 *a, int paper, i64 *slot, i64 *level, i64 *band) {
    if (paper) {
        *slot = a[0];
        *level = a[1];
        *band = a[2];
    } else {
        const i64 code = a[0];
        *slot = code > 0 ? (code - 1) / 3 : -1; /* floor division: (-1) // 3 = -1 */
        *level = code > 0 ? (code - 1) % 3 + 1 : 0;
        *band = -2;
    }
}

/* flight, scan, jamming orders, radar picture, looks, fire, captures; returns the number of captures */
static i64 phase_flight_to_captures(const i64 *P) {
    const double *KD = PTR(const double, KD);
    const i64 *KI = PTR(const i64, KI);
    i64 *S = PTR(i64, S);
    i64 *M = PTR(i64, M);
    const int n = (int)KI[KI_N], r = (int)KI[KI_R], f = (int)KI[KI_F], na = (int)KI[KI_NACT], m = n + 2;
    const i64 *act = PTR(const i64, ACT);
    const double *u = PTR(const double, U);
    double *pos = PTR(double, UAV_POS), *scan_dir = PTR(double, SCAN_DIR), *scan_u = PTR(double, SCAN_U);
    double *speed = PTR(double, SPEED), *jam_power = PTR(double, JAM_POWER), *fire_reload = PTR(double, FIRE_RELOAD);
    double *jam_effect = PTR(double, JAM_EFFECT), *pd_point = PTR(double, PD_POINT), *pd_bomber = PTR(double, PD_BOMBER);
    const double *bomber = PTR(const double, BOMBER_POS), *radar_pos = PTR(const double, RADAR_POS);
    const double *fire_pos = PTR(const double, FIRE_POS);
    i64 *heading = PTR(i64, HEADING), *jam_target = PTR(i64, JAM_TARGET), *jam_band = PTR(i64, JAM_BAND);
    i64 *track = PTR(i64, TRACK_STREAK), *captures = PTR(i64, CAPTURES);
    const i64 *lookup = PTR(const i64, RANK_LOOKUP), *band_ext = PTR(const i64, BAND_EXT);
    u8 *alive = PTR(u8, ALIVE), *jam_eff = PTR(u8, JAM_EFFECTIVE), *jam_row = PTR(u8, JAM_ANY_ROW);
    u8 *tracked = PTR(u8, TRACKED), *warned = PTR(u8, WARNED), *captured = PTR(u8, CAPTURED_NOW);
    const double *speed_table = PTR(const double, SPEED_TABLE), *move_table = PTR(const double, MOVE_TABLE);
    const double *rot_table = PTR(const double, ROT_TABLE), *jam_powers = PTR(const double, JAM_POWERS);
    const double *signal_unit = PTR(const double, SIGNAL_UNIT);
    const double *table_db = PTR(const double, TABLE_DB), *table_pd = PTR(const double, TABLE_PD);
    double *pd = PTR(double, W_PD), *rt = PTR(double, W_RT), *dt = PTR(double, W_DT);
    i64 *active = PTR(i64, W_ACTIVE), *ev = PTR(i64, W_EV);
    u8 *valid = PTR(u8, W_VALID), *killed = PTR(u8, W_KILLED);
    const i64 table_len = KI[KI_TABLE_LEN];
    const double x0 = KD[KD_TABLE_X0], step = KD[KD_TABLE_STEP];
    int all_alive = (int)S[S_ALL_ALIVE];
    S[S_T] += 1;

    /* flight and scan */
    const double half = KD[KD_HALF];
    int at_edge = 0;
    for (int i = 0; i < n; i++) {
        const i64 dir = (all_alive || alive[i]) ? act[i * na] : HOVER, gear = act[i * na + 1];
        heading[i] = dir;
        speed[i] = speed_table[dir * 3 + gear];
        const double x = pos[2 * i] + move_table[(dir * 3 + gear) * 2];
        const double y = pos[2 * i + 1] + move_table[(dir * 3 + gear) * 2 + 1];
        pos[2 * i] = x;
        pos[2 * i + 1] = y;
        if (x >= half || y >= half || x <= -half || y <= -half) at_edge = 1;
    }
    if (at_edge)
        for (int i = 0; i < 2 * n; i++) pos[i] = pos[i] < -half ? -half : (pos[i] > half ? half : pos[i]);
    S[S_AT_EDGE] = at_edge;
    if (KI[KI_HAS_RECON]) {
        const int c = (int)KI[KI_COL_SCAN];
        for (int i = 0; i < n; i++) {
            const i64 rot = (all_alive || alive[i]) ? act[i * na + c] : 2;
            const double sd = np_mod(scan_dir[i] + rot_table[rot], 360.0);
            scan_dir[i] = sd;
            scan_u[2 * i] = sin(sd * DEG2RAD);
            scan_u[2 * i + 1] = cos(sd * DEG2RAD);
        }
    }

    /* jamming orders */
    if (KI[KI_HAS_JAM]) {
        const int c = (int)KI[KI_COL_JAM], paper = (int)KI[KI_PAPER];
        const i64 nslots = KI[KI_NSLOTS];
        int any_valid = 0, any_eff = 0;
        for (int i = 0; i < n; i++) {
            i64 slot, level, band;
            decode_jam(act + i * na + c, paper, &slot, &level, &band);
            const i64 look = lookup[slot < 0 ? slot + nslots + 1 : slot];
            valid[i] = level > 0 && look >= 0 && (all_alive || alive[i]);
            any_valid |= valid[i];
        }
        if (!any_valid) {
            for (int i = 0; i < n; i++) {
                jam_target[i] = -1;
                jam_power[i] = 0.0;
                jam_band[i] = -1;
                jam_row[i] = 0;
            }
            memset(jam_eff, 0, (size_t)n * r);
        } else {
            for (int i = 0; i < n; i++) {
                i64 slot, level, band;
                decode_jam(act + i * na + c, paper, &slot, &level, &band);
                const i64 target = valid[i] ? lookup[slot < 0 ? slot + nslots + 1 : slot] : -1;
                const i64 true_band = band_ext[target >= 0 ? target : r];
                if (band == -2) band = true_band;
                jam_target[i] = target;
                jam_power[i] = jam_powers[level] * (double)valid[i];
                jam_band[i] = band;
                const u8 e = valid[i] && band == true_band;
                for (int j = 0; j < r; j++) jam_eff[i * r + j] = e && target == j;
                jam_row[i] = e;
                any_eff |= e;
            }
        }
        S[S_ANY_JAM] = any_eff;
    }
    const int any_jam = (int)S[S_ANY_JAM];

    /* radar picture (eqs. 7-10): targets are the release point, the bomber, the UAVs */
    const double noise = KD[KD_NOISE];
    int n_active = 0;
    if (any_jam)
        for (int a = 0; a < n; a++)
            if (jam_power[a] * (double)jam_row[a] != 0.0) active[n_active++] = a;
    for (int i = 0; i < r; i++) {
        const double rx = radar_pos[2 * i], ry = radar_pos[2 * i + 1];
        for (int j = 0; j < m; j++) {
            const double tx = j == 0 ? KD[KD_REL_X] : (j == 1 ? bomber[0] : pos[2 * (j - 2)]);
            const double ty = j == 0 ? KD[KD_REL_Y] : (j == 1 ? bomber[1] : pos[2 * (j - 2) + 1]);
            const double dx = tx - rx, dy = ty - ry, h = hypot(dx, dy);
            rt[(i * m + j) * 2] = dx;
            rt[(i * m + j) * 2 + 1] = dy;
            dt[i * m + j] = h >= 1e-2 ? h : 1e-2;
        }
    }
    const int smooth = (int)KI[KI_SMOOTH];
    for (int i = 0; i < r; i++) {
        for (int j = 0; j < m; j++) {
            const int ij = i * m + j;
            const double d = dt[ij], d2 = d * d, signal = signal_unit[j] / (d2 * d2);
            double sjr;
            if (any_jam) {
                double acc0 = 0.0, acc1 = 0.0;
                for (int q = 0; q < n_active; q++) {
                    const int a = (int)active[q], ia = i * m + 2 + a;
                    const double dj = dt[ia];
                    double cs = (rt[2 * ij] * rt[2 * ia] + rt[2 * ij + 1] * rt[2 * ia + 1]) / (d * dj);
                    cs = cs < -1.0 ? -1.0 : (cs > 1.0 ? 1.0 : cs);
                    const double g = antenna_gain(acos(cs) * RAD2DEG, KD, smooth);
                    const double w = ((double)jam_eff[a * r + i] * (KD[KD_C_JAM] * jam_power[a])) / (dj * dj);
                    if (q & 1) acc1 += g * w;
                    else acc0 += g * w;
                }
                const double total = noise + (acc0 + acc1);
                sjr = signal / total;
                if (j == 0) jam_effect[i] = 1.0 - pow(noise / total, 0.25);
            } else {
                sjr = signal * KD[KD_INV_NOISE];
                if (j == 0) jam_effect[i] = 0.0;
            }
            pd[ij] = interp(10.0 * log10(sjr), table_db, table_pd, table_len, x0, step);
        }
    }
    int safe = 1;
    for (int i = 0; i < r; i++) {
        pd_point[i] = pd[i * m];
        pd_bomber[i] = pd[i * m + 1];
        if (pd_point[i] >= KD[KD_SAFE_PD]) safe = 0;
    }
    S[S_POINT_SAFE] = safe;
    S[S_SAFE_STREAK] = safe ? S[S_SAFE_STREAK] + 1 : 0;
    if (S[S_SAFE_STREAK] > S[S_MAX_STREAK]) S[S_MAX_STREAK] = S[S_SAFE_STREAK];

    /* looks, tracks, fire */
    const int rn = r * n;
    const i64 confirm = KI[KI_CONFIRM];
    for (int j = 0; j < n; j++) tracked[j] = warned[j] = 0;
    for (int i = 0; i < r; i++)
        for (int j = 0; j < n; j++) {
            int look = u[i * n + j] < pd[i * m + 2 + j];
            if (!all_alive) look = look && alive[j];
            if (any_jam) look = look && !jam_eff[j * r + i];
            const i64 t = (track[i * n + j] + 1) * look;
            track[i * n + j] = t;
            if (t >= confirm) tracked[j] = 1;
            if (look) warned[j] = 1;
        }
    if (S[S_RELOADING]) {
        int reloading = 0;
        for (int k = 0; k < f; k++) {
            const double v = fire_reload[k] - 1.0;
            fire_reload[k] = v >= 0.0 ? v : 0.0;
            if (fire_reload[k] != 0.0) reloading = 1;
        }
        S[S_RELOADING] = reloading;
    }
    int any_tracked = 0, n_killed = 0;
    for (int j = 0; j < n; j++) any_tracked |= tracked[j];
    if (f && any_tracked) {
        int any_shoot = 0;
        memset(killed, 0, (size_t)n);
        for (int k = 0; k < f; k++) {
            double best = INFINITY;
            int choice = 0, any_cand = 0;
            for (int j = 0; j < n; j++) {
                const double d = hypot(pos[2 * j] - fire_pos[2 * k], pos[2 * j + 1] - fire_pos[2 * k + 1]);
                if (tracked[j] && d <= KD[KD_FIRE_RANGE]) {
                    any_cand = 1;
                    if (d < best) {
                        best = d;
                        choice = j;
                    }
                }
            }
            if (fire_reload[k] <= 0.0 && any_cand) {
                any_shoot = 1;
                M[M_BLUE_GUIDED_FIRE] += 1;
                if (u[2 * rn + k] < KD[KD_KILL_P]) killed[choice] = 1;
                fire_reload[k] = KD[KD_RELOAD_S];
            }
        }
        if (any_shoot) {
            S[S_RELOADING] = 1;
            for (int j = 0; j < n; j++) n_killed += killed[j];
        }
        if (n_killed) {
            int all = 1, any = 0, any_row = 0;
            for (int j = 0; j < n; j++) {
                alive[j] = alive[j] && !killed[j];
                all &= alive[j];
                any |= alive[j];
            }
            for (int i = 0; i < r; i++)
                for (int j = 0; j < n; j++) track[i * n + j] *= alive[j];
            for (int j = 0; j < n; j++) {
                tracked[j] = tracked[j] && alive[j];
                for (int i = 0; i < r; i++) jam_eff[j * r + i] = jam_eff[j * r + i] && alive[j];
                jam_power[j] = jam_power[j] * (double)alive[j];
                if (!alive[j]) jam_target[j] = -1;
                jam_row[j] = jam_row[j] && alive[j];
                any_row |= jam_row[j];
            }
            S[S_ALL_ALIVE] = all_alive = all;
            S[S_ANY_ALIVE] = any;
            S[S_ANY_JAM] = any_row;
        }
    }
    S[S_KILLED] = n_killed;

    /* the capture mask (eqs. 1-6) */
    i64 e = 0;
    if (KI[KI_HAS_RECON]) {
        for (int j = 0; j < n; j++) captured[j] = 0;
        const double depth = KD[KD_SCAN_DEPTH], cos_half = KD[KD_COS_HALF], q = KD[KD_RECON_Q];
        for (int i = 0; i < r; i++)
            for (int j = 0; j < n; j++) {
                const int ij = i * m + 2 + j;
                const double d = dt[ij];
                const double along = rt[2 * ij] * scan_u[2 * j] + rt[2 * ij + 1] * scan_u[2 * j + 1];
                if (d <= depth && along <= -(cos_half * d) && u[rn + i * n + j] < q && (all_alive || alive[j])) {
                    ev[2 * e] = i;
                    ev[2 * e + 1] = j;
                    e++;
                    captured[j] = 1;
                    captures[i] += 1;
                }
            }
        M[M_RECON_RESULTS] += e;
    }
    S[S_EVENTS] = e;
    return e;
}

/* threat coverage of the ranked radars' estimates (EscortEnv._update_coverage) */
static void update_coverage(const i64 *P) {
    const double *KD = PTR(const double, KD);
    const i64 *KI = PTR(const i64, KI);
    const i64 *S = PTR(const i64, S);
    const int r = (int)KI[KI_R];
    const double *est = PTR(const double, ESTIMATE);
    double *coverage = PTR(double, COVERAGE), *to_point = PTR(double, EST_TO_POINT), *tpl = PTR(double, SLOT_TEMPLATE);
    const u8 *ranked = PTR(const u8, RANKED);
    const i64 *rank = PTR(const i64, RANK);
    for (int i = 0; i < r; i++) {
        const double d = hypot(est[2 * i] - KD[KD_REL_X], est[2 * i + 1] - KD[KD_REL_Y]);
        const double cov = disc_coverage(d, KD);
        coverage[i] = ranked[i] ? cov : 0.0;
        to_point[i] = d;
    }
    for (i64 s = 0; s < S[S_NRANK]; s++) tpl[s * SLOT + 9] = coverage[rank[s]];
}

/* cross-location and knowledge of the step's captures; returns the number of radars newly ranked (the ranking
 * itself is left to Python) */
static i64 reconnaissance(const i64 *P) {
    const double *KD = PTR(const double, KD);
    const i64 *KI = PTR(const i64, KI);
    i64 *S = PTR(i64, S);
    i64 *M = PTR(i64, M);
    const int n = (int)KI[KI_N], r = (int)KI[KI_R], K = (int)KI[KI_K], m = n + 2;
    const i64 e = S[S_EVENTS];
    const double *pos = PTR(const double, UAV_POS), *rt = PTR(const double, W_RT), *noise = PTR(const double, NOISE_IN);
    double *buf_pos = PTR(double, BUF_POS), *buf_u = PTR(double, BUF_U), *fix_sum = PTR(double, FIX_SUM);
    double *est = PTR(double, ESTIMATE);
    i64 *buf_uav = PTR(i64, BUF_UAV), *buf_next = PTR(i64, BUF_NEXT), *fix_count = PTR(i64, FIX_COUNT);
    const i64 *captures = PTR(const i64, CAPTURES), *ev = PTR(const i64, W_EV);
    u8 *buf_used = PTR(u8, BUF_USED), *buf_valid = PTR(u8, BUF_VALID), *located = PTR(u8, LOCATED);
    u8 *band_known = PTR(u8, BAND_KNOWN);
    const u8 *ranked = PTR(const u8, RANKED);
    double *obs_p = PTR(double, W_OBSP), *obs_u = PTR(double, W_OBSU), *sx = PTR(double, W_SX), *sy = PTR(double, W_SY);
    double *rowx = PTR(double, W_ROWX), *rowy = PTR(double, W_ROWY), *bin = PTR(double, W_BIN);
    i64 *nfix = PTR(i64, W_NFIX);
    u8 *used = PTR(u8, W_USED), *ok = PTR(u8, W_OK);
    const double lo = KD[KD_CROSS_LO], hi = KD[KD_CROSS_HI];

    for (i64 k = 0; k < e; k++) {
        const i64 i = ev[2 * k], j = ev[2 * k + 1], ij = i * m + 2 + j;
        obs_p[2 * k] = pos[2 * j];
        obs_p[2 * k + 1] = pos[2 * j + 1];
        const double b = atan2(-rt[2 * ij], -rt[2 * ij + 1]) + noise[k];
        obs_u[2 * k] = sin(b);
        obs_u[2 * k + 1] = cos(b);
    }
    /* new results against the stored ones of the same radar */
    i64 coop = 0;
    for (i64 k = 0; k < e; k++) {
        const i64 i = ev[2 * k];
        i64 count = 0;
        for (int s = 0; s < K; s++) {
            double px, py;
            const i64 is = i * K + s;
            const int v = cross_locate(obs_p + 2 * k, obs_u + 2 * k, buf_pos + 2 * is, buf_u + 2 * is, lo, hi, &px, &py)
                          && buf_valid[is];
            ok[k * K + s] = v;
            rowx[s] = v ? px : 0.0;
            rowy[s] = v ? py : 0.0;
            if (v) {
                count++;
                if (buf_uav[is] != ev[2 * k + 1]) coop++;
            }
        }
        nfix[k] = count;
        sx[k] = pw_sum(rowx, K);
        sy[k] = pw_sum(rowy, K);
        used[k] = count > 0;
    }
    /* new results against each other (same radar, each pair once) */
    if (e > 1) {
        int any_same = 0;
        for (i64 k = 0; k < e && !any_same; k++)
            for (i64 l = k + 1; l < e; l++)
                if (ev[2 * k] == ev[2 * l]) {
                    any_same = 1;
                    break;
                }
        if (any_same) {
            for (i64 k = 0; k < e; k++) {
                i64 count = 0;
                for (i64 l = 0; l < e; l++) {
                    double px, py;
                    const double *pk = obs_p + 2 * k, *uk = obs_u + 2 * k, *pl = obs_p + 2 * l, *ul = obs_u + 2 * l;
                    const int v = l > k && ev[2 * k] == ev[2 * l] && cross_locate(pk, uk, pl, ul, lo, hi, &px, &py);
                    rowx[l] = v ? px : 0.0;
                    rowy[l] = v ? py : 0.0;
                    if (v) {
                        count++;
                        if (ev[2 * k + 1] != ev[2 * l + 1]) coop++;
                        used[k] = 1;
                        used[l] = 1;
                    }
                }
                nfix[k] += count;
                sx[k] = sx[k] + pw_sum(rowx, e);
                sy[k] = sy[k] + pw_sum(rowy, e);
            }
        }
    }
    i64 total = 0;
    for (i64 k = 0; k < e; k++) total += nfix[k];
    if (total) {
        for (int i = 0; i < r; i++) bin[i] = bin[r + i] = bin[2 * r + i] = 0.0;
        for (i64 k = 0; k < e; k++) {
            const i64 i = ev[2 * k];
            bin[i] += (double)nfix[k];
            bin[r + i] += sx[k];
            bin[2 * r + i] += sy[k];
        }
        for (int i = 0; i < r; i++) {
            fix_count[i] += (i64)bin[i];
            fix_sum[2 * i] += bin[r + i];
            fix_sum[2 * i + 1] += bin[2 * r + i];
        }
        M[M_FIXES] += total;
        M[M_FIXES_COOPERATIVE] += coop;
        /* stored results used for the first time (counted once however many new results they pair with) */
        for (i64 k = 0; k < e; k++) {
            const i64 i = ev[2 * k];
            for (int s = 0; s < K; s++)
                if (ok[k * K + s] && !buf_used[i * K + s]) {
                    buf_used[i * K + s] = 1;
                    M[M_RESULTS_USED] += 1;
                }
        }
        for (i64 k = 0; k < e; k++) M[M_RESULTS_USED] += used[k];
    }
    /* store the new results in each radar's ring */
    for (i64 k = 0; k < e; k++) {
        const i64 i = ev[2 * k], is = i * K + buf_next[i] % K;
        buf_pos[2 * is] = obs_p[2 * k];
        buf_pos[2 * is + 1] = obs_p[2 * k + 1];
        buf_u[2 * is] = obs_u[2 * k];
        buf_u[2 * is + 1] = obs_u[2 * k + 1];
        buf_uav[is] = ev[2 * k + 1];
        buf_used[is] = used[k];
        buf_valid[is] = 1;
        buf_next[i] += 1;
    }
    /* knowledge */
    if (total) {
        const double half = KD[KD_HALF];
        for (int i = 0; i < r; i++) {
            const int fixed = fix_count[i] > 0;
            if (fixed) {
                const double c = (double)(fix_count[i] > 1 ? fix_count[i] : 1);
                for (int k = 0; k < 2; k++) {
                    const double v = fix_sum[2 * i + k] / c;
                    est[2 * i + k] = v < -half ? -half : (v > half ? half : v);
                }
            } else {
                est[2 * i] = est[2 * i + 1] = 0.0;
            }
            located[i] = fixed;
        }
    }
    i64 newly = 0;
    int any_ranked = 0;
    for (int i = 0; i < r; i++) {
        band_known[i] = captures[i] >= KI[KI_BAND_CAPS];
        newly += located[i] && band_known[i] && !ranked[i];
        any_ranked |= ranked[i];
    }
    if (!newly && total && any_ranked) update_coverage(P);
    return newly;
}

/* bomber, success, metrics, reward, observations and masks */
static void phase_finish(const i64 *P) {
    const double *KD = PTR(const double, KD);
    const i64 *KI = PTR(const i64, KI);
    i64 *S = PTR(i64, S);
    i64 *M = PTR(i64, M);
    double *SD = PTR(double, SD);
    const int n = (int)KI[KI_N], r = (int)KI[KI_R], m = n + 2;
    const double *pos = PTR(const double, UAV_POS), *scan_u = PTR(const double, SCAN_U), *dt = PTR(const double, W_DT);
    const double *speed = PTR(const double, SPEED), *jam_power = PTR(const double, JAM_POWER);
    const double *jam_effect = PTR(const double, JAM_EFFECT), *est = PTR(const double, ESTIMATE);
    const double *tpl = PTR(const double, SLOT_TEMPLATE), *dirs = PTR(const double, DIRS);
    double *bomber = PTR(double, BOMBER_POS), *nearest = PTR(double, NEAREST);
    double *rowx = PTR(double, W_ROWX), *per = PTR(double, W_PER);
    const i64 *heading = PTR(const i64, HEADING), *jam_target = PTR(const i64, JAM_TARGET);
    const i64 *rank = PTR(const i64, RANK), *offsets = PTR(const i64, OFFSETS);
    const u8 *alive = PTR(const u8, ALIVE), *warned = PTR(const u8, WARNED), *captured = PTR(const u8, CAPTURED_NOW);
    const u8 *jam_eff = PTR(const u8, JAM_EFFECTIVE), *covers = PTR(const u8, COVERS), *ranked = PTR(const u8, RANKED);
    float *obs = PTR(float, OBS);
    int8_t *mask = PTR(int8_t, MASK);
    const int point_safe = (int)S[S_POINT_SAFE], all_alive = (int)S[S_ALL_ALIVE], any_jam = (int)S[S_ANY_JAM];
    const i64 n_killed = S[S_KILLED], k_rank = S[S_NRANK];

    /* bomber */
    i64 phase = S[S_PHASE];
    if (phase != PHASE_RELEASED) {
        const double gx = point_safe ? KD[KD_REL_X] : KD[KD_WAY_X], gy = point_safe ? KD[KD_REL_Y] : KD[KD_WAY_Y];
        const double dx = gx - bomber[0], dy = gy - bomber[1], dist = hypot(dx, dy), step = KD[KD_BOMBER_SPEED];
        if (dist <= step) {
            bomber[0] = gx;
            bomber[1] = gy;
        } else {
            const double scale = step / dist;
            bomber[0] = bomber[0] + dx * scale;
            bomber[1] = bomber[1] + dy * scale;
        }
        phase = (point_safe && dist <= step) ? PHASE_AT_POINT : (point_safe ? PHASE_INGRESS : PHASE_HOLD);
    }
    int success = 0;
    if (KI[KI_LEVEL_RECON]) {
        success = 1;
        for (int i = 0; i < r; i++)
            if (covers[i] && !ranked[i]) success = 0;
    } else if (phase == PHASE_AT_POINT && (double)S[S_SAFE_STREAK] >= KD[KD_SAFE_TIME]) {
        phase = PHASE_RELEASED;
        success = 1;
    }
    S[S_PHASE] = phase;
    S[S_SUCCESS] = success;

    /* metrics and reward */
    double reward = 0.0;
    if (any_jam) {
        SD[SD_JAM_SUM] += pw_sum(jam_effect, r) / (double)r;
        for (int i = 0; i < r; i++) {
            int count = 0;
            for (int j = 0; j < n; j++) count += jam_eff[j * r + i];
            M[M_JAMMED_RADAR_STEPS] += count > 0;
            M[M_COOPERATIVE_JAM_STEPS] += count >= 2;
        }
        int c = 0;
        for (int i = 0; i < r; i++)
            if (covers[i]) rowx[c++] = jam_effect[i];
        reward += KD[KD_R_JAM] * pw_sum(rowx, c);
    }
    M[M_UAV_LOSSES] += n_killed;
    M[M_SUCCESS] = success;
    const double dj = KD[KD_JAM_RANGE];
    for (int j = 0; j < n; j++) {
        double near = dt[2 + j];
        for (int i = 1; i < r; i++)
            if (dt[i * m + 2 + j] < near) near = dt[i * m + 2 + j];
        const double gain = nearest[j] - near;
        const double closing = KD[KD_R_CLOSING] * (gain >= 0.0 ? gain : 0.0);
        const double h = near * KD[KD_INV_HOLD];
        const double hold = KD[KD_R_HOLD] * (h <= 1.0 ? h : 1.0);
        per[j] = near > dj ? closing : hold;
        if (!all_alive) per[j] = per[j] * (double)alive[j];
        nearest[j] = near;
    }
    reward += pw_sum(per, n);
    reward += KD[KD_R_RECON] * (double)S[S_NEWLY];
    if (point_safe) reward += KD[KD_R_SAFE];
    reward -= KD[KD_R_LOSS] * (double)n_killed;
    if (success) reward += KD[KD_R_SUCCESS];
    SD[SD_REWARD] = reward;
    const int terminated = success || !S[S_ANY_ALIVE];
    S[S_TERMINATED] = terminated;
    S[S_TRUNCATED] = !terminated && S[S_T] >= KI[KI_MAX_CYCLES];

    /* observations */
    const int od = (int)KI[KI_OBS_DIM], c = (int)KI[KI_TAIL];
    const double inv = KD[KD_INV_DIAG];
    int show_jam = any_jam;
    for (int j = 0; j < n; j++) show_jam |= jam_power[j] != 0.0;
    memset(obs, 0, sizeof(float) * (size_t)n * od);
    const double streak = (double)S[S_SAFE_STREAK] / KD[KD_SAFE_TIME];
    const double elapsed = (double)S[S_T] / (double)KI[KI_MAX_CYCLES];
    for (int j = 0; j < n; j++) {
        if (!alive[j]) continue;
        float *o = obs + (size_t)j * od;
        const double px = pos[2 * j], py = pos[2 * j + 1];
        o[0] = (float)((px - KD[KD_START_X]) * inv);
        o[1] = (float)((py - KD[KD_START_Y]) * inv);
        o[2] = (float)scan_u[2 * j];
        o[3] = (float)scan_u[2 * j + 1];
        o[4] = (float)dirs[2 * heading[j]];
        o[5] = (float)dirs[2 * heading[j] + 1];
        o[6] = (float)(speed[j] * KD[KD_INV_TOP_SPEED]);
        o[7] = 1.0f;
        o[8] = (float)warned[j];
        o[9] = (float)(jam_power[j] * KD[KD_INV_TOP_POWER]);
        for (i64 s = 0; s < k_rank; s++) {
            float *sl = o + OWN + s * SLOT;
            const double *tp = tpl + s * SLOT;
            const i64 idx = rank[s];
            for (int q = 0; q < SLOT; q++) sl[q] = (float)tp[q];
            const double rx = est[2 * idx] - px, ry = est[2 * idx + 1] - py, dist = hypot(rx, ry);
            const double inv_d = 1.0 / (dist >= 1e-9 ? dist : 1e-9);
            sl[0] = (float)(dist * inv);
            sl[1] = (float)(rx * inv_d);
            sl[2] = (float)(ry * inv_d);
            if (show_jam) {
                sl[8] = (float)jam_effect[idx];
                sl[10] = (float)(jam_target[j] == idx && jam_power[j] > 0.0);
            }
        }
        const double rx = KD[KD_REL_X] - px, ry = KD[KD_REL_Y] - py;
        o[c] = (float)(rx * inv);
        o[c + 1] = (float)(ry * inv);
        o[c + 2] = (float)(hypot(rx, ry) * inv);
        o[c + 3] = (float)((bomber[0] - px) * inv);
        o[c + 4] = (float)((bomber[1] - py) * inv);
        o[c + 5 + phase] = 1.0f;
        o[c + 9] = (float)point_safe;
        o[c + 10] = (float)(streak <= 1.0 ? streak : 1.0);
        o[c + 11] = (float)(elapsed <= 1.0 ? elapsed : 1.0);
        o[c + 12] = (float)captured[j];
        o[c + 13] = (float)((double)k_rank / (double)r);
    }

    /* action masks */
    const int w = (int)KI[KI_MASK_W], na = (int)KI[KI_NACT];
    const double half = KD[KD_HALF];
    memset(mask, 1, (size_t)n * w);
    for (int j = 0; j < n; j++) {
        int8_t *mk = mask + (size_t)j * w;
        if (KI[KI_HAS_JAM]) {
            const i64 off = KI[KI_OFF_JAM], ns = KI[KI_NSLOTS];
            const i64 lo = KI[KI_PAPER] ? off + (k_rank > 1 ? k_rank : 1) : off + 1 + 3 * k_rank;
            const i64 hi = KI[KI_PAPER] ? off + ns : off + 1 + 3 * ns;
            for (i64 q = lo; q < hi; q++) mk[q] = 0;
        }
        if (S[S_AT_EDGE]) {
            const double x = pos[2 * j], y = pos[2 * j + 1];
            mk[0] &= x < half;
            mk[1] &= x > -half;
            mk[2] &= y > -half;
            mk[3] &= y < half;
        }
        if (!all_alive && !alive[j]) {
            memset(mk, 0, (size_t)w);
            for (int q = 0; q < na; q++) mk[offsets[q]] = 1;
        }
    }
}

/* phase 0: flight ... captures, returns the number of captures; phase 1: reconnaissance, then (unless a radar
 * joins the ranking: returns 1) the rest of the step, returns 0; phase 2: the rest of the step */
int escort_step(const i64 *P, int phase) {
    i64 *S = PTR(i64, S);
    if (phase == 0) return (int)phase_flight_to_captures(P);
    if (phase == 1) {
        S[S_NEWLY] = S[S_EVENTS] ? reconnaissance(P) : 0;
        if (S[S_NEWLY]) return 1;
    }
    phase_finish(P);
    return 0;
}

static float min1(double x) { return (float)(1.0 < x ? 1.0 : x); }

/* EscortEnv.state(): the same float64 values, cast to float32 (numpy's astype) */
void escort_state(const i64 *P, float *out) {
    const double *KD = PTR(const double, KD);
    const i64 *KI = PTR(const i64, KI);
    const i64 *S = PTR(const i64, S);
    const int n = (int)KI[KI_N], r = (int)KI[KI_R], f = (int)KI[KI_F];
    const double diag = KD[KD_DIAG];
    const double *pos = PTR(const double, UAV_POS), *scan_u = PTR(const double, SCAN_U);
    const double *speed = PTR(const double, SPEED), *jam_power = PTR(const double, JAM_POWER);
    const double *radar_pos = PTR(const double, RADAR_POS), *est = PTR(const double, ESTIMATE);
    const double *jam_effect = PTR(const double, JAM_EFFECT), *pd_point = PTR(const double, PD_POINT);
    const double *fire_pos = PTR(const double, FIRE_POS), *fire_reload = PTR(const double, FIRE_RELOAD);
    const double *bomber = PTR(const double, BOMBER_POS);
    const i64 *band_ext = PTR(const i64, BAND_EXT), *captures = PTR(const i64, CAPTURES);
    const u8 *alive = PTR(const u8, ALIVE), *tracked = PTR(const u8, TRACKED), *warned = PTR(const u8, WARNED);
    const u8 *jam_eff = PTR(const u8, JAM_EFFECTIVE), *covers = PTR(const u8, COVERS), *located = PTR(const u8, LOCATED);
    const u8 *band_known = PTR(const u8, BAND_KNOWN), *ranked = PTR(const u8, RANKED);
    float *o = out;
    for (int j = 0; j < n; j++) {
        *o++ = (float)(pos[2 * j] / diag);
        *o++ = (float)(pos[2 * j + 1] / diag);
        *o++ = (float)scan_u[2 * j];
        *o++ = (float)scan_u[2 * j + 1];
        *o++ = (float)alive[j];
        *o++ = (float)(speed[j] / KD[KD_TOP_SPEED]);
        *o++ = (float)(jam_power[j] / KD[KD_JAM_POWER_MAX]);
        *o++ = (float)tracked[j];
        *o++ = (float)warned[j];
        for (int i = 0; i < r; i++) *o++ = (float)jam_eff[j * r + i];
    }
    for (int i = 0; i < r; i++) {
        *o++ = (float)(radar_pos[2 * i] / diag);
        *o++ = (float)(radar_pos[2 * i + 1] / diag);
        for (int b = 0; b < 3; b++) *o++ = (float)(band_ext[i] == b);
        *o++ = (float)covers[i];
        *o++ = (float)located[i];
        *o++ = (float)band_known[i];
        *o++ = (float)ranked[i];
        *o++ = min1((double)captures[i] / KD[KD_BAND_CAPS_F]);
        *o++ = (float)jam_effect[i];
        *o++ = (float)pd_point[i];
        *o++ = located[i] ? (float)(hypot(est[2 * i] - radar_pos[2 * i], est[2 * i + 1] - radar_pos[2 * i + 1]) / diag)
                          : 0.0f;
    }
    for (int k = 0; k < f; k++) {
        *o++ = (float)(fire_pos[2 * k] / diag);
        *o++ = (float)(fire_pos[2 * k + 1] / diag);
        *o++ = (float)(fire_reload[k] / KD[KD_RELOAD_S]);
    }
    *o++ = (float)(bomber[0] / diag);
    *o++ = (float)(bomber[1] / diag);
    for (int q = 0; q < 4; q++) *o++ = (float)(S[S_PHASE] == q);
    *o++ = (float)S[S_POINT_SAFE];
    *o++ = min1((double)S[S_SAFE_STREAK] / KD[KD_SAFE_TIME]);
    *o = min1((double)S[S_T] / (double)KI[KI_MAX_CYCLES]);
}

/* a batch of envs (envs.escort.vec_env): `tables` holds their tables' addresses; ret[i] = escort_step(env i, phase) */
void escort_step_batch(const i64 *tables, i64 n_envs, int phase, i64 *ret) {
    for (i64 i = 0; i < n_envs; i++) ret[i] = escort_step((const i64 *)(intptr_t)tables[i], phase);
}

/* the states of a batch of envs, one row of `dim` floats each */
void escort_state_batch(const i64 *tables, i64 n_envs, i64 dim, float *out) {
    for (i64 i = 0; i < n_envs; i++) escort_state((const i64 *)(intptr_t)tables[i], out + i * dim);
}
"""


def _defines() -> str:
    lines = []
    for prefix, names in (("KD", _KD), ("KI", _KI), ("S", _S), ("SD", _SD), ("M", [x.upper() for x in _M]), ("P", _POINTERS)):
        lines += [f"#define {prefix}_{name} {i}" for i, name in enumerate(names)]
    return "\n".join(lines) + "\n"


_C_SOURCE = _defines() + _BODY
_FLAGS = ["-O2", "-std=c99", "-ffp-contract=off", "-fno-fast-math", "-fPIC", "-shared"]
_LIBRARY: ctypes.CDLL | None = None
_LOAD_TRIED = False
_ERROR = ""


def load_library() -> ctypes.CDLL | None:
    """The compiled step, built on first use; None (with one warning) when it cannot be built.

    :return: the loaded library, or None
    """
    global _LIBRARY, _LOAD_TRIED, _ERROR
    if _LOAD_TRIED:
        return _LIBRARY
    _LOAD_TRIED = True
    errors = []
    user = os.getuid() if hasattr(os, "getuid") else 0
    for directory in (native.cache_dir(), pathlib.Path(tempfile.gettempdir()) / f"sb3_ma2dbt-{user}"):
        try:
            lib = ctypes.CDLL(str(native.build(_C_SOURCE, "escort_step", directory, _FLAGS)))
        except (OSError, RuntimeError, subprocess.SubprocessError) as error:
            errors.append(f"{directory}: {error}")
            continue
        lib.escort_step.restype = ctypes.c_int
        lib.escort_step.argtypes = [ctypes.c_void_p, ctypes.c_int]
        lib.escort_state.restype = None
        lib.escort_state.argtypes = [ctypes.c_void_p, ctypes.c_void_p]
        lib.escort_step_batch.restype = None
        lib.escort_step_batch.argtypes = [ctypes.c_void_p, ctypes.c_int64, ctypes.c_int, ctypes.c_void_p]
        lib.escort_state_batch.restype = None
        lib.escort_state_batch.argtypes = [ctypes.c_void_p, ctypes.c_int64, ctypes.c_int64, ctypes.c_void_p]
        _LIBRARY = lib
        return lib
    _ERROR = "; ".join(errors)
    warnings.warn(
        "envs.escort: the compiled step could not be built, so EscortEnv uses the (slower) numpy step. " + _ERROR,
        RuntimeWarning,
        stacklevel=2,
    )
    return None


def load_error() -> str:
    """Why :func:`load_library` returned None (empty if it did not, or was not called)."""
    return _ERROR


class Counters(MutableMapping):
    """``env._m`` in the compiled path: the episode counters, read from and written to C's arrays.

    :param ints: the integer counters (``_M`` order)
    :param floats: the float scalars; ``floats[1]`` is ``jam_effect_sum``
    """

    def __init__(self, ints: np.ndarray, floats: np.ndarray) -> None:
        self._ints = ints
        self._floats = floats
        self._index = {name: i for i, name in enumerate(_M)}

    def __getitem__(self, key: str) -> int | float:
        if key == "jam_effect_sum":
            return float(self._floats[1])
        return int(self._ints[self._index[key]])

    def __setitem__(self, key: str, value: float) -> None:
        if key == "jam_effect_sum":
            self._floats[1] = value
        else:
            self._ints[self._index[key]] = value

    def __delitem__(self, key: str) -> None:
        raise TypeError("the episode counters cannot be deleted")

    def __iter__(self) -> Iterator[str]:
        yield from _M[:5]
        yield "jam_effect_sum"
        yield from _M[5:]

    def __len__(self) -> int:
        return len(_M) + 1


class FastStep:
    """The buffers and the C calls of one env's compiled step (see the module docstring).

    :param env: the env (its configuration and derived constants are read once)
    :param lib: the loaded library (:func:`load_library`)
    """

    def __init__(self, env: EscortEnv, lib: ctypes.CDLL) -> None:
        from envs.escort.env import _DIRECTIONS

        cfg = env.cfg
        n, r, f, k = env.n_agents, cfg.n_radars, cfg.n_fire_units, cfg.recon_buffer
        self._fn = lib.escort_step
        kd = dict.fromkeys(_KD, 0.0)
        kd.update(HALF=cfg.map_half_size_km, INV_DIAG=1.0 / env._map_diag)
        kd.update(START_X=env.start_centre[0], START_Y=env.start_centre[1])
        kd.update(REL_X=env.release_point[0], REL_Y=env.release_point[1])
        kd.update(WAY_X=env.bomber_waypoint[0], WAY_Y=env.bomber_waypoint[1])
        kd.update(NOISE=env._noise, INV_NOISE=env._inv_noise, C_JAM=env._c_jam, G_T=env._g_t)
        kd.update(BW=cfg.radar_beamwidth_deg, HALF_BW=0.5 * cfg.radar_beamwidth_deg, SIDE_K=cfg.sidelobe_k)
        kd.update(SAFE_PD=cfg.safe_pd, SCAN_DEPTH=env._scan_depth, COS_HALF=env._cos_half_width)
        kd.update(RECON_Q=cfg.recon_probability, CROSS_LO=env._cos_cross[0], CROSS_HI=env._cos_cross[1])
        kd.update(FIRE_RANGE=cfg.fire_range_km, KILL_P=cfg.fire_kill_probability, RELOAD_S=cfg.fire_reload_s)
        kd.update(BOMBER_SPEED=cfg.bomber_speed_kms, SAFE_TIME=cfg.release_safe_time_s)
        kd.update(INV_TOP_SPEED=env._inv_top_speed, INV_TOP_POWER=env._inv_top_power)
        kd.update(JAM_RANGE=cfg.jam_range_km, INV_HOLD=1.0 / (0.6 * cfg.jam_range_km))
        kd.update(R_CLOSING=cfg.reward_closing, R_HOLD=cfg.reward_hold, R_RECON=cfg.reward_recon)
        kd.update(R_JAM=cfg.reward_jam, R_SAFE=cfg.reward_safe, R_LOSS=cfg.reward_loss, R_SUCCESS=cfg.reward_success)
        # physics.disc_coverage_fraction's constants, computed as it computes them
        radius, big = float(cfg.release_area_radius_km), np.float64(env._bomber_range)
        kd.update(COV_R=radius, COV_R2=radius**2, COV_BIG=big, COV_BB=np.square(big), COV_SBIG=np.maximum(big, 1e-12))
        kd.update(COV_DISC=np.pi * radius**2, COV_PI_BB_DISC=np.pi * np.square(big) / (np.pi * radius**2))
        kd.update(TABLE_X0=env._table_db[0], TABLE_STEP=(env._table_db[-1] - env._table_db[0]) / (env._table_db.size - 1))
        kd.update(DIAG=env._map_diag, TOP_SPEED=env._speeds[-1], JAM_POWER_MAX=env._jam_power_max)
        kd.update(BAND_CAPS_F=cfg.captures_for_band)
        ki = dict.fromkeys(_KI, 0)
        ki.update(N=n, R=r, F=f, K=k, NSLOTS=env.n_slots, OBS_DIM=env.obs_dim, TAIL=env._tail, NACT=env.nvec.size)
        ki.update(MASK_W=int(env._offsets[-1]), HAS_RECON=int(env.has_recon), HAS_JAM=int(env.has_jam))
        ki.update(PAPER=int(env.variant == "paper"), COL_SCAN=env._col_scan, COL_JAM=env._col_jam)
        ki.update(OFF_JAM=int(env._offsets[env._col_jam]) if env.has_jam else 0, SMOOTH=int(cfg.smooth_gain))
        ki.update(CONFIRM=cfg.track_confirm_looks, BAND_CAPS=cfg.captures_for_band, MAX_CYCLES=env.max_cycles)
        ki.update(LEVEL_RECON=int(env.level == "recon"), TABLE_LEN=env._table_db.size, STATE_DIM=env.state_dim)
        self.kd = np.array([kd[name] for name in _KD], dtype=np.float64)
        self.ki = np.array([ki[name] for name in _KI], dtype=np.int64)
        self.s = np.zeros(len(_S), dtype=np.int64)
        self.sd = np.zeros(len(_SD), dtype=np.float64)
        self.m = np.zeros(len(_M), dtype=np.int64)
        self.act = np.zeros((n, env.nvec.size), dtype=np.int64)
        self.u = np.zeros(2 * r * n + f)
        self.noise = np.zeros(r * n)
        self.obs = np.zeros((n, env.obs_dim), dtype=np.float32)
        self.mask = np.zeros((n, int(env._offsets[-1])), dtype=np.int8)
        self.rank = np.zeros(r, dtype=np.int64)
        self._rank_view = self.rank[:0]
        m, e = n + 2, r * n
        const = {
            "SPEED_TABLE": env._speed_table,
            "MOVE_TABLE": env._move_table,
            "ROT_TABLE": env._rot_table,
            "JAM_POWERS": env._jam_powers,
            "SIGNAL_UNIT": env._signal_unit.reshape(-1),
            "TABLE_DB": env._table_db,
            "TABLE_PD": env._table_pd,
            "OFFSETS": env._offsets.astype(np.int64),
            "DIRS": _DIRECTIONS.reshape(-1),
        }
        self._const = {name: np.ascontiguousarray(value) for name, value in const.items()}
        width = max(k, e, r)
        scratch = {
            "W_PD": np.zeros(r * m),
            "W_RT": np.zeros(r * m * 2),
            "W_DT": np.zeros(r * m),
            "W_ACTIVE": np.zeros(n, dtype=np.int64),
            "W_EV": np.zeros(2 * e, dtype=np.int64),
            "W_OBSP": np.zeros(2 * e),
            "W_OBSU": np.zeros(2 * e),
            "W_NFIX": np.zeros(e, dtype=np.int64),
            "W_SX": np.zeros(e),
            "W_SY": np.zeros(e),
            "W_USED": np.zeros(e, dtype=np.uint8),
            "W_OK": np.zeros(e * k, dtype=np.uint8),
            "W_ROWX": np.zeros(width),
            "W_ROWY": np.zeros(width),
            "W_BIN": np.zeros(3 * r),
            "W_VALID": np.zeros(n, dtype=np.uint8),
            "W_KILLED": np.zeros(n, dtype=np.uint8),
            "W_PER": np.zeros(n),
        }
        self._scratch = scratch
        self._buffers: dict[str, np.ndarray] = {}
        self._bound: list[tuple[str, np.ndarray]] = []
        self._env = env
        self._table: np.ndarray | None = None
        self._arg: ctypes.c_void_p | None = None

    def _build_table(self) -> None:
        """The address table ``P`` (once the state buffers exist)."""
        io = {"KD": self.kd, "KI": self.ki, "S": self.s, "SD": self.sd, "M": self.m, "ACT": self.act, "U": self.u}
        io.update(NOISE_IN=self.noise, OBS=self.obs, MASK=self.mask, RANK=self.rank)
        arrays = {name.upper().lstrip("_"): buf for name, buf in self._buffers.items()}
        arrays.update(self._const)
        arrays.update(io)
        arrays.update(self._scratch)
        for name, a in arrays.items():
            assert a.flags.c_contiguous, name
        self._keep = arrays  # the table holds raw addresses: keep the arrays alive
        self._table = np.array([arrays[name].ctypes.data for name in _POINTERS], dtype=np.int64)
        self._arg = ctypes.c_void_p(self._table.ctypes.data)

    def bind(self) -> None:
        """Take over the env's state after its (numpy) ``reset``: copy every state array into this object's buffers,
        point the env's attributes at them, load the scalars and make ``env._m`` a view of the counters."""
        env = self._env
        if not self._buffers:
            for name, dtype in _STATE.items():
                self._buffers[name] = np.zeros(np.shape(getattr(env, name)), dtype=dtype)
            self._bound = list(self._buffers.items())
            self._build_table()
        for name, buf in self._bound:
            np.copyto(buf, getattr(env, name))
            setattr(env, name, buf)
        s = self.s
        s[:] = 0
        s[_S.index("T")] = env.t
        s[_S.index("POINT_SAFE")] = env.point_safe
        s[_S.index("SAFE_STREAK")] = env.safe_streak
        s[_S.index("MAX_STREAK")] = env.max_streak
        s[_S.index("PHASE")] = env.bomber_phase
        s[_S.index("ALL_ALIVE")] = env._all_alive
        s[_S.index("ANY_ALIVE")] = env._any_alive
        s[_S.index("ANY_JAM")] = env._any_jamming
        s[_S.index("RELOADING")] = env._reloading
        s[_S.index("AT_EDGE")] = env._at_edge
        counters = env._m
        self.m[:] = [counters[name] for name in _M]
        self.sd[:] = [0.0, counters["jam_effect_sum"]]
        env._m = Counters(self.m, self.sd)
        self._rank_view = self.rank[:0]
        self._adopt_ranking()

    def _adopt_ranking(self) -> None:
        env = self._env
        order = env.rank_order
        if order is not self._rank_view:
            k = len(order)
            self.rank[:k] = order
            self._rank_view = self.rank[:k]
            env.rank_order = self._rank_view
            self.s[_S.index("NRANK")] = k

    def adopt(self) -> None:
        """Copy back any state array that numpy code rebound (``_update_ranking``) into the buffers."""
        env = self._env
        for name, buf in self._bound:
            value = getattr(env, name)
            if value is not buf:
                np.copyto(buf, value)
                setattr(env, name, buf)
        self._adopt_ranking()

    def share(self, act: np.ndarray, obs: np.ndarray, mask: np.ndarray, s: np.ndarray, sd: np.ndarray) -> None:
        """Use the given arrays as this step's actions, observations, masks, scalars and float scalars: views of the
        batch arrays of :class:`envs.escort.vec_env.EscortVecEnv`, which steps many envs in one C call.

        :param act: ``(n, len(nvec))`` int64
        :param obs: ``(n, obs_dim)`` float32
        :param mask: ``(n, sum(nvec))`` int8
        :param s: the int scalars (``len(_S)``, int64)
        :param sd: the float scalars (``len(_SD)``, float64)
        :raises RuntimeError: after the first ``reset`` (the address table is built then)
        """
        if self._table is not None:
            raise RuntimeError("FastStep.share() must be called before the env's first reset")
        for name, new in (("act", act), ("obs", obs), ("mask", mask), ("s", s), ("sd", sd)):
            old = getattr(self, name)
            if new.shape != old.shape or new.dtype != old.dtype or not new.flags.c_contiguous:
                raise ValueError(f"{name}: need a C-contiguous {old.dtype} array of shape {old.shape}")
            new[...] = old
            setattr(self, name, new)

    @property
    def table_address(self) -> int:
        """The address of the table ``P`` that the C functions take (valid after the env's first ``reset``)."""
        if self._table is None:
            raise RuntimeError("the table is built by the env's first reset")
        return int(self._table.ctypes.data)

    def draw(self) -> None:
        """The step's uniforms, from the env's own generator (before C phase 0)."""
        self._env.np_random.random(out=self.u)

    def draw_noise(self, e: int) -> None:
        """The ``e`` bearing noises of the step's captures, from the env's own generator (before C phase 1).

        :param e: the number of captures (C phase 0's return value)
        """
        self.noise[:e] = self._env.np_random.normal(0.0, self._env._bearing_noise, e)

    def finish_ranking(self) -> None:
        """When C phase 1 returned 1 (a radar joins the threat ranking): the ranking in numpy, then C phase 2."""
        self._env._update_ranking()
        self.adopt()
        self._fn(self._arg, 2)

    def step(self, act: np.ndarray) -> tuple[float, bool, bool]:
        """The step after the action checks: draws, C calls, the ranking update if any, the scalars back to the env.

        :param act: the checked ``(n, len(nvec))`` int64 actions
        :return: the team reward, terminated, truncated
        """
        env = self._env
        fn, arg = self._fn, self._arg
        self.act[...] = act
        rng = env.np_random
        rng.random(out=self.u)
        e = fn(arg, 0)
        if e:
            self.noise[:e] = rng.normal(0.0, env._bearing_noise, e)
        if fn(arg, 1):
            env._update_ranking()
            self.adopt()
            fn(arg, 2)
        return self.sync()

    def sync(self) -> tuple[float, bool, bool]:
        """Copy the scalars of the last step from C's arrays back to the env (``t``, ``point_safe``, ...).

        :return: the team reward, terminated, truncated of the last step
        """
        env = self._env
        (
            env.t,
            point_safe,
            env.safe_streak,
            env.max_streak,
            env.bomber_phase,
            all_alive,
            any_alive,
            any_jam,
            reloading,
            at_edge,
            _,
            _,
            terminated,
            truncated,
            *_,
        ) = self.s.tolist()
        env.point_safe = point_safe == 1
        env._all_alive = all_alive == 1
        env._any_alive = any_alive == 1
        env._any_jamming = any_jam == 1
        env._reloading = reloading == 1
        env._at_edge = at_edge == 1
        return float(self.sd[0]), terminated == 1, truncated == 1
