/* Barnes-Hut evaluation of the polyhedral field as four facet single-layer
 * "charge" distributions (see fast.py for the maths and the tree build).
 *
 * With Phi_f(r) = int_f dA / |x - r| (uniform unit-density triangle):
 *   g = -G rho sum_f n_f Phi_f,   T = -G rho sum_f n_f (grad Phi_f)^T,
 *   U = (G rho / 2) sum_f h_f Phi_f,  h_f = n_f . (p_f - r)
 *     = (G rho / 2) [sum_f d_f Phi_f - r . sum_f n_f Phi_f],  d_f = n_f . p_f,
 *   solid angle  w_f = n_f . grad Phi_f  (sum: 0 outside, 4 pi inside).
 * Exact per facet (W&S edge/facet terms, u_e outward in-plane edge normals):
 *   Phi_f = sum_e (u_e . r_e) L_e - h_f w_f,  grad Phi_f = -sum_e u_e L_e + n_f w_f.
 * A node of the facet tree is replaced by its Cartesian multipole expansion
 * (order 0..3) when radius < theta * |r - centre| and its truncation bound is
 * small against the field scale; across a band of width `blend` the expansion
 * and the children are mixed smoothly (see eval_point).
 *
 * Facet record (FREC doubles): v1 v2 v3 (9), n (3), u12 u23 u31 (9), l12 l23 l31 (3), d = n . (v1 - c_body).
 * Node record (NREC doubles): centre (3), radius, first child or -1-start, second child or count,
 *   facet area, spare; then the moments M0, M1 (3), M2 (6: xx xy xz yy yz zz), M3 (10: xxx xxy xxz
 *   xyy xyz xzz yyy yyz yzz zzz) of the charges q = (d, nx, ny, nz), interleaved (moment j of charge q
 *   at 4 j + q); M2 and M3 are stored traceless.
 * Output per point (NOUT): U, g (3), T (9, row-major), Laplacian, solid-angle sum.
 * The facets of opened leaves are summed exactly in blocks of LBUF with vector log1p / atan2 (leaf_block).
 */

#include <math.h>
#include <stdint.h>
#include <stdlib.h>
#ifdef _OPENMP
#include <omp.h>
#endif

#define FREC 25
#define NMOM 20
#define NHDR 8
#define NREC (NHDR + 4 * NMOM)
#define NOUT 15
#define HOPOPT_PI 3.14159265358979323846
#define STACK 256

int hopopt_fast_abi_version(void) { return 2; }

/* Accumulators (all weighted by the blend weights). For the exact facets the potential
 * is summed as h_f Phi_f directly (no cancellation); for the expansions as d Phi and
 * r . (n Phi), combined at the end. */
typedef struct {
    double uh;       /* near: sum h_f Phi_f */
    double ud;       /* far: sum d Phi (d charges) */
    double pn[3];    /* all: sum n Phi */
    double pnf[3];   /* far only: sum n Phi (for r . term) */
    double gp[9];    /* sum n_i dPhi/dr_j */
    double w;        /* solid angle */
    int64_t nnear, nfar;
    int on_surface;  /* within stol of a facet (counts as outside) */
} acc_t;

/* ------------------------------------------------------------------ exact near field
 * The facets of the opened leaves are collected (with their blend weights) in blocks of LBUF and summed by
 * leaf_block: a gather pass computes everything but the transcendentals (the 3 edge factors' log1p
 * arguments 2 l / (d_i + d_j - l) and the solid angle's atan2 arguments), one call per vector of glibc's
 * libmvec (log1p, atan2; <= 4 ulp, no -ffast-math) fills the block, and an accumulation pass sums exactly
 * the W&S facet terms (as _polyhedral.c does).  Without libmvec the same loops call the scalar functions.
 * Per facet the arithmetic is that of the former one-facet-at-a-time loop; only the order in which facets
 * (and node expansions) enter the accumulators changes, so results agree with it to round-off (~1e-15). */
#include "_mvec.h"

#define LBUF 32 /* facets per block (a multiple of VW) */
_Static_assert(LBUF % VW == 0, "LBUF must be a multiple of the vector width");

