#pragma once
// Function multiversioning for the hot loops: GCC compiles a function once per listed target and the
// dynamic loader picks one by the CPU's features when the program loads (an ifunc).
//
// ICI_SIMD_CLONES (matcher, window filters): AVX2 and the x86-64-v2 baseline of the build. FMA is not
// enabled in the AVX2 clone, so both clones do the same IEEE operations in the same order and give the
// same results bit for bit (the loops vectorise across pixels; no reduction is reordered).
//
// ICI_TGV_CLONES (TGV row kernels): AVX-512, AVX2 (both with FMA) and the baseline. The clones do the
// same float operations in the same order per pixel, but FMA contraction may differ: results agree
// within float rounding.
//
// Only GCC on x86-64, and not under ThreadSanitizer: the clones' ifunc resolvers run while the dynamic
// loader relocates, before the TSan runtime is up, and their instrumented code crashes the program at
// load. Clang (the fuzzing preset) and tsan builds get the baseline alone.

#if defined(__GNUC__) && !defined(__clang__) && defined(__x86_64__) && !defined(__SANITIZE_THREAD__)
#define ICI_SIMD_CLONES __attribute__((target_clones("avx2", "default")))
#define ICI_TGV_CLONES __attribute__((target_clones("arch=x86-64-v4", "arch=x86-64-v3", "default")))
#else
#define ICI_SIMD_CLONES
#define ICI_TGV_CLONES
#endif
