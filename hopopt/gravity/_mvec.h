/* glibc libmvec vector bindings shared by _polyhedral.c and _fast.c: v_atan2 and v_log1p on VW
 * doubles at once (<= 4 ulp, no -ffast-math), or the scalar functions (VW = 1) without AVX2/AVX-512,
 * glibc >= 2.35, or with HOPOPT_NO_MVEC. */
#ifndef HOPOPT_MVEC_H
#define HOPOPT_MVEC_H
#include <math.h>
#if defined(__x86_64__) && defined(__GLIBC__) && \
    (__GLIBC__ > 2 || (__GLIBC__ == 2 && __GLIBC_MINOR__ >= 35)) && \
    (defined(__AVX512F__) || defined(__AVX2__)) && !defined(HOPOPT_NO_MVEC)
#include <immintrin.h>
#define HOPOPT_MVEC 1
#if defined(__AVX512F__)
#define VW 8
__m512d _ZGVeN8vv_atan2(__m512d, __m512d);
__m512d _ZGVeN8v_log1p(__m512d);
static inline void v_atan2(const double *y, const double *x, double *o)
{ _mm512_storeu_pd(o, _ZGVeN8vv_atan2(_mm512_loadu_pd(y), _mm512_loadu_pd(x))); }
static inline void v_log1p(const double *x, double *o)
{ _mm512_storeu_pd(o, _ZGVeN8v_log1p(_mm512_loadu_pd(x))); }
#else
#define VW 4
__m256d _ZGVdN4vv_atan2(__m256d, __m256d);
__m256d _ZGVdN4v_log1p(__m256d);
static inline void v_atan2(const double *y, const double *x, double *o)
{ _mm256_storeu_pd(o, _ZGVdN4vv_atan2(_mm256_loadu_pd(y), _mm256_loadu_pd(x))); }
static inline void v_log1p(const double *x, double *o)
{ _mm256_storeu_pd(o, _ZGVdN4v_log1p(_mm256_loadu_pd(x))); }
#endif
#else
#define VW 1
static inline void v_atan2(const double *y, const double *x, double *o) { o[0] = atan2(y[0], x[0]); }
static inline void v_log1p(const double *x, double *o) { o[0] = log1p(x[0]); }
#endif

#endif /* HOPOPT_MVEC_H */
