/* Compiled path of hopopt's polyhedral gravity (see polyhedral.py).
 * Built at install time (setup.py, one library per vector variant; see _native.py).
 * The per-vertex terms (r_i, |r_i|) are computed once and shared by the
 * edges and facets that use them. */
#include <math.h>
#include <stdint.h>
#include <stdlib.h>
#include <string.h>
#ifdef _OPENMP
#include <omp.h>
#endif

/* |h| below this times (|r_1| + |r_2| + |r_3|) counts as in the facet's plane
 * (rounding of h is ~1e-16 of the same; the solid angle a facet subtends
 * from such a point, when it is not on the facet, is below ~1e-13 sr). */
#define PLANE_TOL 1e-13

#if defined(__GNUC__)
#pragma GCC diagnostic ignored "-Wunused-function" /* sums_d: the scalar reference loop */
#endif

#define REAL double
#define FN(name) name##_d
#define SQRT sqrt
#define LOG1P log1p
#define ATAN2 atan2
#define FABS fabs
#include "_kernel.h"
#undef REAL
#undef FN
#undef SQRT
#undef LOG1P
#undef ATAN2
#undef FABS

#define REAL long double
#define FN(name) name##_ld
#define SQRT sqrtl
#define LOG1P log1pl
#define ATAN2 atan2l
#define FABS fabsl
#include "_kernel.h"
#undef REAL
#undef FN
#undef SQRT
#undef LOG1P
#undef ATAN2
#undef FABS

#define NOUT 11

/* ------------------------------------------------------------------ vector path (double)
 * The same sums as _kernel.h for REAL=double, in blocks of BLK edges/facets:
 * a gather pass computes everything but the transcendental, one call per
 * vector of glibc's libmvec (atan2, log1p; <= 4 ulp, no -ffast-math) fills
 * the block, and an accumulation pass sums with OpenMP SIMD reductions.
 * The transcendentals are ~85 % of the scalar loop's time. */
#include "_mvec.h"

#define BLK 256 /* multiple of VW */

int hopopt_vector_width(void) { return VW; }

