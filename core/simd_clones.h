#pragma once
// ICI_SIMD_CLONES before a function definition makes GCC compile it twice, for AVX2 and for the
// x86-64-v2 baseline of the build, and pick one when the program loads (an ifunc resolved from the
// CPU's features): the hot loops of the matcher and its window filters run 8 floats (4 doubles) wide
// where the CPU has AVX2 and still run everywhere else. FMA is not enabled in the AVX2 clone, so both
// clones do the same IEEE operations in the same order and give the same results bit for bit (the
// loops vectorise across pixels; no reduction is reordered).
//
// Only GCC on x86-64 outside the sanitizer builds: clang (the fuzzing preset) and the sanitized builds
// get the baseline alone.

#if defined(__GNUC__) && !defined(__clang__) && defined(__x86_64__) && !defined(__SANITIZE_ADDRESS__) && \
    !defined(__SANITIZE_THREAD__)
#define ICI_SIMD_CLONES __attribute__((target_clones("avx2", "default")))
#else
#define ICI_SIMD_CLONES
#endif