/* Exact terms of nb facets (records fb[j], blend weights wb[j]), per facet:
 *   Phi = sum_e (u_e . r_e) L_e - h w,  grad Phi = -sum_e u_e L_e + n w. */
static void leaf_block(const double *const *restrict fb, const double *restrict wb, int nb, const double r[3],
                       int want_t, double stol, acc_t *a)
{
    double LQ[3 * LBUF] __attribute__((aligned(64))), LL[3 * LBUF] __attribute__((aligned(64)));
    double AY[LBUF] __attribute__((aligned(64))), AX[LBUF] __attribute__((aligned(64)));
    double AW[LBUF] __attribute__((aligned(64)));
    for (int j = 0; j < nb; ++j) {
        const double *restrict F = fb[j];
        double p[3][3], d[3];
        for (int i = 0; i < 3; ++i) {
            p[i][0] = F[3 * i] - r[0]; p[i][1] = F[3 * i + 1] - r[1]; p[i][2] = F[3 * i + 2] - r[2];
            d[i] = sqrt(p[i][0] * p[i][0] + p[i][1] * p[i][1] + p[i][2] * p[i][2]);
        }
        const double *len = F + 21;
        for (int e = 0; e < 3; ++e) {
            const double l = len[e], den = d[e] + d[(e + 1) % 3] - l;
            /* on the edge segment: (u.r_e) = 0, the term is dropped (log1p(0) = 0) */
            LQ[3 * j + e] = den > 1e-14 * l ? 2.0 * l / den : 0.0;
        }
        const double cx = p[1][1] * p[2][2] - p[1][2] * p[2][1];
        const double cy = p[1][2] * p[2][0] - p[1][0] * p[2][2];
        const double cz = p[1][0] * p[2][1] - p[1][1] * p[2][0];
        AY[j] = p[0][0] * cx + p[0][1] * cy + p[0][2] * cz;
        AX[j] = d[0] * d[1] * d[2]
              + d[0] * (p[1][0] * p[2][0] + p[1][1] * p[2][1] + p[1][2] * p[2][2])
              + d[1] * (p[2][0] * p[0][0] + p[2][1] * p[0][1] + p[2][2] * p[0][2])
              + d[2] * (p[0][0] * p[1][0] + p[0][1] * p[1][1] + p[0][2] * p[1][2]);
    }
    const int ne = 3 * nb, nev = (ne + VW - 1) / VW * VW, nfv = (nb + VW - 1) / VW * VW;
    for (int j = ne; j < nev; ++j) LQ[j] = 0.0;
    for (int j = nb; j < nfv; ++j) { AY[j] = 0.0; AX[j] = 1.0; }
    for (int j = 0; j < nev; j += VW) v_log1p(LQ + j, LL + j);
    for (int j = 0; j < nfv; j += VW) v_atan2(AY + j, AX + j, AW + j);
    for (int j = 0; j < nb; ++j) {
        const double *restrict F = fb[j];
        const double wt = wb[j];
        double p[3][3];
        for (int i = 0; i < 3; ++i) {
            p[i][0] = F[3 * i] - r[0]; p[i][1] = F[3 * i + 1] - r[1]; p[i][2] = F[3 * i + 2] - r[2];
        }
        const double *n = F + 9, *u = F + 12;
        double phi = 0, gx = 0, gy = 0, gz = 0;
        for (int e = 0; e < 3; ++e) {
            const double L = LL[3 * j + e];
            const double *ue = u + 3 * e;
            phi += (ue[0] * p[e][0] + ue[1] * p[e][1] + ue[2] * p[e][2]) * L;
            gx -= ue[0] * L; gy -= ue[1] * L; gz -= ue[2] * L;
        }
        /* in the facet's plane (num == 0): the mean of the one-sided limits, 0 */
        const double w = AY[j] != 0 ? 2.0 * AW[j] : 0.0;
        const double h = n[0] * p[0][0] + n[1] * p[0][1] + n[2] * p[0][2];
        if (fabs(h) <= stol && !a->on_surface) {
            /* within stol of the plane: on the surface if the projection is in the (stol-grown) triangle */
            int in = 1;
            for (int e = 0; e < 3; ++e) {
                const double *ue = u + 3 * e;
                in &= ue[0] * p[e][0] + ue[1] * p[e][1] + ue[2] * p[e][2] >= -stol;
            }
            a->on_surface = in;
        }
        phi -= h * w;
        phi *= wt;
        a->uh += h * phi;
        a->pn[0] += n[0] * phi; a->pn[1] += n[1] * phi; a->pn[2] += n[2] * phi;
        a->w += wt * w;
        if (want_t) {
            gx = wt * (gx + n[0] * w); gy = wt * (gy + n[1] * w); gz = wt * (gz + n[2] * w);
            a->gp[0] += n[0] * gx; a->gp[1] += n[0] * gy; a->gp[2] += n[0] * gz;
            a->gp[3] += n[1] * gx; a->gp[4] += n[1] * gy; a->gp[5] += n[1] * gz;
            a->gp[6] += n[2] * gx; a->gp[7] += n[2] * gy; a->gp[8] += n[2] * gz;
        }
    }
    a->nnear += nb;
}