#if defined(__AVX512F__) && defined(__GNUC__) && !defined(__clang__)
__attribute__((target("prefer-vector-width=512"))) /* 8 lanes for the gathers and FMAs */
#endif
static void sums_vec(const double *restrict buf,
                     int64_t e0, int64_t e1, const int64_t *restrict E_idx,
                     const double *restrict E_dy, int64_t ds, const double *restrict E_len,
                     int64_t f0, int64_t f1, const int64_t *restrict F_idx,
                     const double *restrict F_n, int want_tensor, double *restrict acc)
{
    double A[BLK] __attribute__((aligned(64)));
    double B[BLK] __attribute__((aligned(64)));
    double C[BLK] __attribute__((aligned(64)));
    double Q[BLK] __attribute__((aligned(64)));
    double X[BLK] __attribute__((aligned(64)));
    double Y[BLK] __attribute__((aligned(64)));
    double Z[BLK] __attribute__((aligned(64)));
    double ue = 0, gex = 0, gey = 0, gez = 0;
    double txx = 0, txy = 0, txz = 0, tyy = 0, tyz = 0, tzz = 0;
    for (int64_t k0 = e0; k0 < e1; k0 += BLK) {
        const int nb = (int)(e1 - k0 < BLK ? e1 - k0 : BLK);
        const int64_t *restrict I = E_idx + 2 * k0;
        const double *restrict D0 = E_dy + k0, *restrict D1 = E_dy + ds + k0, *restrict D2 = E_dy + 2 * ds + k0;
        const double *restrict D3 = E_dy + 3 * ds + k0, *restrict D4 = E_dy + 4 * ds + k0;
        const double *restrict D5 = E_dy + 5 * ds + k0;
        const double *restrict Ln = E_len + k0;
#pragma omp simd
        for (int j = 0; j < nb; ++j) {
            const int64_t ia = 4 * I[2 * j], ib = 4 * I[2 * j + 1];
            const double len = Ln[j];
            const double den = buf[ia + 3] + buf[ib + 3] - len;
            /* on the edge segment (den == 0) the term tends to zero: log1p(0) = 0 */
            const int ok = den > 1e-14 * len;
            const double q = 2.0 * len / (ok ? den : 1.0); /* unconditional: vectorises */
            A[j] = ok ? q : 0.0;
            const double x = buf[ia], y = buf[ia + 1], z = buf[ia + 2];
            const double d0 = D0[j], d1 = D1[j], d2 = D2[j], d3 = D3[j], d4 = D4[j], d5 = D5[j];
            const double ex = d0 * x + d1 * y + d2 * z;
            const double ey = d1 * x + d3 * y + d4 * z;
            const double ez = d2 * x + d4 * y + d5 * z;
            X[j] = ex; Y[j] = ey; Z[j] = ez;
            Q[j] = x * ex + y * ey + z * ez;
        }
        const int nv = (nb + VW - 1) / VW * VW;
        for (int j = nb; j < nv; ++j) A[j] = 0.0;
        for (int j = 0; j < nv; j += VW) v_log1p(A + j, B + j);
#pragma omp simd reduction(+:ue, gex, gey, gez)
        for (int j = 0; j < nb; ++j) {
            const double L = B[j];
            ue += Q[j] * L; gex += X[j] * L; gey += Y[j] * L; gez += Z[j] * L;
        }
        if (want_tensor) {
#pragma omp simd reduction(+:txx, txy, txz, tyy, tyz, tzz)
            for (int j = 0; j < nb; ++j) {
                const double L = B[j];
                txx += D0[j] * L; txy += D1[j] * L; txz += D2[j] * L;
                tyy += D3[j] * L; tyz += D4[j] * L; tzz += D5[j] * L;
            }
        }
    }
    double uf = 0, gfx = 0, gfy = 0, gfz = 0, wsum = 0;
    double fxx = 0, fxy = 0, fxz = 0, fyy = 0, fyz = 0, fzz = 0;
    for (int64_t k0 = f0; k0 < f1; k0 += BLK) {
        const int nb = (int)(f1 - k0 < BLK ? f1 - k0 : BLK);
        const int64_t *restrict I = F_idx + 3 * k0;
        const double *restrict N = F_n + 3 * k0;
#pragma omp simd
        for (int j = 0; j < nb; ++j) {
            const int64_t i1 = 4 * I[3 * j], i2 = 4 * I[3 * j + 1], i3 = 4 * I[3 * j + 2];
            const double x1 = buf[i1], y1 = buf[i1 + 1], z1 = buf[i1 + 2], d1 = buf[i1 + 3];
            const double x2 = buf[i2], y2 = buf[i2 + 1], z2 = buf[i2 + 2], d2 = buf[i2 + 3];
            const double x3 = buf[i3], y3 = buf[i3 + 1], z3 = buf[i3 + 2], d3 = buf[i3 + 3];
            const double cx = y2 * z3 - z2 * y3;
            const double cy = z2 * x3 - x2 * z3;
            const double cz = x2 * y3 - y2 * x3;
            A[j] = x1 * cx + y1 * cy + z1 * cz;
            B[j] = d1 * d2 * d3
                 + d1 * (x2 * x3 + y2 * y3 + z2 * z3)
                 + d2 * (x3 * x1 + y3 * y1 + z3 * z1)
                 + d3 * (x1 * x2 + y1 * y2 + z1 * z2);
            const double h = N[3 * j] * x1 + N[3 * j + 1] * y1 + N[3 * j + 2] * z1;
            Q[j] = h;
            X[j] = (A[j] != 0.0 && fabs(h) > PLANE_TOL * (d1 + d2 + d3)) ? 2.0 : 0.0;
        }
        const int nv = (nb + VW - 1) / VW * VW;
        for (int j = nb; j < nv; ++j) { A[j] = 0.0; B[j] = 1.0; }
        for (int j = 0; j < nv; j += VW) v_atan2(A + j, B + j, C + j);
#pragma omp simd reduction(+:uf, gfx, gfy, gfz, wsum)
        for (int j = 0; j < nb; ++j) {
            /* in the facet's plane: the mean of the one-sided limits, zero (see _kernel.h) */
            const double w = X[j] * C[j];
            const double h = Q[j], hw = h * w;
            uf += h * hw;
            gfx += N[3 * j] * hw; gfy += N[3 * j + 1] * hw; gfz += N[3 * j + 2] * hw;
            wsum += w;
            C[j] = w;
        }
        if (want_tensor) {
#pragma omp simd reduction(+:fxx, fxy, fxz, fyy, fyz, fzz)
            for (int j = 0; j < nb; ++j) {
                const double w = C[j], nx = N[3 * j], ny = N[3 * j + 1], nz = N[3 * j + 2];
                fxx += nx * nx * w; fxy += nx * ny * w; fxz += nx * nz * w;
                fyy += ny * ny * w; fyz += ny * nz * w; fzz += nz * nz * w;
            }
        }
    }
    acc[0] += ue - uf;
    acc[1] += gex - gfx; acc[2] += gey - gfy; acc[3] += gez - gfz;
    acc[4] += txx - fxx; acc[5] += txy - fxy; acc[6] += txz - fxz;
    acc[7] += tyy - fyy; acc[8] += tyz - fyz; acc[9] += tzz - fzz;
    acc[10] += wsum;
}

