/* Identity of one build of hopopt's native library (see _native.py and _native_build.py).
 *
 * Every variant (scalar, avx2, avx512) is a complete shared library built from the same
 * sources with different target flags; the loader asks the scalar-safe hopopt_cpu_level of
 * any of them which variants this CPU runs, then loads the widest. */
#include <stdint.h>

#ifndef HOPOPT_VARIANT
#define HOPOPT_VARIANT "unknown"
#endif
#ifndef HOPOPT_SOURCE_HASH
#define HOPOPT_SOURCE_HASH "unknown"
#endif

/* bumped whenever an entry point's signature or a shared struct changes (with _native.ABI) */
int hopopt_native_abi(void) { return 1; }

const char *hopopt_native_variant(void) { return HOPOPT_VARIANT; }

const char *hopopt_source_hash(void) { return HOPOPT_SOURCE_HASH; }

/* 2: AVX-512 F/DQ/BW/VL + AVX2 + FMA, 1: AVX2 + FMA, 0: baseline. __builtin_cpu_supports reads
 * cpuid (and XCR0: whether the OS saves the wider registers). The loader calls this in the scalar
 * variant, which runs on any CPU of its architecture. */
int hopopt_cpu_level(void)
{
#if defined(__GNUC__) && (defined(__x86_64__) || defined(__i386__))
    __builtin_cpu_init();
    int avx2 = __builtin_cpu_supports("avx2") && __builtin_cpu_supports("fma");
    int avx512 = avx2 && __builtin_cpu_supports("avx512f") && __builtin_cpu_supports("avx512dq")
                 && __builtin_cpu_supports("avx512bw") && __builtin_cpu_supports("avx512vl");
    return avx512 ? 2 : avx2 ? 1 : 0;
#else
    return 0;
#endif
}
