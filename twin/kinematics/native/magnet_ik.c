/* The magnet-pose IK's 1-D search in C: the same algorithm as twin/kinematics/magnet_ik.py (MagnetIK._brackets,
 * _polish, _joints; docs/ik.md sections 3, 4 and 8), one target at a time, without numpy's per-call cost.
 *
 * Inputs per target: the magnet centre c and unit axis a in the robot's base frame. Output per bracket found: the
 * target's index, the branch (bit 0 back, bit 1 elbow), q1..q6 (q6 = 0, angles in the closed form's own turned
 * frame, wrapped to [-pi, pi)) and |f| at the polished root (INFINITY where the arm cannot take that pose), exactly
 * what the Python path hands to its residual test. Within a target the brackets come in the Python path's order.
 *
 * The library has no dependency but libm and is loaded with ctypes (twin/kinematics/native_ik.py).
 */
#include <math.h>
#include <string.h>

#define PI 3.141592653589793
#define TAU 6.283185307179586
#define MAX_PSI 512
#define N_ARC 128
#define MAX_ARCS 8
#define EDGE_MARGIN 1e-4
#define POLISH_STEPS 12
#define F_TOL 1e-13
#define STEP_TOL 1e-9

/* constants, in the order magnet_ik.py's native_constants() writes them */
typedef struct {
    double shoulder_z, k, L2sq, c3L, s3L, b2, b3, reach_axial, offset;
} Arm;

typedef struct {
    double C[3], a[3], u[3], v[3], Wc[3], Ws[3];
} Circle;

typedef struct {
    double w[3], W[3], rho, z, Dn, along, m;
} State;

typedef struct {
    int branch;
    double lo, hi, f_lo, f_hi;
} Bracket;

typedef struct {
    Bracket *b;
    int n, cap, overflow;
} Brackets;

static const double FB[4] = {1.0, -1.0, 1.0, -1.0};
static const double EL[4] = {1.0, 1.0, -1.0, -1.0};

static double sgn(double x) { return x > 0 ? 1.0 : (x < 0 ? -1.0 : (x == 0 ? 0.0 : NAN)); }

static double wrap(double x) {
    double r = fmod(x + PI, TAU);
    if (r < 0) r += TAU;
    return r - PI;
}

static void circle_of(const Arm *g, const double *c, const double *a, Circle *k) {
    int vertical = fabs(a[2]) >= 0.9;
    double u[3] = {vertical ? 0.0 : -a[1], vertical ? -a[2] : a[0], vertical ? a[1] : 0.0};
    double n = sqrt(u[0] * u[0] + u[1] * u[1] + u[2] * u[2]);
    for (int i = 0; i < 3; i++) { k->a[i] = a[i]; k->u[i] = u[i] / n; }
    k->v[0] = a[1] * k->u[2] - a[2] * k->u[1];
    k->v[1] = a[2] * k->u[0] - a[0] * k->u[2];
    k->v[2] = a[0] * k->u[1] - a[1] * k->u[0];
    for (int i = 0; i < 3; i++) {
        k->C[i] = c[i] - g->reach_axial * a[i];
        k->Wc[i] = g->offset * k->v[i];
        k->Ws[i] = -g->offset * k->u[i];
    }
}

static void state_at(const Arm *g, const Circle *k, double psi, State *s) {
    double cs = cos(psi), sn = sin(psi);
    for (int i = 0; i < 3; i++) {
        s->w[i] = cs * k->u[i] + sn * k->v[i];
        s->W[i] = k->C[i] + cs * k->Wc[i] + sn * k->Ws[i];
    }
    s->rho = hypot(s->W[0], s->W[1]);
    s->z = s->W[2] - g->shoulder_z;
    double D2 = s->rho * s->rho + s->z * s->z;
    s->Dn = sqrt(D2);
    s->along = (g->k + D2) / (2 * s->Dn);
    s->m = g->L2sq - s->along * s->along;
}

static double margin_at(const Arm *g, const Circle *k, double psi) {
    State s;
    state_at(g, k, psi, &s);
    return s.m;
}