#ifndef SUMS_D
#define SUMS_D sums_vec /* -DSUMS_D=sums_d selects the scalar loop (benchmarks) */
#endif

int hopopt_abi_version(void) { return 2; } /* 2: edge dyads as (6, ne) struct-of-arrays */

int hopopt_max_threads(void)
{
#ifdef _OPENMP
    return omp_get_max_threads();
#else
    return 1;
#endif
}

/* One point is split over threads only above this many facets: below it the
 * fork/join (and, on a loaded machine, waiting for a descheduled thread)
 * costs more than the ~15 ns/facet of work it shares. */
#ifndef SPLIT_MIN_FACETS
#define SPLIT_MIN_FACETS 16384
#endif

/* Per-thread work buffer, kept between calls and grown on demand: a fresh
 * malloc of the vertex table (> 128 kB, so mmap'ed) costs its page faults on
 * every call. Freed at thread exit only (size: 64 bytes per vertex). */
static void *scratch(size_t bytes)
{
    static __thread void *buf = NULL;
    static __thread size_t cap = 0;
    if (bytes > cap) {
        free(buf);
        buf = malloc(bytes);
        cap = buf ? bytes : 0;
    }
    return buf;
}

static int point_ld(const uint8_t *use_ld, int64_t p) { return use_ld != NULL && use_ld[p]; }

static void eval_point(const double *r, int ld, long double *buf, int64_t nv, const double *V,
                       int64_t ne, const int64_t *E_idx, const double *E_dy, const double *E_len,
                       int64_t nf, const int64_t *F_idx, const double *F_n,
                       double grho, int want_tensor, double *out)
{
    if (ld) {
        long double acc[11] = {0};
        fill_ld(r, 0, nv, V, buf);
        sums_ld(buf, 0, ne, E_idx, E_dy, ne, E_len, 0, nf, F_idx, F_n, want_tensor, acc);
        finish_ld(acc, grho, want_tensor, out);
    } else {
        double acc[11] = {0};
        double *b = (double *)buf;
        fill_d(r, 0, nv, V, b);
        SUMS_D(b, 0, ne, E_idx, E_dy, ne, E_len, 0, nf, F_idx, F_n, want_tensor, acc);
        finish_d(acc, grho, want_tensor, out);
    }
}