/* Multipole expansions of the four charges at once (moments interleaved M[4 * j + q], q = d, nx, ny, nz;
 * M2 and M3 traceless, which leaves the expansion of the harmonic 1/|r - x| unchanged):
 *   Phi = M0/R + M1.R/R^3 + 3/2 R.M2.R/R^5 + 5/2 M3[R,R,R]/R^7,
 *   grad Phi = -M0 R/R^3 + M1/R^3 - 3 (M1.R) R/R^5 + 3 M2 R/R^5 - 15/2 (R.M2.R) R/R^7
 *              + 15/2 M3[R,R,.]/R^7 - 35/2 M3[R,R,R] R/R^9.
 * Written as loops over q so that the compiler evaluates the four charges in one SIMD lane set. */
static inline void node_far(const double *restrict N, const double r[3], int order, int want_t, double wt,
                            acc_t *a)
{
    const double x = r[0] - N[0], y = r[1] - N[1], z = r[2] - N[2];
    const double R2 = x * x + y * y + z * z;
    const double i1 = 1.0 / sqrt(R2), i2 = i1 * i1, i3 = i1 * i2, i5 = i3 * i2, i7 = i5 * i2, i9 = i7 * i2;
    const double *restrict M = N + NHDR;
    double ph[4], gx[4], gy[4], gz[4];
    for (int q = 0; q < 4; ++q) {
        const double m0 = M[q];
        ph[q] = m0 * i1;
        gx[q] = -m0 * x * i3; gy[q] = -m0 * y * i3; gz[q] = -m0 * z * i3;
    }
    if (order >= 1) {
        for (int q = 0; q < 4; ++q) {
            const double mx = M[4 + q], my = M[8 + q], mz = M[12 + q];
            const double mr = mx * x + my * y + mz * z;
            ph[q] += mr * i3;
            const double c = 3.0 * mr * i5;
            gx[q] += mx * i3 - c * x; gy[q] += my * i3 - c * y; gz[q] += mz * i3 - c * z;
        }
    }
    if (order >= 2) {
        const double *restrict Q = M + 16; /* xx xy xz yy yz zz */
        for (int q = 0; q < 4; ++q) {
            const double qx = Q[q] * x + Q[4 + q] * y + Q[8 + q] * z;
            const double qy = Q[4 + q] * x + Q[12 + q] * y + Q[16 + q] * z;
            const double qz = Q[8 + q] * x + Q[16 + q] * y + Q[20 + q] * z;
            const double q2 = qx * x + qy * y + qz * z;
            ph[q] += 1.5 * q2 * i5;
            const double c = 7.5 * q2 * i7;
            gx[q] += 3.0 * qx * i5 - c * x; gy[q] += 3.0 * qy * i5 - c * y; gz[q] += 3.0 * qz * i5 - c * z;
        }
    }
    if (order >= 3) {
        const double *restrict O = M + 40; /* xxx xxy xxz xyy xyz xzz yyy yyz yzz zzz */
        const double xx = x * x, yy = y * y, zz = z * z, xy2 = 2 * x * y, xz2 = 2 * x * z, yz2 = 2 * y * z;
        for (int q = 0; q < 4; ++q) {
            const double o0 = O[q], o1 = O[4 + q], o2 = O[8 + q], o3 = O[12 + q], o4 = O[16 + q];
            const double o5 = O[20 + q], o6 = O[24 + q], o7 = O[28 + q], o8 = O[32 + q], o9 = O[36 + q];
            const double vx = o0 * xx + o3 * yy + o5 * zz + o1 * xy2 + o2 * xz2 + o4 * yz2;
            const double vy = o1 * xx + o6 * yy + o8 * zz + o3 * xy2 + o4 * xz2 + o7 * yz2;
            const double vz = o2 * xx + o7 * yy + o9 * zz + o4 * xy2 + o5 * xz2 + o8 * yz2;
            const double q3 = vx * x + vy * y + vz * z;
            ph[q] += 2.5 * q3 * i7;
            const double c = 17.5 * q3 * i9;
            gx[q] += 7.5 * vx * i7 - c * x; gy[q] += 7.5 * vy * i7 - c * y; gz[q] += 7.5 * vz * i7 - c * z;
        }
    }
    for (int q = 0; q < 4; ++q) { ph[q] *= wt; gx[q] *= wt; gy[q] *= wt; gz[q] *= wt; }
    a->ud += ph[0];
    a->pn[0] += ph[1]; a->pn[1] += ph[2]; a->pn[2] += ph[3];
    a->pnf[0] += ph[1]; a->pnf[1] += ph[2]; a->pnf[2] += ph[3];
    /* the solid angle needs the trace of the normal-charge gradients, the tensor all of it */
    a->w += gx[1] + gy[2] + gz[3];
    if (want_t) {
        a->gp[0] += gx[1]; a->gp[1] += gy[1]; a->gp[2] += gz[1];
        a->gp[3] += gx[2]; a->gp[4] += gy[2]; a->gp[5] += gz[2];
        a->gp[6] += gx[3]; a->gp[7] += gy[3]; a->gp[8] += gz[3];
    }
    a->nfar++;
}