/* f = g0 + el g1 on arm side fb (magnet_ik.py _halves) */
static void halves(const Arm *g, const State *s, double fb, double *g0, double *g1) {
    double inv = 1.0 / s->Dn, t = 1.0 - s->along * inv;
    double Pr = (s->w[0] * s->W[0] + s->w[1] * s->W[1]) / s->rho;
    double alpha = fb * (g->c3L * Pr) - g->s3L * s->w[2];
    double beta = fb * (g->s3L * Pr) + g->c3L * s->w[2];
    double fb_rho = fb * s->rho;
    *g0 = t * (alpha * fb_rho + beta * s->z);
    *g1 = (alpha * s->z - beta * fb_rho) * (sqrt(fmax(s->m, 0.0)) * inv);
}

static double f_at(const Arm *g, const Circle *k, double psi, int branch) {
    State s;
    double g0, g1;
    state_at(g, k, psi, &s);
    halves(g, &s, FB[branch], &g0, &g1);
    return g0 + EL[branch] * g1;
}

/* f of the four branches at psi, and the margin */
static double sample(const Arm *g, const Circle *k, double psi, double *f4) {
    State s;
    double g0, g1;
    state_at(g, k, psi, &s);
    for (int side = 0; side < 2; side++) {
        halves(g, &s, FB[side], &g0, &g1);
        f4[side] = g0 + g1;
        f4[side + 2] = g0 - g1;
    }
    return s.m;
}

static void push(Brackets *out, int branch, double lo, double hi, double f_lo, double f_hi) {
    if (out->n >= out->cap) { out->overflow = 1; return; }
    Bracket *b = &out->b[out->n++];
    b->branch = branch; b->lo = lo; b->hi = hi; b->f_lo = f_lo; b->f_hi = f_hi;
}

/* golden-section search for the extremum of f between lo and hi that faces zero (magnet_ik.py _extremum) */
static double extremum(const Arm *g, const Circle *k, double lo, double mid, double hi, double f_mid, int branch) {
    const double golden = 0.3819660112501051;
    double sense = -sgn(f_mid), best_x = mid, best_y = sense * f_mid;
    for (int step = 0; step < 14; step++) {
        double x1 = lo + golden * (hi - lo), x2 = hi - golden * (hi - lo);
        double y1 = sense * f_at(g, k, x1, branch), y2 = sense * f_at(g, k, x2, branch);
        int right = y2 > y1;
        double x = right ? x2 : x1, y = fmax(y1, y2);
        if (right) lo = x1; else hi = x2;
        if (y > best_y) { best_x = x; best_y = y; }
        if (best_y > 0) break;
    }
    return best_x;
}

typedef struct {
    int branch;
    double lo, ext, hi, f_lo, f_ext, f_hi;
} Pair;

typedef struct {
    Pair p[128];
    int n, overflow;
} Pairs;

/* magnet_ik.py _sampled_brackets, first half: every sign change of f (4, n) row-major over samples psi (n,) */
static void sign_brackets(const double *psi, const double *f, int n, int cyclic, Brackets *out) {
    int last = n - (cyclic ? 2 : 1);
    for (int b = 0; b < 4; b++) {
        const double *fb = f + b * n;
        for (int i = 0; i < last; i++)
            if (sgn(fb[i]) != sgn(fb[i + 1])) push(out, b, psi[i], psi[i + 1], fb[i], fb[i + 1]);
    }
}

/* second half: an extremum of f facing zero that crosses it between samples gives two brackets */
static void extremum_pairs(const Arm *g, const Circle *k, const double *psi, const double *f, int n, Pairs *out) {
    for (int b = 0; b < 4; b++) {
        const double *fb = f + b * n;
        for (int i = 0; i + 2 < n; i++) {
            double fm = fb[i], f0 = fb[i + 1], fp = fb[i + 2];
            if (!(fabs(f0) <= fmax(fabs(fm - f0), fabs(fp - f0)) && sgn(fm) == sgn(f0) && sgn(fp) == sgn(f0)
                  && (f0 - fm) * (fp - f0) < 0))
                continue;
            double ext = extremum(g, k, psi[i], psi[i + 1], psi[i + 2], f0, b);
            double f_ext = f_at(g, k, ext, b);
            if (sgn(f_ext) == sgn(f0)) continue;
            if (out->n == 128) { out->overflow = 1; continue; }
            out->p[out->n++] = (Pair){b, psi[i], ext, psi[i + 2], fm, f_ext, fp};
        }
    }
}

