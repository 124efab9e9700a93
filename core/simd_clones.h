#pragma once
// Function multiversioning for the hot loops: GCC compiles a function once per listed target and the
// dynamic loader picks one by the CPU's features when the program loads (an ifunc).
//
// ICI_SIMD_CLONES (matcher, window filters): AVX-512 (x86-64-v4), AVX2 and the x86-64-v2 baseline of the
// build. The loops vectorise across pixels (no reduction is reordered), and the files that use it are
// compiled with -ffp-contract=off (core/CMakeLists.txt), so the AVX-512 clone, which has FMA, does not
// fuse a multiply and an add either: every clone does the same IEEE operations in the same order and
// gives the same results bit for bit. The integer search gains most from AVX-512: its 16-bit loops run
// 32 pixels a vector.
//
// ICI_TGV_CLONES (TGV row kernels): AVX-512, AVX2 (both with FMA) and the baseline. The clones do the
// same float operations in the same order per pixel, but FMA contraction may differ: results agree
// within float rounding.
//
// Only GCC on x86-64, and not under ThreadSanitizer: the clones' ifunc resolvers run while the dynamic
// loader relocates, before the TSan runtime is up, and their instrumented code crashes the program at
// load. Clang (the fuzzing preset) and tsan builds get the baseline alone.

#if defined(__GNUC__) && !defined(__clang__) && defined(__x86_64__) && !defined(__SANITIZE_THREAD__)
#define ICI_SIMD_CLONES __attribute__((target_clones("arch=x86-64-v4", "avx2", "default")))
#define ICI_TGV_CLONES __attribute__((target_clones("arch=x86-64-v4", "arch=x86-64-v3", "default")))
#else
#define ICI_SIMD_CLONES
#define ICI_TGV_CLONES
#endif
