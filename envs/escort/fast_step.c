/* EscortEnv's compiled step (see envs/escort/fast_step.py's docstring): phases 0-2 of a step, the state of an
 * env, and their batched forms for envs.escort.vec_env. Built and loaded by fast_step.py, which puts before this
 * file the #define lines of the table indices (KD_*, KI_*, S_*, SD_*, M_*, P_*) generated from its Python tuples,
 * so the two sides cannot disagree; this file alone does not compile. */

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

/* bomber, success, metrics, reward terms, observations and masks */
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
    const double *pd_point = PTR(const double, PD_POINT);
    const double *tpl = PTR(const double, SLOT_TEMPLATE), *dirs = PTR(const double, DIRS);
    double *bomber = PTR(double, BOMBER_POS), *nearest = PTR(double, NEAREST);
    double *rowx = PTR(double, W_ROWX), *per = PTR(double, W_PER), *hold = PTR(double, W_HOLD);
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

    /* metrics and the reward terms (envs/escort/reward.py weighs them, for this step and the numpy one alike);
     * tests/test_escort_fast.py::test_both_steps_give_the_same_reward compares them with the numpy step's */
    double jam = 0.0;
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
        jam = pw_sum(rowx, c);
    }
    M[M_UAV_LOSSES] += n_killed;
    M[M_SUCCESS] = success;
    int blind = 0; /* covering radars that do not see the bomber at the release point */
    for (int i = 0; i < r; i++) blind += covers[i] && pd_point[i] < KD[KD_SAFE_PD];
    M[M_BLINDED_RADAR_STEPS] += blind;
    if (blind > M[M_MAX_BLINDED]) M[M_MAX_BLINDED] = blind;
    const double dj = KD[KD_JAM_RANGE];
    for (int j = 0; j < n; j++) {
        double near = dt[2 + j];
        for (int i = 1; i < r; i++)
            if (dt[i * m + 2 + j] < near) near = dt[i * m + 2 + j];
        const double gain = nearest[j] - near, h = near * KD[KD_INV_HOLD];
        const int far = near > dj;
        if (KI[KI_CLOSING_POTENTIAL]) /* the decrease of max(d, d_j): a retreat pays back its approach */
            per[j] = (nearest[j] > dj ? nearest[j] : dj) - (near > dj ? near : dj);
        else
            per[j] = far ? (gain >= 0.0 ? gain : 0.0) : 0.0;
        hold[j] = far ? 0.0 : (h <= 1.0 ? h : 1.0);
        if (!all_alive) {
            per[j] = per[j] * (double)alive[j];
            hold[j] = hold[j] * (double)alive[j];
        }
        nearest[j] = near;
    }
    SD[SD_TERM_CLOSING_KM] = pw_sum(per, n);
    SD[SD_TERM_HOLD] = pw_sum(hold, n);
    SD[SD_TERM_JAM] = jam;
    SD[SD_TERM_RECON] = (double)S[S_NEWLY];
    SD[SD_TERM_SAFE] = (double)point_safe;
    SD[SD_TERM_LOSSES] = (double)n_killed;
    SD[SD_TERM_SUCCESS] = (double)success;
    SD[SD_TERM_BLIND] = (double)blind;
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