/* the Python path's order: every pair's lower bracket, then every pair's upper one */
static void push_pairs(const Pairs *pairs, Brackets *out) {
    for (int j = 0; j < pairs->n; j++) {
        const Pair *p = &pairs->p[j];
        push(out, p->branch, p->lo, p->ext, p->f_lo, p->f_ext);
    }
    for (int j = 0; j < pairs->n; j++) {
        const Pair *p = &pairs->p[j];
        push(out, p->branch, p->ext, p->hi, p->f_ext, p->f_hi);
    }
    out->overflow |= pairs->overflow;
}

/* the parabola's vertex through the grid's best sample and its neighbours (magnet_ik.py _vertex) */
static double vertex(const double *m, const double *psi, int K, int peak) {
    int best = 0;
    for (int i = 1; i < K; i++)
        if (peak ? m[i] > m[best] : m[i] < m[best]) best = i;
    double y0 = m[(best + K - 1) % K], y1 = m[best], y2 = m[(best + 1) % K];
    double curv = y0 + y2 - 2 * y1;
    double x = curv != 0 ? 0.5 * (y0 - y2) / curv : 0.0;
    return psi[best] + fmin(fmax(x, -1.0), 1.0) * (TAU / K);
}

/* Illinois false position on the margin, then nudged onto the reachable side (magnet_ik.py _margin_root) */
static double margin_root(const Arm *g, const Circle *k, double lo, double hi, int rising) {
    double f_lo = margin_at(g, k, lo), f_hi = margin_at(g, k, hi), x = lo;
    int side = 0;
    for (int step = 0; step < 30; step++) {
        double denom = f_hi - f_lo;
        x = denom != 0 ? hi - f_hi * (hi - lo) / denom : 0.5 * (lo + hi);
        if (!(x >= fmin(lo, hi) && x <= fmax(lo, hi))) x = 0.5 * (lo + hi);
        double fx = margin_at(g, k, x);
        if (fabs(fx) < 1e-16) break;
        int left = sgn(fx) == sgn(f_lo);
        if (left && side == 1) f_hi *= 0.5;
        if (!left && side == -1) f_lo *= 0.5;
        if (left) { lo = x; f_lo = fx; } else { hi = x; f_hi = fx; }
        side = left ? 1 : -1;
    }
    for (int i = 0; i < 3; i++)
        if (!(margin_at(g, k, x) >= 0)) x += rising ? 1e-13 : -1e-13;
    return x;
}

/* arcs of a circle inside the reach near its edge (magnet_ik.py _arcs): writes starts and spans, returns their
 * count (-1: too many) */
static int arcs(const Arm *g, const Circle *k, const double *m, const double *psi, int K, double *start,
                double *span) {
    double step = TAU / K, up_lo[MAX_ARCS + 2], dn_lo[MAX_ARCS + 2];
    int n_up = 0, n_dn = 0, any_in = 0, all_in = 1;
    for (int i = 0; i < K; i++) {
        double next = m[(i + 1) % K];
        if (m[i] <= 0 && next > 0) {
            if (n_up == MAX_ARCS) return -1;  /* more arcs than a real arm's reach makes: the Python path */
            up_lo[n_up++] = psi[i];
        }
        if (m[i] > 0 && next <= 0) {
            if (n_dn == MAX_ARCS) return -1;
            dn_lo[n_dn++] = psi[i];
        }
        any_in |= m[i] > 0;
        all_in &= m[i] > 0;
    }
    if (!any_in || all_in) {  /* grazing the reach from outside (a peak) or dipping out of it from inside */
        int peak = !any_in;
        double vx = vertex(m, psi, K, peak);
        if ((margin_at(g, k, vx) > 0) == peak) {
            /* the peak's rise is an arc start before the vertex; a dip's fall is an arc end before it */
            if (peak) { up_lo[n_up++] = vx - step; dn_lo[n_dn++] = vx; }
            else { dn_lo[n_dn++] = vx - step; up_lo[n_up++] = vx; }
        }
    }
    double end[MAX_ARCS + 2];
    for (int j = 0; j < n_dn; j++) end[j] = margin_root(g, k, dn_lo[j], dn_lo[j] + step, 0);
    for (int j = 0; j < n_up; j++) {
        start[j] = margin_root(g, k, up_lo[j], up_lo[j] + step, 1);
        double best = INFINITY;
        for (int e = 0; e < n_dn; e++) {
            double d = fmod(end[e] - start[j], TAU);
            if (d < 0) d += TAU;
            if (d < best) best = d;
        }
        span[j] = n_dn ? best : 0.0;
    }
    return n_up;
}