/* C2 smoothstep: 0 for t <= 0, 1 for t >= 1 */
static inline double smooth01(double t)
{
    if (t <= 0.0) return 0.0;
    if (t >= 1.0) return 1.0;
    return t * t * t * (10.0 + t * (-15.0 + 6.0 * t));
}

static void eval_point(const double r[3], int64_t nnode, const double *restrict nodes,
                       const double *restrict facets, double theta, int order, int want_t,
                       double grho, const double *restrict ctl, double *restrict out,
                       int64_t *restrict stats)
{
    /* ctl: eps, body volume, body centre (3), body radius, surface tolerance [m], blend width.  A node is expanded when
     * radius < theta * D and its truncation bound A (b/D)^(p+1) / (D - b) is below
     * eps * V / max(|r - c_body|, R_body)^2 (the field scale |g| / (G rho)). */
    const double ex = r[0] - ctl[2], ey = r[1] - ctl[3], ez = r[2] - ctl[4];
    double sc2 = ex * ex + ey * ey + ez * ez;
    if (sc2 < ctl[5] * ctl[5]) sc2 = ctl[5] * ctl[5];
    const double eabs = ctl[0] * ctl[1] / sc2;
    acc_t a = {0};
    struct { int64_t k; double wt; } stack[STACK];
    int sp = 0;
    const double *fb[LBUF]; /* facets of the opened leaves, summed LBUF at a time */
    double wb[LBUF];
    int nb = 0;
    const double th2 = theta * theta;
    /* blend band: a node is fully expanded when mu1 = b / (theta D) <= 1 - delta and
     * mu2 = bound / eabs <= (1 - delta)^(p+2), opened when either reaches 1, and in between
     * both its expansion and its children are summed with weights s and 1 - s (s a C2
     * smoothstep), so that the field stays smooth across acceptance changes. */
    const double delta = ctl[7];
    double band2 = 1.0;
    for (int j = 0; j < order + 2; ++j) band2 *= 1.0 - delta;
    band2 = 1.0 - band2;
    /* the same tests without divisions on the common paths: with bp = A b^(p+1), rhs = eabs D^(p+1) (D - b),
     * mu1 = b / (theta D) and mu2 = bp / rhs; fully expanded when b <= (1 - delta) theta D and bp <= c2 rhs */
    const double c1sq = (1.0 - delta) * (1.0 - delta) * th2, c2 = 1.0 - band2;
    stack[sp].k = 0; stack[sp].wt = 1.0; ++sp;
    (void)nnode;
    while (sp > 0) {
        --sp;
        const int64_t k = stack[sp].k;
        const double wt = stack[sp].wt;
        const double *N = nodes + NREC * k;
        const double dx = r[0] - N[0], dy = r[1] - N[1], dz = r[2] - N[2];
        const double D2 = dx * dx + dy * dy + dz * dz, b = N[3], b2 = b * b;
        double s = 0.0;
        if (b2 < th2 * D2) {
            const double D = sqrt(D2);
            double bp = N[6] * b, Dp = D;
            for (int j = 0; j < order; ++j) { bp *= b; Dp *= D; }
            const double rhs = eabs * Dp * (D - b);
            if (bp < rhs) {
                if (delta <= 0 || (b2 <= c1sq * D2 && bp <= c2 * rhs)) {
                    s = 1.0;
                } else {
                    s = smooth01((1.0 - b / (theta * D)) / delta) * smooth01((1.0 - bp / rhs) / band2);
                }
            }
        }
        if (s > 0.0) node_far(N, r, order, want_t, wt * s, &a);
        if (s >= 1.0) continue;
        const double wc = wt * (1.0 - s);
        const int64_t c0 = (int64_t)N[4], c1 = (int64_t)N[5];
        if (c0 < 0) { /* leaf: facets [start, start + count) */
            const int64_t f0 = -1 - c0;
            for (int64_t f = f0; f < f0 + c1; ++f) {
                fb[nb] = facets + FREC * f; wb[nb] = wc;
                if (++nb == LBUF) { leaf_block(fb, wb, nb, r, want_t, ctl[6], &a); nb = 0; }
            }
        } else {
#if defined(__GNUC__)
            /* the children are visited next: fetch their records (header and moments, 11 cache lines) */
            for (int c = 0; c < NREC; c += 8) {
                __builtin_prefetch(nodes + NREC * c0 + c);
                __builtin_prefetch(nodes + NREC * c1 + c);
            }
#endif
            stack[sp].k = c1; stack[sp].wt = wc; ++sp;
            stack[sp].k = c0; stack[sp].wt = wc; ++sp;
        }
    }
    if (nb > 0) leaf_block(fb, wb, nb, r, want_t, ctl[6], &a);
    const double pn0 = a.pn[0], pn1 = a.pn[1], pn2 = a.pn[2];
    /* d charges are n_f . (p_f - c_body): take r relative to the same centre (no cancellation for far origins) */
    const double uf = a.ud - (ex * a.pnf[0] + ey * a.pnf[1] + ez * a.pnf[2]);
    out[0] = 0.5 * grho * (a.uh + uf);
    out[1] = -grho * pn0; out[2] = -grho * pn1; out[3] = -grho * pn2;
    if (want_t) {
        /* T_ij = -G rho gp_ij: symmetric for the exact terms, symmetrised for the expansions */
        const double xy = -grho * 0.5 * (a.gp[1] + a.gp[3]);
        const double xz = -grho * 0.5 * (a.gp[2] + a.gp[6]);
        const double yz = -grho * 0.5 * (a.gp[5] + a.gp[7]);
        out[4] = -grho * a.gp[0]; out[5] = xy; out[6] = xz;
        out[7] = xy; out[8] = -grho * a.gp[4]; out[9] = yz;
        out[10] = xz; out[11] = yz; out[12] = -grho * a.gp[8];
    } else {
        for (int j = 4; j < 13; ++j) out[j] = 0.0;
    }
    /* Laplacian -G rho sum w: the sum is 0 outside, 4 pi inside (snap the expansions' small error), 2 pi on a facet
     * (reported for every point within stol of the surface, whichever side) */
    double wl = a.w;
    if (a.on_surface) wl = 2.0 * HOPOPT_PI;
    else if (fabs(wl) < 1.0) wl = 0.0;
    else if (fabs(wl - 4.0 * HOPOPT_PI) < 1.0) wl = 4.0 * HOPOPT_PI;
    out[13] = wl == 0.0 ? 0.0 : -grho * wl;
    out[14] = a.on_surface ? 2.0 * HOPOPT_PI : a.w;
    stats[0] += a.nnear;
    stats[1] += a.nfar;
}