/* Evaluate np field points.  use_ld[p] != 0 selects long double for point p.
 * nthreads <= 0 uses the OpenMP default. Returns 0 on success, -1 on
 * allocation failure. */
int hopopt_poly_eval(int64_t np, const double *pts, const uint8_t *use_ld,
                     int64_t nv, const double *V,
                     int64_t ne, const int64_t *E_idx, const double *E_dy, const double *E_len,
                     int64_t nf, const int64_t *F_idx, const double *F_n,
                     double grho, int want_tensor, int nthreads, double *out)
{
    int nt = 1;
#ifdef _OPENMP
    nt = nthreads > 0 ? nthreads : omp_get_max_threads();
#endif
    if (np == 1 && nt > 1 && nf >= SPLIT_MIN_FACETS) {
        /* One point: split vertices, edges and facets over the threads. */
        const int ld = point_ld(use_ld, 0);
        void *buf = scratch((size_t)nv * 4 * sizeof(long double));
        long double *acc_ld = calloc((size_t)nt * 11, sizeof(long double));
        double *acc_d = calloc((size_t)nt * 11, sizeof(double));
        if (!buf || !acc_ld || !acc_d) { free(acc_ld); free(acc_d); return -1; }
#pragma omp parallel num_threads(nt)
        {
            int tid = 0, nth = 1;
#ifdef _OPENMP
            tid = omp_get_thread_num(); nth = omp_get_num_threads();
#endif
            int64_t v0 = nv * tid / nth, v1 = nv * (tid + 1) / nth;
            if (ld) fill_ld(pts, v0, v1, V, (long double *)buf); else fill_d(pts, v0, v1, V, (double *)buf);
#pragma omp barrier
            int64_t e0 = ne * tid / nth, e1 = ne * (tid + 1) / nth;
            int64_t f0 = nf * tid / nth, f1 = nf * (tid + 1) / nth;
            if (ld) sums_ld((long double *)buf, e0, e1, E_idx, E_dy, ne, E_len, f0, f1, F_idx, F_n, want_tensor, acc_ld + 11 * tid);
            else SUMS_D((double *)buf, e0, e1, E_idx, E_dy, ne, E_len, f0, f1, F_idx, F_n, want_tensor, acc_d + 11 * tid);
        }
        if (ld) {
            for (int t = 1; t < nt; ++t) for (int j = 0; j < 11; ++j) acc_ld[j] += acc_ld[11 * t + j];
            finish_ld(acc_ld, grho, want_tensor, out);
        } else {
            for (int t = 1; t < nt; ++t) for (int j = 0; j < 11; ++j) acc_d[j] += acc_d[11 * t + j];
            finish_d(acc_d, grho, want_tensor, out);
        }
        free(acc_ld); free(acc_d);
        return 0;
    }
    if (np < 2 || nt < 2) {
        /* Serial: no OpenMP team at all (cheapest for single points). */
        long double *buf = scratch((size_t)nv * 4 * sizeof(long double));
        if (!buf) return -1;
        for (int64_t p = 0; p < np; ++p)
            eval_point(pts + 3 * p, point_ld(use_ld, p), buf, nv, V, ne, E_idx, E_dy, E_len,
                       nf, F_idx, F_n, grho, want_tensor, out + NOUT * p);
        return 0;
    }
    int failed = 0;
#pragma omp parallel num_threads(nt)
    {
        long double *buf = scratch((size_t)nv * 4 * sizeof(long double));
        if (!buf) {
#pragma omp atomic write
            failed = 1;
        }
#pragma omp for schedule(dynamic, 4)
        for (int64_t p = 0; p < np; ++p) {
            if (!buf) continue;
            eval_point(pts + 3 * p, point_ld(use_ld, p), buf, nv, V, ne, E_idx, E_dy, E_len,
                       nf, F_idx, F_n, grho, want_tensor, out + NOUT * p);
        }
    }
    return failed ? -1 : 0;
}