/* Newton from the bracket's secant point, kept inside the bracket (magnet_ik.py _polish) */
static double polish(const Arm *g, const Circle *k, const Bracket *br) {
    double lo = br->lo, hi = br->hi, f_lo = br->f_lo, f_hi = br->f_hi, h = 1e-7;
    double x = f_hi != f_lo ? lo - f_lo * (hi - lo) / (f_hi - f_lo) : 0.5 * (lo + hi);
    for (int step = 0; step < POLISH_STEPS; step++) {
        double y = f_at(g, k, x, br->branch), slope = (f_at(g, k, x + h, br->branch) - y) / h;
        if (sgn(y) == sgn(f_lo)) { lo = x; f_lo = y; } else { hi = x; }
        double dx = slope != 0 ? y / slope : 0.0, x_new = x - dx;
        int inside = x_new >= fmin(lo, hi) && x_new <= fmax(lo, hi);
        x = inside ? x_new : 0.5 * (lo + hi);
        if ((fabs(dx) < STEP_TOL && inside) || fabs(y) < F_TOL) break;
    }
    return x;
}

static double dot3(const double *a, const double *b) { return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]; }

static void cross3(const double *a, const double *b, double *out) {
    out[0] = a[1] * b[2] - a[2] * b[1];
    out[1] = a[2] * b[0] - a[0] * b[2];
    out[2] = a[0] * b[1] - a[1] * b[0];
}

/* q1..q5 at a root, and |f| there (INFINITY off the reach or where a joint is not finite): magnet_ik.py _joints */
static double joints(const Arm *g, const Circle *k, double psi, int branch, double *q) {
    State s;
    state_at(g, k, psi, &s);
    double fb = FB[branch], x = fb * s.rho, across = EL[branch] * sqrt(fmax(s.m, 0.0)), inv = 1.0 / s.Dn;
    double ex = (s.along * x - across * s.z) * inv, ez = (s.along * s.z + across * x) * inv;
    double Vx = x - ex, Vz = s.z - ez;
    double Ah = g->c3L * Vx + g->s3L * Vz, Az = g->c3L * Vz - g->s3L * Vx;
    double wh = fb * (s.w[0] * s.W[0] + s.w[1] * s.W[1]) / s.rho;
    double f = Ah * wh + Az * s.w[2];
    double hx = fb * s.W[0] / s.rho, hy = fb * s.W[1] / s.rho;
    double q1 = atan2(hy, hx), q2 = atan2(ez, ex) - g->b2, q3 = atan2(Vz, Vx) - g->b3 - q2;
    double a4[3] = {Ah * hx, Ah * hy, Az}, w0[3] = {sin(q1), -cos(q1), 0.0}, t[3];
    cross3(w0, s.w, t);
    double q4 = atan2(dot3(t, a4), dot3(w0, s.w));
    cross3(a4, k->a, t);
    double q5 = atan2(dot3(t, s.w), dot3(a4, k->a));
    double raw[6] = {q1, q2, q3, q4, q5, 0.0};
    int finite = 1;
    for (int i = 0; i < 6; i++) { q[i] = wrap(raw[i]); finite &= isfinite(q[i]); }
    return (s.m >= 0 && finite) ? fabs(f) : INFINITY;
}

static double end_clustered(int i, int n) {
    double s = 0.5 * (1 - cos(PI * i / (n - 1)));
    return 0.5 * (1 - cos(PI * s));
}