int hopopt_fast_max_threads(void)
{
#ifdef _OPENMP
    return omp_get_max_threads();
#else
    return 1;
#endif
}

/* Evaluate np points.  Returns -1 - p if point p is not finite (nothing evaluated),
 * otherwise the number of points inside the body (solid-angle sum > 3 pi), which
 * the caller must re-evaluate.  stats[0], stats[1] += facets summed exactly, node
 * expansions used.  nthreads <= 0: OpenMP default. */
int64_t hopopt_fast_eval(int64_t np, const double *pts, int64_t nnode, const double *nodes,
                         const double *facets, double theta, int order, int want_t, double grho,
                         const double *ctl, int nthreads, double *out, int64_t *stats)
{
    for (int64_t p = 0; p < 3 * np; ++p)
        if (!isfinite(pts[p])) return -1 - p / 3;
    int64_t inside = 0, s0 = 0, s1 = 0;
    if (np < 2) {
        int64_t st[2] = {0, 0};
        for (int64_t p = 0; p < np; ++p) {
            eval_point(pts + 3 * p, nnode, nodes, facets, theta, order, want_t, grho, ctl, out + NOUT * p, st);
            inside += out[NOUT * p + 14] > 3.0 * HOPOPT_PI;
        }
        stats[0] += st[0]; stats[1] += st[1];
        return inside;
    }
    int nt = 1;
#ifdef _OPENMP
    nt = nthreads > 0 ? nthreads : omp_get_max_threads();
#endif
    (void)nt;
#pragma omp parallel for schedule(dynamic, 8) num_threads(nt) reduction(+ : inside, s0, s1)
    for (int64_t p = 0; p < np; ++p) {
        int64_t st[2] = {0, 0};
        eval_point(pts + 3 * p, nnode, nodes, facets, theta, order, want_t, grho, ctl, out + NOUT * p, st);
        inside += out[NOUT * p + 14] > 3.0 * HOPOPT_PI;
        s0 += st[0]; s1 += st[1];
    }
    stats[0] += s0; stats[1] += s1;
    return inside;
}

