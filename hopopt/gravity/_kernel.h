/* Werner & Scheeres (1997) polyhedral gravity kernel, included twice by
 * _polyhedral.c: once with REAL=double and once with REAL=long double (used
 * far from the body, where the edge and face sums cancel heavily).
 *
 * Conventions (W&S): U > 0, U -> GM/|r| far away, g = grad U.
 *   U  =  1/2 G rho [ sum_e r_e.E_e.r_e L_e - sum_f r_f.F_f.r_f w_f ]
 *   g  = -    G rho [ sum_e E_e r_e L_e     - sum_f F_f r_f w_f     ]
 *   T  =      G rho [ sum_e E_e L_e         - sum_f F_f w_f         ]
 *   lap = -   G rho   sum_f w_f
 * with F_f = n_f n_f^T, so r_f.F_f.r_f = (n_f.r_f)^2.
 *
 * out per point: U, gx, gy, gz, Txx, Txy, Txz, Tyy, Tyz, Tzz, lap  (11 values)
 */


static void FN(fill)(const double *restrict r, int64_t i0, int64_t i1,
                     const double *restrict V, REAL *restrict buf)
{
    const REAL px = r[0], py = r[1], pz = r[2];
    for (int64_t i = i0; i < i1; ++i) {
        REAL x = (REAL)V[3 * i] - px, y = (REAL)V[3 * i + 1] - py, z = (REAL)V[3 * i + 2] - pz;
        buf[4 * i] = x; buf[4 * i + 1] = y; buf[4 * i + 2] = z;
        buf[4 * i + 3] = SQRT(x * x + y * y + z * z);
    }
}

/* Raw sums over edges [e0, e1) and facets [f0, f1), added into acc[11]
 * (edge dyads E_dy as (6, ds) struct-of-arrays, ds = number of edges):
 * 0 U sum, 1-3 g sum, 4-9 tensor sum (xx xy xz yy yz zz), 10 solid-angle sum. */
static void FN(sums)(const REAL *restrict buf,
                     int64_t e0, int64_t e1, const int64_t *restrict E_idx,
                     const double *restrict E_dy, int64_t ds, const double *restrict E_len,
                     int64_t f0, int64_t f1, const int64_t *restrict F_idx,
                     const double *restrict F_n, int want_tensor, REAL *restrict acc)
{
    REAL ue = 0, gex = 0, gey = 0, gez = 0;
    REAL txx = 0, txy = 0, txz = 0, tyy = 0, tyz = 0, tzz = 0;
    for (int64_t k = e0; k < e1; ++k) {
        const REAL *a = buf + 4 * E_idx[2 * k];
        const REAL *b = buf + 4 * E_idx[2 * k + 1];
        const REAL len = (REAL)E_len[k];
        const REAL s = a[3] + b[3];
        const REAL den = s - len;
        /* On the edge segment (den == 0) the coefficient E_e r_e is zero and
         * the product tends to zero (x log x): drop the term. */
        if (!(den > (REAL)1e-14 * len)) continue;
        const REAL L = LOG1P((REAL)2 * len / den);
        /* E_dy is (6, ds) struct-of-arrays: xx xy xz yy yz zz */
        const REAL D[6] = {(REAL)E_dy[k], (REAL)E_dy[ds + k], (REAL)E_dy[2 * ds + k],
                           (REAL)E_dy[3 * ds + k], (REAL)E_dy[4 * ds + k], (REAL)E_dy[5 * ds + k]};
        const REAL x = a[0], y = a[1], z = a[2];
        const REAL ex = D[0] * x + D[1] * y + D[2] * z;
        const REAL ey = D[1] * x + D[3] * y + D[4] * z;
        const REAL ez = D[2] * x + D[4] * y + D[5] * z;
        ue += (x * ex + y * ey + z * ez) * L;
        gex += ex * L; gey += ey * L; gez += ez * L;
        if (want_tensor) {
            txx += D[0] * L; txy += D[1] * L; txz += D[2] * L;
            tyy += D[3] * L; tyz += D[4] * L; tzz += D[5] * L;
        }
    }
    REAL uf = 0, gfx = 0, gfy = 0, gfz = 0, wsum = 0;
    REAL fxx = 0, fxy = 0, fxz = 0, fyy = 0, fyz = 0, fzz = 0;
    for (int64_t f = f0; f < f1; ++f) {
        const REAL *p1 = buf + 4 * F_idx[3 * f];
        const REAL *p2 = buf + 4 * F_idx[3 * f + 1];
        const REAL *p3 = buf + 4 * F_idx[3 * f + 2];
        const REAL cx = p2[1] * p3[2] - p2[2] * p3[1];
        const REAL cy = p2[2] * p3[0] - p2[0] * p3[2];
        const REAL cz = p2[0] * p3[1] - p2[1] * p3[0];
        const REAL num = p1[0] * cx + p1[1] * cy + p1[2] * cz;
        const REAL d1 = p1[3], d2 = p2[3], d3 = p3[3];
        const REAL dd = d1 * d2 * d3
                      + d1 * (p2[0] * p3[0] + p2[1] * p3[1] + p2[2] * p3[2])
                      + d2 * (p3[0] * p1[0] + p3[1] * p1[1] + p3[2] * p1[2])
                      + d3 * (p1[0] * p2[0] + p1[1] * p2[1] + p1[2] * p2[2]);
        const REAL nx = (REAL)F_n[3 * f], ny = (REAL)F_n[3 * f + 1], nz = (REAL)F_n[3 * f + 2];
        const REAL h = nx * p1[0] + ny * p1[1] + nz * p1[2];
        /* In the facet's plane (to rounding, PLANE_TOL of the distances) the
         * solid angle jumps by 4 pi across the facet and by 2 pi across its
         * edges: take the mean of the one-sided limits, zero. A point a hair
         * off the plane (e.g. a rounded edge midpoint) would count +-pi. */
        REAL w = 0;
        if (num != 0 && FABS(h) > (REAL)PLANE_TOL * (d1 + d2 + d3)) w = (REAL)2 * ATAN2(num, dd);
        const REAL hw = h * w;
        uf += h * hw;
        gfx += nx * hw; gfy += ny * hw; gfz += nz * hw;
        wsum += w;
        if (want_tensor) {
            fxx += nx * nx * w; fxy += nx * ny * w; fxz += nx * nz * w;
            fyy += ny * ny * w; fyz += ny * nz * w; fzz += nz * nz * w;
        }
    }
    acc[0] += ue - uf;
    acc[1] += gex - gfx; acc[2] += gey - gfy; acc[3] += gez - gfz;
    acc[4] += txx - fxx; acc[5] += txy - fxy; acc[6] += txz - fxz;
    acc[7] += tyy - fyy; acc[8] += tyz - fyz; acc[9] += tzz - fzz;
    acc[10] += wsum;
}

static void FN(finish)(const REAL *restrict acc, double grho, int want_tensor, double *restrict out)
{
    const REAL G = (REAL)grho;
    out[0] = (double)((REAL)0.5 * G * acc[0]);
    out[1] = (double)(-G * acc[1]);
    out[2] = (double)(-G * acc[2]);
    out[3] = (double)(-G * acc[3]);
    for (int j = 4; j < 10; ++j) out[j] = want_tensor ? (double)(G * acc[j]) : 0.0;
    out[10] = (double)(-G * acc[10]);
}