/* every bracket of one target, in the Python path's order (magnet_ik.py _brackets) */
static void target_brackets(const Arm *g, const Circle *k, int K, Brackets *out) {
    double psi[MAX_PSI + 2], f[4 * (MAX_PSI + 2)], m[MAX_PSI], f4[4], mmin = INFINITY, mmax = -INFINITY;
    Pairs pairs;
    int whole = 1;
    for (int j = 0; j < K; j++) {
        psi[j] = (TAU / K) * j;
        m[j] = sample(g, k, psi[j], f4);
        for (int b = 0; b < 4; b++) f[b * (K + 2) + j] = f4[b];
        whole &= m[j] > 0;
        mmin = fmin(mmin, m[j]);
        mmax = fmax(mmax, m[j]);
    }
    if (whole && mmin < EDGE_MARGIN && margin_at(g, k, vertex(m, psi, K, 0)) <= 0) whole = 0;
    if (whole) {
        for (int j = 0; j < 2; j++) {
            psi[K + j] = psi[j] + TAU;
            for (int b = 0; b < 4; b++) f[b * (K + 2) + K + j] = f[b * (K + 2) + j];
        }
        sign_brackets(psi, f, K + 2, 1, out);
        pairs.n = pairs.overflow = 0;
        extremum_pairs(g, k, psi, f, K + 2, &pairs);
        push_pairs(&pairs, out);
        return;
    }
    if (!(mmax > -EDGE_MARGIN)) return;
    double start[MAX_ARCS], span[MAX_ARCS], apsi[MAX_ARCS][N_ARC], af[MAX_ARCS][4 * N_ARC];
    int n_arcs = arcs(g, k, m, psi, K, start, span);
    if (n_arcs < 0) { out->overflow = 1; return; }
    for (int j = 0; j < n_arcs; j++) {  /* every arc's sign changes first, then every arc's pairs */
        for (int i = 0; i < N_ARC; i++) {
            apsi[j][i] = start[j] + span[j] * end_clustered(i, N_ARC);
            sample(g, k, apsi[j][i], f4);
            for (int b = 0; b < 4; b++) af[j][b * N_ARC + i] = f4[b];
        }
        sign_brackets(apsi[j], af[j], N_ARC, 0, out);
    }
    pairs.n = pairs.overflow = 0;
    for (int j = 0; j < n_arcs; j++) extremum_pairs(g, k, apsi[j], af[j], N_ARC, &pairs);
    push_pairs(&pairs, out);
}

/* Solve targets start.. of n (centres c and unit axes a, (n, 3) row-major, base frame) into the output arrays of
 * capacity cap; a target whose brackets do not fit is left for the next call. Returns the number of rows written
 * and sets *next to the first target not done. A target with more than local_cap brackets writes one row with
 * branch -1 (the caller solves it by the Python path). */
int magnet_ik_solve(const double *consts, int K, int n, int start, const double *c, const double *a, int cap,
                    int local_cap, int *target, int *branch, double *q, double *residual, int *next) {
    Arm g;
    memcpy(&g, consts, sizeof g);
    if (K < 3 || K > MAX_PSI) K = MAX_PSI < K ? MAX_PSI : 3;
    Bracket buf[1024];
    if (local_cap > 1024) local_cap = 1024;
    int rows = 0, t = start;
    for (; t < n; t++) {
        Circle k;
        Brackets out = {buf, 0, local_cap, 0};
        circle_of(&g, c + 3 * t, a + 3 * t, &k);
        target_brackets(&g, &k, K, &out);
        int need = out.overflow ? 1 : out.n;
        if (rows + need > cap) break;
        if (out.overflow) {
            target[rows] = t; branch[rows] = -1; residual[rows] = INFINITY;
            for (int i = 0; i < 6; i++) q[6 * rows + i] = NAN;
            rows++;
            continue;
        }
        for (int i = 0; i < out.n; i++, rows++) {
            target[rows] = t;
            branch[rows] = out.b[i].branch;
            residual[rows] = joints(&g, &k, polish(&g, &k, &out.b[i]), out.b[i].branch, q + 6 * rows);
        }
    }
    *next = t;
    return rows;
}