/* Node geometry and moments.  facets: nf records in tree order; for each node k its
 * facets are [start[k], end[k]); left/right child or -1 for a leaf.  Fills nodes. */
static const double QB[4][3] = {{1.0 / 3, 1.0 / 3, 1.0 / 3}, {0.6, 0.2, 0.2}, {0.2, 0.6, 0.2}, {0.2, 0.2, 0.6}};
static const double QW[4] = {-27.0 / 48, 25.0 / 48, 25.0 / 48, 25.0 / 48};

int hopopt_fast_build(int64_t nn, const int64_t *start, const int64_t *end, const int64_t *left,
                      const int64_t *right, const double *facets, int nthreads, double *nodes)
{
    int nt = 1;
#ifdef _OPENMP
    nt = nthreads > 0 ? nthreads : omp_get_max_threads();
#endif
    (void)nt;
#pragma omp parallel for schedule(dynamic, 4) num_threads(nt)
    for (int64_t k = 0; k < nn; ++k) {
        double *N = nodes + NREC * k;
        for (int j = 0; j < NREC; ++j) N[j] = 0;
        double lo[3] = {INFINITY, INFINITY, INFINITY}, hi[3] = {-INFINITY, -INFINITY, -INFINITY};
        for (int64_t f = start[k]; f < end[k]; ++f)
            for (int i = 0; i < 9; ++i) {
                const double v = facets[FREC * f + i];
                if (v < lo[i % 3]) lo[i % 3] = v;
                if (v > hi[i % 3]) hi[i % 3] = v;
            }
        double c[3];
        for (int i = 0; i < 3; ++i) c[i] = 0.5 * (lo[i] + hi[i]);
        double rad2 = 0, area = 0;
        for (int64_t f = start[k]; f < end[k]; ++f) {
            const double *F = facets + FREC * f;
            double t[3][3];
            for (int v = 0; v < 3; ++v) {
                for (int i = 0; i < 3; ++i) t[v][i] = F[3 * v + i] - c[i];
                const double d2 = t[v][0] * t[v][0] + t[v][1] * t[v][1] + t[v][2] * t[v][2];
                if (d2 > rad2) rad2 = d2;
            }
            const double ax = t[1][0] - t[0][0], ay = t[1][1] - t[0][1], az = t[1][2] - t[0][2];
            const double bx = t[2][0] - t[0][0], by = t[2][1] - t[0][1], bz = t[2][2] - t[0][2];
            const double cx = ay * bz - az * by, cy = az * bx - ax * bz, cz = ax * by - ay * bx;
            const double A = 0.5 * sqrt(cx * cx + cy * cy + cz * cz);
            area += A;
            double m[NMOM] = {0};
            for (int q = 0; q < 4; ++q) {
                const double x = QB[q][0] * t[0][0] + QB[q][1] * t[1][0] + QB[q][2] * t[2][0];
                const double y = QB[q][0] * t[0][1] + QB[q][1] * t[1][1] + QB[q][2] * t[2][1];
                const double z = QB[q][0] * t[0][2] + QB[q][1] * t[1][2] + QB[q][2] * t[2][2];
                const double w = A * QW[q];
                m[0] += w;
                m[1] += w * x; m[2] += w * y; m[3] += w * z;
                m[4] += w * x * x; m[5] += w * x * y; m[6] += w * x * z;
                m[7] += w * y * y; m[8] += w * y * z; m[9] += w * z * z;
                m[10] += w * x * x * x; m[11] += w * x * x * y; m[12] += w * x * x * z;
                m[13] += w * x * y * y; m[14] += w * x * y * z; m[15] += w * x * z * z;
                m[16] += w * y * y * y; m[17] += w * y * y * z; m[18] += w * y * z * z;
                m[19] += w * z * z * z;
            }
            const double q4[4] = {F[24], F[9], F[10], F[11]}; /* d, nx, ny, nz */
            for (int j = 0; j < NMOM; ++j)
                for (int s = 0; s < 4; ++s) N[NHDR + 4 * j + s] += q4[s] * m[j];
        }
        /* traceless parts of the second and third moments */
        for (int s = 0; s < 4; ++s) {
            double *Q = N + NHDR + 16 + s, *O = N + NHDR + 40 + s;
            const double tau = (Q[0] + Q[12] + Q[20]) / 3.0;
            Q[0] -= tau; Q[12] -= tau; Q[20] -= tau;
            const double tx = (O[0] + O[12] + O[20]) / 5.0;
            const double ty = (O[4] + O[24] + O[32]) / 5.0;
            const double tz = (O[8] + O[28] + O[36]) / 5.0;
            O[0] -= 3 * tx; O[4] -= ty; O[8] -= tz; O[12] -= tx; O[20] -= tx;
            O[24] -= 3 * ty; O[28] -= tz; O[32] -= ty; O[36] -= 3 * tz;
        }
        N[0] = c[0]; N[1] = c[1]; N[2] = c[2];
        N[3] = sqrt(rad2);
        N[4] = left[k] < 0 ? (double)(-1 - start[k]) : (double)left[k];
        N[5] = left[k] < 0 ? (double)(end[k] - start[k]) : (double)right[k];
        N[6] = area;
    }
    return 0;
}
