#pragma once
// The row kernels of PairMatcher (core/matcher.cpp), internal to the matcher: nothing outside
// core/matcher*.cpp includes this header. Each kernel is one whole row loop (or one pass over a plane),
// so that every per-pixel step stays in the translation unit of its loop; the few per-pixel helpers that
// both matcher.cpp's own loops and the kernels use are inline here. The kernels but decideRowScalar are
// compiled per CPU target (ICI_SIMD_CLONES, core/simd_clones.h) and every clone gives the same bits;
// callers reach them through their ifunc. Reentrant: a kernel touches only its arguments.

#include <algorithm>
#include <bit>
#include <cmath>
#include <cstddef>
#include <cstdint>
#include <limits>
#include <vector>

namespace ici::matcher_kernels {

// Branch-free selection, bit for bit the same as `m ? a : b` for a mask m of all ones or all zeros: GCC
// vectorises the loops written with it, where it leaves a ternary of floats as a branch.
inline int32_t bitsOf(float x) { return std::bit_cast<int32_t>(x); }
inline float pick(int32_t m, float a, float b) { return std::bit_cast<float>((bitsOf(a) & m) | (bitsOf(b) & ~m)); }
inline int32_t maskOf(bool c) { return -static_cast<int32_t>(c); }
// std::isfinite(x) as a mask (a comparison, which vectorises; std::isfinite does not).
inline int32_t finiteMask(float x) { return maskOf(std::abs(x) <= std::numeric_limits<float>::max()); }

// A rounded prediction meaning "no prediction here" (it was not finite): no offset has a partner.
constexpr int32_t kNoPartner = std::numeric_limits<int32_t>::min() / 4;

// A row buffer with kPad elements of border on each side whose first column starts a cache line, so the
// row loops' vector loads and stores do not straddle two lines (a 512-bit access always would, unaligned).
constexpr int kPad = 64;
template <class T> size_t paddedSize(int cols) { return static_cast<size_t>(cols + 2 * kPad) + 64 / sizeof(T); }
template <class T> T *paddedRow(std::vector<T> &buf) {
  const auto at = reinterpret_cast<uintptr_t>(buf.data());
  return reinterpret_cast<T *>((at + 63) & ~uintptr_t{63}) + kPad;
}

// --- The integer search (fixed point: PairMatcher::State::quantize)

// One row of State::quantize: aq = a · scale and bq = (b0 interpolated towards b1 by t) · scale,
// rounded, with ak, bk = 1 where finite (and 0 in aq, bq elsewhere); ak, bk may be null (not written).
// Returns bit 0: all of a finite, bit 1: all of b.
int quantizeRow(const float *__restrict a, const float *__restrict b0, const float *__restrict b1, float t, float scale,
                uint16_t *__restrict aq, uint16_t *__restrict bq, uint8_t *__restrict ak, uint8_t *__restrict bk,
                int cols);

// d[u] = min(|a[u] − b[u]|, cap): every pixel has a partner.
void diffRowFull(const uint16_t *__restrict a, const uint16_t *__restrict b, uint16_t *__restrict d, int cols, int cap);

// How many pixels of a difference row lack a partner.
enum RowMissing : uint8_t { kNoneMissing = 0, kSomeMissing = 1, kAllMissing = 2 };

// Per-pixel partner rows: row base + pq[u] of the target (valid when in [0, last] and both pixels are
// finite). d = 0 and ok = 0 where there is no partner; returns how many pixels have none.
RowMissing diffRowGather(const uint16_t *__restrict a, const uint8_t *__restrict aok, const uint16_t *__restrict tq,
                         const uint8_t *__restrict tok, size_t stride, const int32_t *__restrict pq, int base, int last,
                         uint16_t *__restrict d, uint8_t *__restrict ok, int cols, int cap);

// col[u] += add[u] (vertical window sums, modulo 2^bits).
void columnAdd16(uint16_t *col, const uint16_t *add, int cols);
void columnAdd32(uint32_t *col, const uint16_t *add, int cols);
inline void columnAddOf(uint16_t *c, const uint16_t *a, int n) { columnAdd16(c, a, n); }
inline void columnAddOf(uint32_t *c, const uint16_t *a, int n) { columnAdd32(c, a, n); }

// Window costs as integer keys: the sum of the window's absolute differences, or for a window with pixels
// lacking a partner the sum scaled to the whole window, sum · area / count rounded (so the key is always
// the window's mean difference × area · qScale, comparable across offsets and rows), and the largest
// possible key, area · qScale (a mean difference of 1.0), where the centre pixel has no partner or
// a quarter of the window or less has one. A key fits the window sums' type. Everything after the sums
// (the shiftable-window minimum, the best offset, the parabola, the distinctiveness) works on keys.

// The key of a window from its sum and its count of pixels with a partner (see above):
// floor((sum · area + ⌊count/2⌋) / count), which is the sum itself when count = area. In double, where the
// operands are exact integers (< 2^53) and the quotient's rounding error is far below 1/count, so the floor
// is the integer division's; the division vectorises, an integer one does not.
template <class Sum> inline Sum partialKey(Sum sum, int count, bool centreOk, int area, Sum invalid) {
  const double p = static_cast<double>(sum) * area + static_cast<double>(count / 2);
  const double scaled = std::floor(p / static_cast<double>(std::max(count, 1)));
  const bool use = centreOk && 4 * count > area;
  return use ? static_cast<Sum>(std::min(scaled, static_cast<double>(invalid))) : invalid;
}
// ... over a row: keys[u] from the window sums in keys[u] and their counts; centre[u] = 0 where the
// centre pixel has no partner (nullptr: all have).
void partialKeys16(uint16_t *k, const int *n, const uint8_t *c, int cols, int area, uint16_t inv);
void partialKeys32(uint32_t *k, const int *n, const uint8_t *c, int cols, int area, uint32_t inv);
inline void partialKeysOf(uint16_t *k, const int *n, const uint8_t *c, int cols, int area, uint16_t inv) {
  partialKeys16(k, n, c, cols, area, inv);
}
inline void partialKeysOf(uint32_t *k, const int *n, const uint8_t *c, int cols, int area, uint32_t inv) {
  partialKeys32(k, n, c, cols, area, inv);
}

// One key row of a stream, in one call: the vertical step of the window sums (col += add − sub; none when
// add is null: the caller started col), their reflected border columns, the horizontal window sums into
// keys, then — unless `partial` (the caller scales the sums of windows lacking partners first and takes
// the minimum itself) — the horizontal pass of the shiftable-window minimum from keys into dst.
void streamRow16(uint16_t *col, const uint16_t *add, const uint16_t *sub, const int *colAt, int cols, int r, int k,
                 bool partial, uint16_t *keys, uint16_t *dst, uint16_t *part);
void streamRow32(uint32_t *col, const uint16_t *add, const uint16_t *sub, const int *colAt, int cols, int r, int k,
                 bool partial, uint32_t *keys, uint32_t *dst, uint32_t *part);
inline void streamRowOf(uint16_t *col, const uint16_t *add, const uint16_t *sub, const int *colAt, int cols, int r,
                        int k, bool partial, uint16_t *keys, uint16_t *dst, uint16_t *part) {
  streamRow16(col, add, sub, colAt, cols, r, k, partial, keys, dst, part);
}
inline void streamRowOf(uint32_t *col, const uint16_t *add, const uint16_t *sub, const int *colAt, int cols, int r,
                        int k, bool partial, uint32_t *keys, uint32_t *dst, uint32_t *part) {
  streamRow32(col, add, sub, colAt, cols, r, k, partial, keys, dst, part);
}

// The integer search's decision for one row from its final keys cp[o][u] over the nOff offsets: per pixel
// the lowest key and its offset (the first, on ties), the parabola through it and its neighbours, and the
// lowest key more than one offset away (distinctiveness); disparity into dp, confidence into qp.
struct Decision {
  int lo;              // offset of cp[0]
  float minDistinct;   // (c2 − c1)/c2 below this → confidence 0
  float distinctRange; // ... and full confidence this far above it
};
// Columns [from, cols) one by one (Key: uint16_t or uint32_t).
template <class Key>
void decideRowScalar(const Key *const *cp, int nOff, int from, int cols, const int32_t *pq, const Decision &k,
                     float *dp, float *qp);
// 16-bit keys in vector registers, the same operations lane by lane. Returns the first column left to
// decideRowScalar.
int decideRow16(const uint16_t *const *cp, int nOff, int cols, const int32_t *pq, const Decision &k, float *dp,
                float *qp);

// --- The refinement (Lucas–Kanade along v)

// One row of the refinement's warp: out[u] = src(v + shift + d[u], u) (vShift = v + shift), Lanczos-4
// interpolated along v, with the taps' rows clamped to the frame; NaN where v + shift + d[u] falls outside
// it. `col` is src's first element.
void warpRow(const float *__restrict col, size_t stride, int rows, int cols, float vShift, const float *__restrict d,
             float *__restrict out);

// One row of the refinement's linearisation at the current estimate f, from the reference a, the warped
// target b and the reference's gradient g: the residual e = a − b (NaN where b is), and the terms of the
// normal equations g·e + g²·f, g² and the residual energy e² (where b is NaN: 0, 0 and the largest energy).
void linearizeRow(const float *__restrict a, const float *__restrict b, const float *__restrict g,
                  const float *__restrict f, int cols, float *__restrict e, float *__restrict pr, float *__restrict gg,
                  float *__restrict ee);

// The refinement's update of one pixel from the solution q of its chosen window (kNoSolution: that
// window's Σg² ≤ 1e-12) and its own current estimate f: q, else f, clamped to f ± 0.5; NaN where the
// pixel's own partner lies outside the target (e not finite).
constexpr float kNoSolution = std::numeric_limits<float>::infinity();
inline float refined(float q, float f, float e) {
  const float solved = q == kNoSolution ? f : q;
  const float clamped = std::min(std::max(solved, f - 0.5f), f + 0.5f); // std::clamp
  return pick(finiteMask(e), clamped, NAN);
}

// Every window's solution Σ(g·e + g²·f) / Σg² over one row, in place in q (which holds Σ(g·e + g²·f)),
// where Σg² > 1e-12; kNoSolution elsewhere.
void solveRow(float *__restrict q, const float *__restrict h, int cols);

// The shiftable-window choice, pass 1 over one row: hr[u], hs[u] = the lowest of res[u − reach .. u + reach]
// and its solution (padded rows valid on [−reach, cols + reach), res +∞ outside the row's columns).
void neighbourRowMin(const float *res, const float *sol, int reach, int cols, float *__restrict hr,
                     float *__restrict hs);
// ... pass 2 and the update of one row: over the nRows rows of pass 1, the lowest and its solution; the
// centre's own (resCentre, qCentre) unless that is strictly lower; then refined() into dp.
void neighbourUpdate(const float *resCentre, const float *qCentre, const float *const *hr, const float *const *hs,
                     int nRows, int cols, const float *f, const float *e, float *dp);

// Channel fusion of the refinement, over n pixels: fused = Σ q·d / Σ q over the channels with q > 0 and
// d finite; the plain mean of d where there are none (so that refinement still runs).
void fuseChannelsOf(const float *const *disp, const float *const *conf, int nCh, size_t n, float *__restrict fused);

// Step 3 of match over n pixels: per channel the confidence q times the residual plausibility
// exp(−max(0, ρ − 1.5)) (ρ = residual energy / 2σ²) and σ of d from the Hessian; then the fusion over the
// channels (DESIGN §4.3): confidence-weighted mean and spread, σ, and the mean confidence lowered by
// the channels' disagreement.
struct FusionInputs {
  const float *const *disp, *const *conf, *const *hess, *const *resid;
  const float *area; // per channel, window pixels
  int nCh;
  float var2, agreePx;
};
void fuseEstimate(const FusionInputs &in, size_t n, float *__restrict od, float *__restrict oc, float *__restrict os);

// The k-th smallest of v (non-negative and finite; k < v.size()): the value std::nth_element puts at k.
// Such floats order as their bits do as unsigned integers, so a histogram of the top 12 bits finds the
// bucket (an eighth of an octave) that holds it, and nth_element runs on that bucket alone. hist and
// bucket are scratch, reused between calls.
float kthSmallest(const std::vector<float> &v, size_t k, std::vector<uint32_t> &hist, std::vector<float> &bucket);

} // namespace ici::matcher_kernels
