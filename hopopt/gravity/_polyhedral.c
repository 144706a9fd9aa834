/* Compiled path of hopopt's polyhedral gravity (see polyhedral.py).
 * Built on first use with the system C compiler and cached on disk.
 * The per-vertex terms (r_i, |r_i|) are computed once and shared by the
 * edges and facets that use them. */
#include <math.h>
#include <stdint.h>
#include <stdlib.h>
#include <string.h>
#ifdef _OPENMP
#include <omp.h>
#endif

#define REAL double
#define FN(name) name##_d
#define SQRT sqrt
#define LOG1P log1p
#define ATAN2 atan2
#include "_kernel.h"
#undef REAL
#undef FN
#undef SQRT
#undef LOG1P
#undef ATAN2

#define REAL long double
#define FN(name) name##_ld
#define SQRT sqrtl
#define LOG1P log1pl
#define ATAN2 atan2l
#include "_kernel.h"
#undef REAL
#undef FN
#undef SQRT
#undef LOG1P
#undef ATAN2

#define NOUT 11

int hopopt_abi_version(void) { return 1; }

int hopopt_max_threads(void)
{
#ifdef _OPENMP
    return omp_get_max_threads();
#else
    return 1;
#endif
}

static int point_ld(const uint8_t *use_ld, int64_t p) { return use_ld != NULL && use_ld[p]; }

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
    if (np == 1 && nt > 1 && nf >= 2048) {
        /* One point: split vertices, edges and facets over the threads. */
        const int ld = point_ld(use_ld, 0);
        void *buf = malloc((size_t)nv * 4 * (ld ? sizeof(long double) : sizeof(double)));
        long double *acc_ld = calloc((size_t)nt * 11, sizeof(long double));
        double *acc_d = calloc((size_t)nt * 11, sizeof(double));
        if (!buf || !acc_ld || !acc_d) { free(buf); free(acc_ld); free(acc_d); return -1; }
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
            if (ld) sums_ld((long double *)buf, e0, e1, E_idx, E_dy, E_len, f0, f1, F_idx, F_n, want_tensor, acc_ld + 11 * tid);
            else sums_d((double *)buf, e0, e1, E_idx, E_dy, E_len, f0, f1, F_idx, F_n, want_tensor, acc_d + 11 * tid);
        }
        if (ld) {
            for (int t = 1; t < nt; ++t) for (int j = 0; j < 11; ++j) acc_ld[j] += acc_ld[11 * t + j];
            finish_ld(acc_ld, grho, want_tensor, out);
        } else {
            for (int t = 1; t < nt; ++t) for (int j = 0; j < 11; ++j) acc_d[j] += acc_d[11 * t + j];
            finish_d(acc_d, grho, want_tensor, out);
        }
        free(buf); free(acc_ld); free(acc_d);
        return 0;
    }
    int failed = 0;
    if (np < 2) nt = 1;
#pragma omp parallel num_threads(nt)
    {
        long double *buf = malloc((size_t)nv * 4 * sizeof(long double));
        if (!buf) {
#pragma omp atomic write
            failed = 1;
        }
#pragma omp for schedule(dynamic, 4)
        for (int64_t p = 0; p < np; ++p) {
            if (!buf) continue;
            const double *r = pts + 3 * p;
            if (point_ld(use_ld, p)) {
                long double acc[11] = {0};
                fill_ld(r, 0, nv, V, buf);
                sums_ld(buf, 0, ne, E_idx, E_dy, E_len, 0, nf, F_idx, F_n, want_tensor, acc);
                finish_ld(acc, grho, want_tensor, out + NOUT * p);
            } else {
                double acc[11] = {0};
                double *b = (double *)buf;
                fill_d(r, 0, nv, V, b);
                sums_d(b, 0, ne, E_idx, E_dy, E_len, 0, nf, F_idx, F_n, want_tensor, acc);
                finish_d(acc, grho, want_tensor, out + NOUT * p);
            }
        }
        free(buf);
    }
    return failed ? -1 : 0;
}
