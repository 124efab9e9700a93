#include "core/matcher.h"

#include <algorithm>
#include <bit>
#include <cmath>
#include <cstdint>
#include <cstring>
#include <limits>
#include <type_traits>

#include <opencv2/imgproc.hpp>

#include "core/simd_clones.h"

namespace ici {
namespace {

// The refinement's residual energy of a pixel whose partner falls outside the target frame: as bad as
// the largest possible difference of normalised intensities, so windows touching the border lose the
// shiftable-window choice against real matches. (The integer search's equivalent is its largest key.)
constexpr float kInvalidCost = 1.0f;
// Noise floor (normalised intensity): below half an 8-bit grey level the residual is dominated by
// interpolation error, and a smaller sigma would call every sub-pixel residual implausible.
constexpr double kMinNoiseSigma = 0.5 / 255.0;

// Robust standard deviation of a residual image (MAD · 1.4826), from a strided sample (scratch reused).
double robustSigma(const cv::Mat &err, std::vector<float> &sample) {
  sample.clear();
  const float *p = err.ptr<float>();
  for (size_t i = 0; i < err.total(); i += 7) {
    if (std::isfinite(p[i])) sample.push_back(std::abs(p[i]));
  }
  if (sample.empty()) return kMinNoiseSigma;
  auto mid = sample.begin() + static_cast<std::ptrdiff_t>(sample.size() / 2);
  std::nth_element(sample.begin(), mid, sample.end());
  return 1.4826 * static_cast<double>(*mid);
}

// Lanczos-4 kernel (8 taps) tabulated at 1/256 px: interpolation along v only, since the matcher never
// shifts along u. Cubic interpolation biases the Lucas–Kanade estimate by ~0.04 px on fine texture;
// Lanczos-4 keeps it near 0.01 px. Rows are normalised so a constant signal stays constant.
constexpr int kTaps = 8;
constexpr int kFrac = 256;
struct LanczosTable {
  float w[kFrac + 1][kTaps];
  LanczosTable() {
    for (int f = 0; f <= kFrac; ++f) {
      const double t = static_cast<double>(f) / kFrac;
      double sum = 0;
      double tmp[kTaps];
      for (int k = 0; k < kTaps; ++k) {
        const double x = t - (k - 3); // tap k sits at floor(y) + k - 3
        double v = 1.0;
        if (std::abs(x) > 1e-12) {
          const double px = M_PI * x;
          v = std::abs(x) < 4.0 ? 4.0 * std::sin(px) * std::sin(px / 4.0) / (px * px) : 0.0;
        }
        tmp[k] = v;
        sum += v;
      }
      for (int k = 0; k < kTaps; ++k) w[f][k] = static_cast<float>(tmp[k] / sum);
    }
  }
};
const LanczosTable &lanczos() {
  static const LanczosTable table;
  return table;
}

// One row of the refinement's warp: out[u] = src(v + shift + d[u], u) (vShift = v + shift), Lanczos-4
// interpolated along v, with the taps' rows clamped to the frame; NaN where v + shift + d[u] falls
// outside it. `col` is src's first element. Blocks of kBlock columns whose taps all start on one row
// (the common case: the disparity changes slowly along u) read the 8 rows as contiguous vectors; other
// blocks, and the last columns, gather each tap. Only the weights are gathered in the former; both are
// gathers over computed indices, which the AVX2 and AVX-512 clones vectorise (matcher.cpp is compiled with
// GCC's gathers enabled). Every path sums the taps in the same order, so all give the same bits.
ICI_SIMD_CLONES void warpRow(const float *__restrict col, size_t stride, int rows, int cols, float vShift,
                             const float *__restrict d, float *__restrict out) {
  constexpr int kBlock = 16;
  const float *w = lanczos().w[0];
  const float maxY = static_cast<float>(rows - 1);
  const auto step = static_cast<int32_t>(stride);
  auto gathered = [&](int u) { // one column, every tap gathered
    const float y = vShift + d[u];
    const bool inside = y >= 0.0f && y <= maxY;
    const float ys = inside ? y : 0.0f;
    const auto y0 = static_cast<int32_t>(ys);
    const float t = ys - static_cast<float>(y0);
    const int32_t wAt = static_cast<int32_t>(t * kFrac + 0.5f) * kTaps;
    float acc = 0.0f;
#pragma GCC unroll 8
    for (int k = 0; k < kTaps; ++k) {
      const int32_t yy = std::min(std::max(y0 + k - 3, 0), rows - 1);
      acc += w[wAt + k] * col[yy * step + u];
    }
    out[u] = inside ? acc : NAN;
  };
  int u = 0;
  for (; u + kBlock <= cols; u += kBlock) {
    int32_t y0[kBlock], wAt[kBlock];
    int32_t lo = std::numeric_limits<int32_t>::max(), hi = std::numeric_limits<int32_t>::min(), outside = 0;
    for (int l = 0; l < kBlock; ++l) {
      const float y = vShift + d[u + l];
      const bool inside = y >= 0.0f && y <= maxY;
      const float ys = inside ? y : 0.0f;
      y0[l] = static_cast<int32_t>(ys);
      wAt[l] = static_cast<int32_t>((ys - static_cast<float>(y0[l])) * kFrac + 0.5f) * kTaps;
      lo = std::min(lo, y0[l]);
      hi = std::max(hi, y0[l]);
      outside |= !inside;
    }
    if (lo != hi || outside || lo < 3 || lo + 4 >= rows) {
      for (int l = 0; l < kBlock; ++l) gathered(u + l);
      continue;
    }
    const float *r0 = col + static_cast<std::ptrdiff_t>(lo - 3) * step + u;
    for (int l = 0; l < kBlock; ++l) {
      float acc = 0.0f;
#pragma GCC unroll 8
      for (int k = 0; k < kTaps; ++k) acc += w[wAt[l] + k] * r0[static_cast<std::ptrdiff_t>(k) * step + l];
      out[u + l] = acc;
    }
  }
  for (; u < cols; ++u) gathered(u);
}

// Branch-free selection, bit for bit the same as `m ? a : b` for a mask m of all ones or all zeros: GCC
// vectorises the loops written with it, where it leaves a ternary of floats as a branch.
inline int32_t bitsOf(float x) { return std::bit_cast<int32_t>(x); }
inline float pick(int32_t m, float a, float b) { return std::bit_cast<float>((bitsOf(a) & m) | (bitsOf(b) & ~m)); }
inline int32_t maskOf(bool c) { return -static_cast<int32_t>(c); }
// std::isfinite(x) as a mask (a comparison, which vectorises; std::isfinite does not).
inline int32_t finiteMask(float x) { return maskOf(std::abs(x) <= std::numeric_limits<float>::max()); }

// The integer search in fixed point (DESIGN §4.2's window cost, issue 6's kernel). Normalised
// intensities become integers (· qScale), the absolute differences 16-bit, and the window sums exact
// integers: 16-bit where the largest window cannot overflow them, else 32-bit. Being exact, the sums
// do not depend on the order they are formed in, so the streamed search (running sums down the rows)
// and the reference (every window summed afresh) agree to the bit by construction.
constexpr int kMaxScale = 4096;  // finer than any camera's grey levels after normalisation
constexpr int kMinScale16 = 512; // below this, use 32-bit sums with kMaxScale instead
constexpr int kMaxSpan = 32;     // shiftable-window span: windows up to 41 (config) give 21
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

// x · scale rounded, clamped to [0, 65535]: a negative intensity (dark noise) is black to the search.
inline uint16_t toFixed(float x, float scale) {
  const float y = std::min(std::max(x * scale, 0.0f), 65535.0f);
  return static_cast<uint16_t>(std::floor(y + 0.5f));
}

// One row of PairMatcher::quantize: aq = a · scale and bq = (b0 interpolated towards b1 by t) · scale,
// rounded, with ak, bk = 1 where finite (and 0 in aq, bq elsewhere); ak, bk may be null (not written).
// Returns bit 0: all of a finite, bit 1: all of b.
ICI_SIMD_CLONES int quantizeRow(const float *__restrict a, const float *__restrict b0, const float *__restrict b1,
                                float t, float scale, uint16_t *__restrict aq, uint16_t *__restrict bq,
                                uint8_t *__restrict ak, uint8_t *__restrict bk, int cols) {
  int32_t aAll = -1, bAll = -1;
  auto one = [&](int u, float b, auto masks) {
    const int32_t ma = finiteMask(a[u]), mb = finiteMask(b);
    aq[u] = toFixed(pick(ma, a[u], 0.0f), scale);
    bq[u] = toFixed(pick(mb, b, 0.0f), scale);
    if constexpr (decltype(masks)::value) {
      ak[u] = static_cast<uint8_t>(ma & 1);
      bk[u] = static_cast<uint8_t>(mb & 1);
    }
    aAll &= ma;
    bAll &= mb;
  };
  // (Separate loops: under one condition GCC masks every load of b1, and every store of the masks.)
  auto run = [&](auto masks) {
    if (t > 0.0f)
      for (int u = 0; u < cols; ++u) one(u, (1.0f - t) * b0[u] + t * b1[u], masks);
    else
      for (int u = 0; u < cols; ++u) one(u, b0[u], masks);
  };
  if (ak != nullptr)
    run(std::true_type{});
  else
    run(std::false_type{});
  return (aAll & 1) | ((bAll & 1) << 1);
}

// d[u] = min(|a[u] − b[u]|, cap): every pixel has a partner. In 16-bit vector registers, |a − b| as
// max − min: written on scalars, GCC promotes to int and turns the difference into blends (~5× the
// instructions); the last columns go through the scalar form.
ICI_SIMD_CLONES void diffRowFull(const uint16_t *__restrict a, const uint16_t *__restrict b, uint16_t *__restrict d,
                                 int cols, int cap) {
  using U = uint16_t __attribute__((vector_size(32)));
  constexpr int kN = 16;
  const auto c = static_cast<uint16_t>(cap);
  const U cv = U{} + c;
  int u = 0;
  for (; u + kN <= cols; u += kN) {
    U x, y;
    std::memcpy(&x, a + u, sizeof x);
    std::memcpy(&y, b + u, sizeof y);
    U e = (x > y ? x : y) - (x < y ? x : y);
    e = e < cv ? e : cv;
    std::memcpy(d + u, &e, sizeof e);
  }
  for (; u < cols; ++u) {
    const uint16_t x = static_cast<uint16_t>(std::max(a[u], b[u]) - std::min(a[u], b[u]));
    d[u] = std::min(x, c);
  }
}

// How many pixels of a difference row lack a partner.
enum RowMissing : uint8_t { kNoneMissing = 0, kSomeMissing = 1, kAllMissing = 2 };

// Per-pixel partner rows: row base + pq[u] of the target (valid when in [0, last] and both pixels are
// finite). d = 0 and ok = 0 where there is no partner; returns how many pixels have none.
ICI_SIMD_CLONES RowMissing diffRowGather(const uint16_t *__restrict a, const uint8_t *__restrict aok,
                                   const uint16_t *__restrict tq, const uint8_t *__restrict tok, size_t stride,
                                   const int32_t *__restrict pq, int base, int last, uint16_t *__restrict d,
                                   uint8_t *__restrict ok, int cols, int cap) {
  int found = 0;
  for (int u = 0; u < cols; ++u) {
    const int j = base + pq[u];
    const int in = static_cast<int>(j >= 0) & static_cast<int>(j <= last);
    const size_t at = static_cast<size_t>(in ? j : 0) * stride + static_cast<size_t>(u);
    const int valid = in & aok[u] & tok[at];
    const int x = std::min(std::abs(static_cast<int>(a[u]) - static_cast<int>(tq[at])), cap);
    d[u] = static_cast<uint16_t>(valid ? x : 0);
    ok[u] = static_cast<uint8_t>(valid);
    found += valid;
  }
  return found == cols ? kNoneMissing : found == 0 ? kAllMissing : kSomeMissing;
}

// Vertical running sum: col[u] += add[u] − sub[u] (modulo 2^bits; exact where the true sum fits).
template <class Sum>
inline __attribute__((always_inline)) void columnStep(Sum *__restrict col, const uint16_t *__restrict add,
                                                      const uint16_t *__restrict sub, int cols) {
  for (int u = 0; u < cols; ++u) col[u] = static_cast<Sum>(col[u] + add[u] - sub[u]);
}
template <class Sum>
inline __attribute__((always_inline)) void columnAdd(Sum *__restrict col, const uint16_t *__restrict add, int cols) {
  for (int u = 0; u < cols; ++u) col[u] = static_cast<Sum>(col[u] + add[u]);
}
ICI_SIMD_CLONES void columnAdd16(uint16_t *col, const uint16_t *add, int cols) { columnAdd(col, add, cols); }
ICI_SIMD_CLONES void columnAdd32(uint32_t *col, const uint16_t *add, int cols) { columnAdd(col, add, cols); }
inline void columnAddOf(uint16_t *c, const uint16_t *a, int n) { columnAdd16(c, a, n); }
inline void columnAddOf(uint32_t *c, const uint16_t *a, int n) { columnAdd32(c, a, n); }

// Eight floats (or ints) in one vector register (GCC vector extensions: AVX in the AVX2 clone, two SSE
// halves in the baseline). Every lane does the same IEEE operations as the scalar code would, so both
// clones give the same bits. Vectors pass by reference: by value they would change the baseline's ABI.
using F8 = float __attribute__((vector_size(32)));
using I8 = int32_t __attribute__((vector_size(32)));
constexpr int kLanes = 8;

// Window costs as integer keys: the sum of the window's absolute differences, or for a window with pixels
// lacking a partner the sum scaled to the whole window, sum · area / count rounded (so the key is always
// the window's mean difference × area · qScale, comparable across offsets and rows), and the largest
// possible key, area · qScale (a mean difference of 1.0), where the centre pixel has no partner or
// a quarter of the window or less has one. A key fits the window sums' type. Everything after the sums
// (the shiftable-window minimum, the best offset, the parabola, the distinctiveness) works on keys.

// Horizontal window sums of a row of vertical sums (col[u] valid for u in [−r, cols + r), the border
// reflected): key[u] = Σ_{|j| ≤ r} col[u + j].
template <class Sum, int R>
inline __attribute__((always_inline)) void windowRowFixed(const Sum *__restrict col, Sum *__restrict key, int cols) {
  for (int u = 0; u < cols; ++u) {
    Sum s = col[u - R];
    for (int j = -R + 1; j <= R; ++j) s = static_cast<Sum>(s + col[u + j]);
    key[u] = s;
  }
}
// 9 × 9 (r = 4) in two passes of three taps, part[u] = col[u − 1] + col[u] + col[u + 1] and then
// key[u] = part[u − 3] + part[u] + part[u + 3]: 6 loads and 4 additions a vector instead of 9 and 8.
// part needs [−3, cols + 3); it is made from the aligned column below −3 so that its stores are aligned
// (col and part: padded rows, paddedRow).
template <class Sum>
inline __attribute__((always_inline)) void windowRow9(const Sum *__restrict col, Sum *__restrict part,
                                                      Sum *__restrict key, int cols) {
  constexpr int kFrom = -64 / static_cast<int>(sizeof(Sum)); // a cache line below 0
  static_assert(-kFrom + 1 <= kPad);
  for (int u = kFrom; u < cols + 3; ++u) part[u] = static_cast<Sum>(col[u - 1] + col[u] + col[u + 1]);
  for (int u = 0; u < cols; ++u) key[u] = static_cast<Sum>(part[u - 3] + part[u] + part[u + 3]);
}
template <class Sum>
inline __attribute__((always_inline)) void windowRowAny(const Sum *__restrict col, Sum *__restrict key, int cols,
                                                        int r) {
  switch (r) {
  case 0: return windowRowFixed<Sum, 0>(col, key, cols);
  case 1: return windowRowFixed<Sum, 1>(col, key, cols);
  case 2: return windowRowFixed<Sum, 2>(col, key, cols);
  case 3: return windowRowFixed<Sum, 3>(col, key, cols);
  case 4: return windowRowFixed<Sum, 4>(col, key, cols);
  case 5: return windowRowFixed<Sum, 5>(col, key, cols);
  case 6: return windowRowFixed<Sum, 6>(col, key, cols);
  case 7: return windowRowFixed<Sum, 7>(col, key, cols);
  default: break;
  }
  // Larger windows: tap by tap over the row.
  for (int u = 0; u < cols; ++u) key[u] = col[u - r];
  for (int j = -r + 1; j <= r; ++j)
    for (int u = 0; u < cols; ++u) key[u] = static_cast<Sum>(key[u] + col[u + j]);
}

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
template <class Sum>
inline __attribute__((always_inline)) void partialKeysAny(Sum *__restrict keys, const int *__restrict count,
                                                          const uint8_t *__restrict centre, int cols, int area,
                                                          Sum invalid) {
  if (centre == nullptr)
    for (int u = 0; u < cols; ++u) keys[u] = partialKey<Sum>(keys[u], count[u], true, area, invalid);
  else
    for (int u = 0; u < cols; ++u) keys[u] = partialKey<Sum>(keys[u], count[u], centre[u] != 0, area, invalid);
}
ICI_SIMD_CLONES void partialKeys16(uint16_t *k, const int *n, const uint8_t *c, int cols, int area, uint16_t inv) {
  partialKeysAny(k, n, c, cols, area, inv);
}
ICI_SIMD_CLONES void partialKeys32(uint32_t *k, const int *n, const uint8_t *c, int cols, int area, uint32_t inv) {
  partialKeysAny(k, n, c, cols, area, inv);
}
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
template <class Sum>
inline __attribute__((always_inline)) void streamRowAny(Sum *col, const uint16_t *add, const uint16_t *sub,
                                                        const int *colAt, int cols, int r, int k, bool partial,
                                                        Sum *keys, Sum *dst, Sum *part) {
  if (add != nullptr) columnStep(col, add, sub, cols);
  for (int j = 1; j <= r; ++j) {
    col[-j] = col[colAt[-j]];
    col[cols - 1 + j] = col[colAt[cols - 1 + j]];
  }
  if (r == 4)
    windowRow9(col, part, keys, cols);
  else
    windowRowAny(col, keys, cols, r);
  if (!partial && k > 1) WindowFilter::rowMinPadded(keys, dst, cols, k);
}
ICI_SIMD_CLONES void streamRow16(uint16_t *col, const uint16_t *add, const uint16_t *sub, const int *colAt, int cols,
                                 int r, int k, bool partial, uint16_t *keys, uint16_t *dst, uint16_t *part) {
  streamRowAny(col, add, sub, colAt, cols, r, k, partial, keys, dst, part);
}
ICI_SIMD_CLONES void streamRow32(uint32_t *col, const uint16_t *add, const uint16_t *sub, const int *colAt, int cols,
                                 int r, int k, bool partial, uint32_t *keys, uint32_t *dst, uint32_t *part) {
  streamRowAny(col, add, sub, colAt, cols, r, k, partial, keys, dst, part);
}
inline void streamRowOf(uint16_t *col, const uint16_t *add, const uint16_t *sub, const int *colAt, int cols, int r,
                        int k, bool partial, uint16_t *keys, uint16_t *dst, uint16_t *part) {
  streamRow16(col, add, sub, colAt, cols, r, k, partial, keys, dst, part);
}
inline void streamRowOf(uint32_t *col, const uint16_t *add, const uint16_t *sub, const int *colAt, int cols, int r,
                        int k, bool partial, uint32_t *keys, uint32_t *dst, uint32_t *part) {
  streamRow32(col, add, sub, colAt, cols, r, k, partial, keys, dst, part);
}

// The integer search's decision for one pixel from its final keys cp[o][u] over the nOff offsets: the
// lowest key and its offset (the first, on ties), the parabola through it and its neighbours, and the
// lowest key more than one offset away (distinctiveness). The vector version below does the same
// operations lane by lane.
struct Decision {
  int lo;               // offset of cp[0]
  float minDistinct;    // (c2 − c1)/c2 below this → confidence 0
  float distinctRange;  // ... and full confidence this far above it
};
template <class Key>
inline void decideColumn(const Key *const *cp, int nOff, int u, int32_t centre, const Decision &k, float &dOut,
                         float &qOut) {
  Key best = cp[0][u], prev = best, cm = best, cq = best;
  int at = 0;
  for (int o = 1; o < nOff; ++o) {
    const Key x = cp[o][u];
    cq = at == o - 1 ? x : cq; // the right neighbour of the best so far
    const bool lower = x < best;
    cm = lower ? prev : cm;
    best = lower ? x : best;
    at = lower ? o : at;
    prev = x;
  }
  Key second = std::numeric_limits<Key>::max();
  bool found = false;
  for (int o = 0; o < nOff; ++o) {
    const int d = at - o;
    const bool far = d > 1 || d < -1;
    found |= far;
    second = far && cp[o][u] < second ? cp[o][u] : second;
  }
  const bool interior = at > 0 && at < nOff - 1;
  const float c1 = static_cast<float>(best), c2 = static_cast<float>(second);
  const float den = static_cast<float>(cm) - 2.0f * c1 + static_cast<float>(cq);
  float sub = 0.5f * (static_cast<float>(cm) - static_cast<float>(cq)) / den;
  sub = std::min(std::max(sub, -0.5f), 0.5f);
  sub = interior && den > 0.0f ? sub : 0.0f;
  const float edge = interior ? 1.0f : 0.0f; // a minimum on the border of the range: the truth may lie outside
  const float distinct = found ? (c2 - c1) / std::max(c2, 1e-9f) : 0.5f;
  const float q = std::min(std::max((distinct - k.minDistinct) / k.distinctRange, 0.0f), 1.0f);
  dOut = centre == kNoPartner ? NAN : static_cast<float>(centre + k.lo + at) + sub;
  qOut = edge * q;
}
template <class Key>
void decideRowScalar(const Key *const *cp, int nOff, int from, int cols, const int32_t *pq, const Decision &k,
                     float *dp, float *qp) {
  for (int u = from; u < cols; ++u) decideColumn(cp, nOff, u, pq[u], k, dp[u], qp[u]);
}
// 16-bit keys, sixteen pixels per vector, two vectors side by side (each offset's step depends on the
// one before; independent vectors hide that latency). Returns the first column left to the scalar code.
ICI_SIMD_CLONES int decideRow16(const uint16_t *const *cp, int nOff, int cols, const int32_t *pq, const Decision &k,
                                float *dp, float *qp) {
  using U = uint16_t __attribute__((vector_size(32)));
  using S = int16_t __attribute__((vector_size(32)));
  constexpr int kN = 16, kGroup = 2;
  // With four offsets or more some offset always lies more than one away from the best (`found`).
  if (nOff < 4) return 0;
  int u = 0;
  for (; u + kGroup * kN <= cols; u += kGroup * kN) {
    U best[kGroup], cm[kGroup], cq[kGroup], second[kGroup];
    S at[kGroup];
    const S found[kGroup] = {S{} - 1, S{} - 1};
    // Pass 1: the lowest key, its offset and its neighbours, as decideColumn finds them (x < best ⇔
    // min(x, best) ≠ best; the first of equal keys stays).
    U prev[kGroup];
#pragma GCC unroll 2
    for (int g = 0; g < kGroup; ++g) {
      std::memcpy(&best[g], cp[0] + u + g * kN, sizeof(U));
      prev[g] = cm[g] = cq[g] = best[g];
      at[g] = S{} + 0;
    }
    for (int o = 1; o < nOff; ++o) {
      const S ou = S{} + static_cast<int16_t>(o), before = S{} + static_cast<int16_t>(o - 1);
#pragma GCC unroll 2
      for (int g = 0; g < kGroup; ++g) {
        U x;
        std::memcpy(&x, cp[o] + u + g * kN, sizeof x);
        cq[g] = at[g] == before ? x : cq[g]; // the right neighbour of the best so far
        const U m = x < best[g] ? x : best[g]; // (an unsigned minimum)
        const S stays = m == best[g];
        cm[g] = stays ? cm[g] : prev[g];
        at[g] = stays ? at[g] : ou;
        best[g] = m;
        prev[g] = x;
      }
    }
    // Pass 2: the lowest key more than one offset away.
#pragma GCC unroll 2
    for (int g = 0; g < kGroup; ++g) second[g] = U{} + std::numeric_limits<uint16_t>::max();
    for (int o = 0; o < nOff; ++o) {
      const auto os = static_cast<int16_t>(o);
#pragma GCC unroll 2
      for (int g = 0; g < kGroup; ++g) {
        U x;
        std::memcpy(&x, cp[o] + u + g * kN, sizeof x);
        S d = at[g] - os;
        d = d < 0 ? -d : d;
        const U lower = x < second[g] ? x : second[g];
        second[g] = d > 1 ? lower : second[g];
      }
    }
    for (int g = 0; g < kGroup; ++g) {
      const S interiorS = (at[g] > 0) & (at[g] < static_cast<int16_t>(nOff - 1));
      for (int h = 0; h < 2; ++h) { // each half as eight 32-bit lanes
        using U8 = uint16_t __attribute__((vector_size(16)));
        using S8 = int16_t __attribute__((vector_size(16)));
        auto half = [h](const auto &x) {
          return h == 0 ? __builtin_shufflevector(x, x, 0, 1, 2, 3, 4, 5, 6, 7)
                        : __builtin_shufflevector(x, x, 8, 9, 10, 11, 12, 13, 14, 15);
        };
        const U8 b8 = half(best[g]), s8 = half(second[g]), m8 = half(cm[g]), q8 = half(cq[g]);
        const S8 in8 = half(interiorS), f8 = half(found[g]), a8 = half(at[g]);
        const I8 interior = __builtin_convertvector(in8, I8);
        const I8 foundI = __builtin_convertvector(f8, I8);
        const F8 c1 = __builtin_convertvector(b8, F8), c2 = __builtin_convertvector(s8, F8);
        const F8 fm = __builtin_convertvector(m8, F8), fq = __builtin_convertvector(q8, F8);
        const F8 den = fm - 2.0f * c1 + fq;
        F8 sub = 0.5f * (fm - fq) / den;
        sub = sub < -0.5f ? F8{} - 0.5f : sub;
        sub = sub > 0.5f ? F8{} + 0.5f : sub;
        sub = interior & (den > 0.0f) ? sub : F8{} + 0.0f;
        const F8 edge = interior ? F8{} + 1.0f : F8{} + 0.0f;
        const F8 floor2 = c2 < 1e-9f ? F8{} + 1e-9f : c2;
        const F8 distinct = foundI ? (c2 - c1) / floor2 : F8{} + 0.5f;
        F8 q = (distinct - k.minDistinct) / k.distinctRange;
        q = q < 0.0f ? F8{} + 0.0f : q;
        q = q > 1.0f ? F8{} + 1.0f : q;
        q = edge * q;
        const int at0 = u + g * kN + h * kLanes;
        I8 centre;
        std::memcpy(&centre, pq + at0, sizeof centre);
        F8 d = __builtin_convertvector(centre + k.lo + __builtin_convertvector(a8, I8), F8) + sub;
        d = centre == kNoPartner ? F8{} + NAN : d;
        std::memcpy(dp + at0, &d, sizeof d);
        std::memcpy(qp + at0, &q, sizeof q);
      }
    }
  }
  return u;
}

// n ≤ 8 lanes from p, the rest `fill` (a row's last columns go through the same vector code).
inline void loadN(F8 &x, const float *p, int n, float fill = 0.0f) {
  if (n == kLanes) {
    std::memcpy(&x, p, sizeof x);
    return;
  }
  x = F8{} + fill;
  std::memcpy(&x, p, sizeof(float) * static_cast<size_t>(n));
}
inline void storeN(float *p, const F8 &x, int n) { std::memcpy(p, &x, sizeof(float) * static_cast<size_t>(n)); }

// One row of the refinement's linearisation at the current estimate f, from the reference a, the warped
// target b and the reference's gradient g: the residual e = a − b (NaN where b is), and the terms of the
// normal equations g·e + g²·f, g² and the residual energy e² (0, 0, kInvalidCost where b is NaN).
ICI_SIMD_CLONES void linearizeRow(const float *__restrict a, const float *__restrict b, const float *__restrict g,
                                  const float *__restrict f, int cols, float *__restrict e, float *__restrict pr,
                                  float *__restrict gg, float *__restrict ee) {
  for (int u = 0; u < cols; ++u) {
    const int32_t ok = finiteMask(b[u]);
    const float ev = pick(ok, a[u] - b[u], 0.0f);
    e[u] = pick(ok, ev, NAN);
    // Gauss–Newton for one disparity per window, each pixel linearised at its own current estimate
    // f: δ = Σ g²·f + Σ g·e over Σ g². (The plain update f + Σ g·e / Σ g² would keep each pixel's
    // deviation from its window mean forever, and with it the noise of the cascade prediction.)
    pr[u] = pick(ok, g[u] * ev + g[u] * g[u] * f[u], 0.0f);
    gg[u] = pick(ok, g[u] * g[u], 0.0f);
    ee[u] = pick(ok, ev * ev, kInvalidCost);
  }
}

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
ICI_SIMD_CLONES void solveRow(float *__restrict q, const float *__restrict h, int cols) {
  for (int u = 0; u < cols; ++u) q[u] = h[u] > 1e-12f ? q[u] / h[u] : kNoSolution;
}

// The refinement's shiftable-window choice: each pixel takes the solution q of the window, among those
// containing it, whose residual is lowest: its own, else the first of the lowest in scan order (rows
// ascending, then du ascending) among its neighbours' within ±reach, if that is strictly lower than its
// own. The choice is separable and done in two passes that give exactly what the 2-D scan gives: the
// first pass takes each row's lowest over du (the first of equals), the second the lowest of those over
// the rows (the first of equals, so the first in scan order), then compares with the centre. NaN and +∞
// residuals are never chosen, as in the scan; a row's ends are padded with +∞. (2·reach + 1 compares per
// pixel and pass instead of (2·reach + 1)² in one.)

// Pass 1 over one row: hr[u], hs[u] = the lowest of res[u − reach .. u + reach] and its solution. `res`
// and `sol` are padded rows valid on [−reach, cols + reach), res being +∞ outside the row's columns.
ICI_SIMD_CLONES void neighbourRowMin(const float *res, const float *sol, int reach, int cols, float *__restrict hr,
                                     float *__restrict hs) {
  constexpr float kInf = std::numeric_limits<float>::infinity();
  int u = 0;
  for (; u + kLanes <= cols; u += kLanes) {
    F8 best = F8{} + kInf, q = F8{} + 0.0f;
    for (int du = -reach; du <= reach; ++du) {
      F8 x, y;
      std::memcpy(&x, res + u + du, sizeof x);
      std::memcpy(&y, sol + u + du, sizeof y);
      const I8 lower = x < best;
      best = lower ? x : best;
      q = lower ? y : q;
    }
    std::memcpy(hr + u, &best, sizeof best);
    std::memcpy(hs + u, &q, sizeof q);
  }
  for (; u < cols; ++u) {
    float best = kInf, q = 0.0f;
    for (int du = -reach; du <= reach; ++du) {
      const float x = res[u + du];
      q = x < best ? sol[u + du] : q;
      best = x < best ? x : best;
    }
    hr[u] = best;
    hs[u] = q;
  }
}

// Pass 2 and the update of one row: over the nRows rows of pass 1 that lie in the frame (in order), the
// lowest and its solution; the centre's own (resCentre, qCentre) unless that is strictly lower; then
// refined().
ICI_SIMD_CLONES void neighbourUpdate(const float *resCentre, const float *qCentre, const float *const *hr,
                                     const float *const *hs, int nRows, int cols, const float *f, const float *e,
                                     float *dp) {
  constexpr float kInf = std::numeric_limits<float>::infinity();
  int u = 0;
  for (; u + kLanes <= cols; u += kLanes) {
    F8 best = F8{} + kInf, q = F8{} + 0.0f;
    for (int i = 0; i < nRows; ++i) {
      F8 x, y;
      std::memcpy(&x, hr[i] + u, sizeof x);
      std::memcpy(&y, hs[i] + u, sizeof y);
      const I8 lower = x < best;
      best = lower ? x : best;
      q = lower ? y : q;
    }
    F8 rc, qc, fv, ev;
    std::memcpy(&rc, resCentre + u, sizeof rc);
    std::memcpy(&qc, qCentre + u, sizeof qc);
    std::memcpy(&fv, f + u, sizeof fv);
    std::memcpy(&ev, e + u, sizeof ev);
    q = best < rc ? q : qc;
    const F8 solved = q == kNoSolution ? fv : q;
    F8 clamped = solved < fv - 0.5f ? fv - 0.5f : solved;
    clamped = fv + 0.5f < clamped ? fv + 0.5f : clamped;
    const I8 finite = (ev >= -std::numeric_limits<float>::max()) & (ev <= std::numeric_limits<float>::max());
    const F8 d = finite ? clamped : F8{} + NAN;
    std::memcpy(dp + u, &d, sizeof d);
  }
  for (; u < cols; ++u) {
    float best = kInf, q = 0.0f;
    for (int i = 0; i < nRows; ++i) {
      const float x = hr[i][u];
      q = x < best ? hs[i][u] : q;
      best = x < best ? x : best;
    }
    dp[u] = refined(best < resCentre[u] ? q : qCentre[u], f[u], e[u]);
  }
}

// e^x for x ≤ 0 (0 below −87): Cody–Waite reduction by ln 2 and Cephes' degree-6 polynomial, within
// 2 ulp of expf. Plain arithmetic and bit operations, so the loops that call it vectorise (expf does not).
inline float expNonPositive(float xIn) {
  const float x = std::max(xIn, -87.0f);
  const int32_t k = -static_cast<int32_t>(0.5f - x * 1.44269504088896341f); // round(x / ln 2), x ≤ 0
  const auto kf = static_cast<float>(k);
  const float r = (x - kf * 0.693359375f) - kf * -2.12194440e-4f;
  float p = 1.9875691500e-4f * r + 1.3981999507e-3f;
  p = p * r + 8.3334519073e-3f;
  p = p * r + 4.1665795894e-2f;
  p = p * r + 1.6666665459e-1f;
  p = p * r + 5.0000001201e-1f;
  p = p * (r * r) + r + 1.0f;
  const float y = p * std::bit_cast<float>((k + 127) << 23);
  return pick(maskOf(xIn >= -87.0f), y, 0.0f);
}

// Channel fusion of the refinement, over n pixels: fused = Σ q·d / Σ q over the channels with q > 0 and
// d finite; the plain mean of d where there are none (so that refinement still runs).
ICI_SIMD_CLONES void fuseChannelsOf(const float *const *disp, const float *const *conf, int nCh, size_t n,
                                    float *__restrict fused) {
  const auto channels = static_cast<float>(nCh);
  for (size_t i = 0; i < n; i += kLanes) {
    const int m = static_cast<int>(std::min<size_t>(kLanes, n - i));
    F8 sw = F8{} + 0.0f, swd = sw, sum = sw;
    for (int c = 0; c < nCh; ++c) {
      F8 q, d;
      loadN(q, conf[c] + i, m);
      loadN(d, disp[c] + i, m);
      const I8 ok = (q > 0.0f) & (d >= -std::numeric_limits<float>::max()) & (d <= std::numeric_limits<float>::max());
      sw += ok ? q : F8{} + 0.0f;
      swd += ok ? q * d : F8{} + 0.0f;
      sum += d;
    }
    const F8 f = sw > 0.0f ? swd / sw : sum / channels;
    storeN(fused + i, f, m);
  }
}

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
ICI_SIMD_CLONES void fuseEstimate(const FusionInputs &in, size_t n, float *__restrict od, float *__restrict oc,
                                  float *__restrict os) {
  constexpr float kModelFloorPx = 0.02f; // interpolation and model error no window averages away
  constexpr size_t kChunk = 256;
  float sw[kChunk], swd[kChunk], swd2[kChunk], sc[kChunk], sws[kChunk];
  const float var2 = in.var2;
  for (size_t i0 = 0; i0 < n; i0 += kChunk) {
    const size_t m = std::min(kChunk, n - i0);
    for (float *a : {sw, swd, swd2, sc, sws}) std::fill_n(a, m, 0.0f);
    for (int c = 0; c < in.nCh; ++c) {
      const float *__restrict dv = in.disp[c] + i0;
      const float *__restrict qv = in.conf[c] + i0;
      const float *__restrict hv = in.hess[c] + i0;
      const float *__restrict rv = in.resid[c] + i0;
      const float area = in.area[c];
      for (size_t j = 0; j < m; ++j) {
        const float sigma = std::sqrt(var2 / std::max(area * hv[j], 1e-12f) + kModelFloorPx * kModelFloorPx);
        const float rho = rv[j] / var2; // ≈ 1 for a correct match
        const float q = pick(finiteMask(dv[j]), qv[j] * expNonPositive(-std::max(0.0f, rho - 1.5f)), 0.0f);
        sc[j] += q;
        const int32_t use = maskOf(q > 0);
        sw[j] += pick(use, q, 0.0f);
        swd[j] += pick(use, q * dv[j], 0.0f);
        swd2[j] += pick(use, q * dv[j] * dv[j], 0.0f);
        sws[j] += pick(use, q * sigma, 0.0f);
      }
    }
    const auto channels = static_cast<float>(in.nCh);
    const float agree2 = in.agreePx * in.agreePx;
    for (size_t j = 0; j < m; ++j) {
      const float mean = swd[j] / sw[j];
      const float var = std::max(0.0f, swd2[j] / sw[j] - mean * mean);
      const float conf = sc[j] / channels * expNonPositive(-0.5f * var / agree2);
      const int32_t some = maskOf(sw[j] > 0);
      od[i0 + j] = pick(some, mean, NAN);
      oc[i0 + j] = pick(some, std::min(std::max(conf, 0.0f), 1.0f), 0.0f);
      os[i0 + j] = pick(some, sws[j] / sw[j], INFINITY);
    }
  }
}

} // namespace

void gradientV(const cv::Mat &image, cv::Mat &grad) {
  CV_Assert(image.type() == CV_32F);
  grad.create(image.size(), CV_32F);
  const int rows = image.rows;
  const int cols = image.cols;
  for (int v = 0; v < rows; ++v) {
    const float *up = image.ptr<float>(std::max(v - 1, 0));
    const float *dn = image.ptr<float>(std::min(v + 1, rows - 1));
    const float scale = (v == 0 || v == rows - 1) ? 1.0f : 0.5f;
    float *g = grad.ptr<float>(v);
    for (int u = 0; u < cols; ++u) g[u] = (dn[u] - up[u]) * scale;
  }
}

PairMatcher::PairMatcher(const MatchParams &params) : params_(params) {}

// The integer search's decision for one row of channel c, from the final keys cp[o] of its nOff offsets
// (decideColumn).
template <class Key>
void PairMatcher::searchRow(int c, int v, const Key *const *cp, int nOff, int cols, int lo, bool havePred,
                            bool scalar) {
  const Decision k{.lo = lo,
                   .minDistinct = static_cast<float>(params_.minDistinctiveness),
                   .distinctRange = static_cast<float>(params_.distinctivenessRange)};
  float *dp = disp_[static_cast<size_t>(c)].ptr<float>(v);
  float *qp = conf_[static_cast<size_t>(c)].ptr<float>(v);
  const int32_t *pq = havePred ? predQ_.ptr<int32_t>(v) : zeroRow_.data();
  int from = 0;
  if constexpr (sizeof(Key) == 2) from = scalar ? 0 : decideRow16(cp, nOff, cols, pq, k, dp, qp);
  decideRowScalar(cp, nOff, from, cols, pq, k, dp, qp);
}

// The fixed-point inputs: refQ = ref · qScale, tgtQ(j) = the target at row j + the shift's fraction t
// (linear interpolation along v), so that the partner of row v at integer offset r is the whole row
// v + floor(shift) + r of tgtQ. With a prediction p, offsets are relative to round(p), per pixel.
// qScale is as fine as the 16-bit window sums allow for the largest window (809 for 9×9: about 3
// steps per 8-bit grey level), or 4096 with 32-bit sums for windows larger than 11×11.
void PairMatcher::quantize(const cv::Mat &ref, const cv::Mat &tgt, float shift, const cv::Mat &prediction) {
  const int rows = ref.rows;
  const int cols = ref.cols;
  int maxArea = 1;
  for (const int side : params_.windows) maxArea = std::max(maxArea, side * side);
  qWide_ = 65535 / maxArea < kMinScale16;
  qScale_ = qWide_ ? kMaxScale : std::min(kMaxScale, 65535 / maxArea);
  const auto scale = static_cast<float>(qScale_);
  const float whole = std::floor(shift);
  qShift_ = static_cast<int>(whole);
  const float t = shift - whole;
  qLast_ = t > 0.0f ? rows - 2 : rows - 1; // the last row has no row below it to interpolate with
  refQ_.create(rows, cols, CV_16U);
  tgtQ_.create(rows, cols, CV_16U);
  refOk_.create(rows, cols, CV_8U);
  tgtOk_.create(rows, cols, CV_8U);
  refRowOk_.assign(static_cast<size_t>(rows), 1);
  tgtRowOk_.assign(static_cast<size_t>(rows), 1);
  zeroRow_.assign(static_cast<size_t>(cols), 0);
  const bool havePred = !prediction.empty();
  if (havePred) {
    CV_Assert(prediction.type() == CV_32F && prediction.size() == ref.size());
    predQ_.create(rows, cols, CV_32S);
  }
  auto quantizeRows = [&](int vBegin, int vEnd) {
    for (int v = vBegin; v < vEnd; ++v) {
      const float *a = ref.ptr<float>(v);
      const float *b0 = tgt.ptr<float>(v);
      const float *b1 = tgt.ptr<float>(std::min(v + 1, rows - 1));
      uint16_t *aq = refQ_.ptr<uint16_t>(v);
      uint16_t *bq = tgtQ_.ptr<uint16_t>(v);
      // Without a prediction the masks are read only in rows that lack partners (diffRow): they are
      // written below where some row does.
      uint8_t *ak = havePred ? refOk_.ptr<uint8_t>(v) : nullptr;
      uint8_t *bk = havePred ? tgtOk_.ptr<uint8_t>(v) : nullptr;
      const int all = quantizeRow(a, b0, b1, t, scale, aq, bq, ak, bk, cols);
      refRowOk_[static_cast<size_t>(v)] = static_cast<uint8_t>(all & 1);
      tgtRowOk_[static_cast<size_t>(v)] = static_cast<uint8_t>(all >> 1);
      if (!havePred) continue;
      const float *p = prediction.ptr<float>(v);
      int32_t *q = predQ_.ptr<int32_t>(v);
      for (int u = 0; u < cols; ++u)
        q[u] = std::abs(p[u]) < 1e6f ? static_cast<int32_t>(std::lround(p[u])) : kNoPartner;
    }
  };
  if (searchBands_ == 1)
    quantizeRows(0, rows);
  else
    cv::parallel_for_(
        cv::Range(0, rows), [&](const cv::Range &range) { quantizeRows(range.start, range.end); }, searchBands_);
  if (havePred) return;
  // Some pixel lacks a value: diffRow then reads the masks of that row and of the rows it pairs with, so
  // all are written (1 throughout in the rows that are whole).
  const auto allOk = [](const std::vector<uint8_t> &ok) { return std::find(ok.begin(), ok.end(), 0) == ok.end(); };
  if (allOk(refRowOk_) && allOk(tgtRowOk_)) return;
  for (int v = 0; v < rows; ++v) {
    const size_t i = static_cast<size_t>(v);
    if (refRowOk_[i] && tgtRowOk_[i]) {
      std::fill_n(refOk_.ptr<uint8_t>(v), cols, uint8_t{1});
      std::fill_n(tgtOk_.ptr<uint8_t>(v), cols, uint8_t{1});
      continue;
    }
    quantizeRow(ref.ptr<float>(v), tgt.ptr<float>(v), tgt.ptr<float>(std::min(v + 1, rows - 1)), t, scale,
                refQ_.ptr<uint16_t>(v), tgtQ_.ptr<uint16_t>(v), refOk_.ptr<uint8_t>(v), tgtOk_.ptr<uint8_t>(v), cols);
  }
}

uint8_t PairMatcher::diffRow(int v, int r, bool havePred, uint16_t *d, uint8_t *ok) const {
  const int cols = refQ_.cols;
  const int base = v + qShift_ + r;
  const uint16_t *a = refQ_.ptr<uint16_t>(v);
  if (!havePred) {
    if (base < 0 || base > qLast_) { // the whole partner row lies outside the target
      std::fill_n(d, cols, uint16_t{0});
      std::fill_n(ok, cols, uint8_t{0});
      return kAllMissing;
    }
    if (refRowOk_[static_cast<size_t>(v)] && tgtRowOk_[static_cast<size_t>(base)]) {
      diffRowFull(a, tgtQ_.ptr<uint16_t>(base), d, cols, qScale_);
      return kNoneMissing;
    }
  }
  const int32_t *pq = havePred ? predQ_.ptr<int32_t>(v) : zeroRow_.data();
  return diffRowGather(a, refOk_.ptr<uint8_t>(v), tgtQ_.ptr<uint16_t>(), tgtOk_.ptr<uint8_t>(), tgtQ_.step1(), pq,
                       base, qLast_, d, ok, cols, qScale_);
}

// The reference integer search: every offset's key image of every channel, each window summed afresh
// over its reflected pixels and each shiftable-window minimum taken over its whole window (no running
// sums, no separable passes), kept whole (nCh · nOff images), and every column decided by the scalar code.
template <class Sum> void PairMatcher::searchDirect(int lo, int nOff, bool havePred) {
  const int rows = refQ_.rows;
  const int cols = refQ_.cols;
  const int nCh = static_cast<int>(params_.windows.size());
  const int type = sizeof(Sum) == 2 ? CV_16U : CV_32S; // (32-bit keys stored as their bits)
  costs_.resize(static_cast<size_t>(nCh));
  for (auto &c : costs_) { // grow only: the cascade root searches more offsets than the rest
    if (c.size() < static_cast<size_t>(nOff)) c.resize(static_cast<size_t>(nOff));
  }
  diffImg_.create(rows, cols, CV_16U);
  okImg_.create(rows, cols, CV_8U);
  cv::Mat keys(rows, cols, type);
  std::vector<uint8_t> bad(static_cast<size_t>(rows));
  for (int o = 0; o < nOff; ++o) {
    for (int v = 0; v < rows; ++v) {
      const uint8_t b = diffRow(v, lo + o, havePred, diffImg_.ptr<uint16_t>(v), okImg_.ptr<uint8_t>(v));
      if (b == kNoneMissing) std::fill_n(okImg_.ptr<uint8_t>(v), cols, uint8_t{1});
      bad[static_cast<size_t>(v)] = b;
    }
    for (int c = 0; c < nCh; ++c) {
      const int side = params_.windows[static_cast<size_t>(c)];
      const int r = side / 2;
      const int area = side * side;
      const auto invalid = static_cast<Sum>(area * qScale_);
      for (int v = 0; v < rows; ++v) {
        bool anyBad = false;
        for (int i = -r; i <= r; ++i) anyBad |= bad[static_cast<size_t>(reflectIndex(v + i, rows))] != 0;
        Sum *kp = keys.ptr<Sum>(v);
        for (int u = 0; u < cols; ++u) {
          uint64_t sum = 0;
          int n = 0;
          for (int i = -r; i <= r; ++i) {
            const int vv = reflectIndex(v + i, rows);
            for (int j = -r; j <= r; ++j) {
              const int uu = reflectIndex(u + j, cols);
              sum += diffImg_.ptr<uint16_t>(vv)[uu];
              n += okImg_.ptr<uint8_t>(vv)[uu];
            }
          }
          CV_Assert(sum <= std::numeric_limits<Sum>::max());
          const auto s = static_cast<Sum>(sum);
          kp[u] = anyBad ? partialKey<Sum>(s, n, okImg_.ptr<uint8_t>(v)[u] != 0, area, invalid) : s;
        }
      }
      // Shiftable windows: each pixel takes the best of the windows that contain it, not only the one
      // centred on it, so a window straddling a height discontinuity does not drag the pixels on the
      // far side to the near side's disparity ("foreground fattening"). A minimum over the k × k window
      // centres around the pixel (anchored at k/2, cut at the image's border) is exactly that.
      cv::Mat &cost = costs_[static_cast<size_t>(c)][static_cast<size_t>(o)];
      cost.create(rows, cols, type);
      const int k = params_.shiftableWindows && side >= 5 ? side / 2 + 1 : 1;
      const int a = k / 2;
      for (int v = 0; v < rows; ++v)
        for (int u = 0; u < cols; ++u) {
          Sum m = std::numeric_limits<Sum>::max();
          for (int vv = std::max(0, v - a); vv <= std::min(rows - 1, v - a + k - 1); ++vv)
            for (int uu = std::max(0, u - a); uu <= std::min(cols - 1, u - a + k - 1); ++uu)
              m = std::min(m, keys.ptr<Sum>(vv)[uu]);
          cost.ptr<Sum>(v)[u] = m;
        }
    }
  }
  std::vector<const Sum *> rowsOf(static_cast<size_t>(nOff));
  for (int c = 0; c < nCh; ++c) {
    for (int v = 0; v < rows; ++v) {
      for (int o = 0; o < nOff; ++o)
        rowsOf[static_cast<size_t>(o)] = costs_[static_cast<size_t>(c)][static_cast<size_t>(o)].ptr<Sum>(v);
      searchRow(c, v, rowsOf.data(), nOff, cols, lo, havePred, true); // every column one by one
    }
  }
}

// The streamed search, in row bands searched side by side (setSearchBands; one band: in this thread).
// Each band starts its window sums afresh at its first rows, and sums are exact, so the bands' rows are
// those of one band bit for bit.
template <class Sum> void PairMatcher::searchStreamed(int lo, int nOff, bool havePred) {
  const int rows = refQ_.rows;
  const int cols = refQ_.cols;
  int rMax = 0;
  for (const int side : params_.windows) rMax = std::max(rMax, side / 2);
  colReflect_.resize(static_cast<size_t>(cols + 2 * rMax + 2));
  for (int i = -rMax - 1; i <= cols + rMax; ++i)
    colReflect_[static_cast<size_t>(i + rMax + 1)] = reflectIndex(i, cols);
  // Bands of at least kMinBandRows rows: a band re-sums about a window's height of rows above it.
  constexpr int kMinBandRows = 32;
  const int n = std::clamp(rows / kMinBandRows, 1, searchBands_);
  if (bands_.size() < static_cast<size_t>(n)) bands_.resize(static_cast<size_t>(n));
  auto bandRows = [&](int b) { return rows * b / n; };
  if (n == 1) {
    searchBand<Sum>(bands_[0], lo, nOff, havePred, 0, rows);
    return;
  }
  cv::parallel_for_(
      cv::Range(0, n),
      [&](const cv::Range &range) {
        for (int b = range.start; b < range.end; ++b)
          searchBand<Sum>(bands_[static_cast<size_t>(b)], lo, nOff, havePred, bandRows(b), bandRows(b + 1));
      },
      n);
}

// The streamed integer search: the same values as searchDirect (test Matcher.TheStreamedSearchEqualsTheCostVolume)
// with row rings in place of the cost images. Per offset, a ring of difference and validity rows, shared
// by every window channel; per channel and offset (a CostStream), one row of vertical window sums carried
// from row to row, and a ring of key rows after the horizontal pass of the shiftable-window minimum.
// Blocks of kBlock output rows go through every stream in turn, so each stream's rings stay in cache.
// The valid part of a window is counted only for rows whose window holds a pixel without a partner
// (elsewhere the count is the area, and the key the window's sum). Output rows [vBegin, vEnd) only: the
// streams start at the first rows those need.
template <class Sum>
void PairMatcher::searchBand(SearchBand &B, int lo, int nOff, bool havePred, int vBegin, int vEnd) {
  constexpr int kBlock = 8;
  const int rows = refQ_.rows;
  const int cols = refQ_.cols;
  const int nCh = static_cast<int>(params_.windows.size());
  const int type = sizeof(Sum) == 2 ? CV_16U : CV_32S; // (32-bit keys stored as their bits)
  int rMax = 0, kMax = 1;
  for (const int side : params_.windows) {
    rMax = std::max(rMax, side / 2);
    kMax = std::max(kMax, side / 2 + 1);
  }
  // Ring sizes: a stream looks ahead by at most its window's half plus the minimum's span and looks back
  // as far; the ring covers both with room to spare. Every read checks that its row is still in its ring.
  // Buffers only grow: the cascade root searches more offsets than the rest, and the per-frame path must
  // not allocate once warm (test SteadyState.PerFramePathAllocatesNothing).
  // Powers of two, so that a row's place in its ring is a mask, not a division (several per row).
  const int ringA = static_cast<int>(std::bit_ceil(static_cast<unsigned>(2 * (rMax + kMax) + 2 * kBlock + 16)));
  if (B.diffRing.rows < nOff * ringA || B.diffRing.cols != cols) {
    B.diffRing.create(nOff * ringA, cols, CV_16U);
    B.okRing.create(nOff * ringA, cols, CV_8U);
  }
  B.rowMissing.assign(static_cast<size_t>(nOff) * static_cast<size_t>(rows), 0);
  // The band's first rows: the first key row its first final row needs (per stream: vBegin − k/2), and
  // the first difference row that one needs; rows above are not made.
  const int dFirst = std::max(0, vBegin - kMax / 2 - rMax);
  B.diffNext.assign(static_cast<size_t>(nOff), dFirst);
  const int *colAt = colReflect_.data() + rMax + 1; // (made by searchStreamed)
  if (B.streams.size() < static_cast<size_t>(nCh * nOff)) B.streams.resize(static_cast<size_t>(nCh * nOff));
  for (int c = 0; c < nCh; ++c) {
    const int side = params_.windows[static_cast<size_t>(c)];
    const int k = params_.shiftableWindows && side >= 5 ? side / 2 + 1 : 1;
    for (int o = 0; o < nOff; ++o) {
      CostStream &st = B.streams[static_cast<size_t>(c * nOff + o)];
      st.r = side / 2;
      st.k = k;
      // The same ring size for every stream, so a stream's ring fits whichever channel it serves next.
      st.ringK = static_cast<int>(std::bit_ceil(static_cast<unsigned>(kMax + kBlock + 2)));
      if constexpr (sizeof(Sum) == 2)
        st.col16.resize(paddedSize<uint16_t>(cols));
      else
        st.col32.resize(paddedSize<uint32_t>(cols));
      st.cost.create(st.ringK, cols, type);
      st.cFirst = st.cNext = std::max(0, vBegin - k / 2);
    }
  }
  // One key row before the minimum, padded with the largest key (WindowFilter::rowMinPadded); keys go
  // there, never onto the border, whenever the span k > 1.
  B.rowKey.create(1, cols + 2 * kPad, type);
  B.rowKey.setTo(cv::Scalar::all(sizeof(Sum) == 2 ? 65535.0 : -1.0)); // (CV_32S: −1 is 2^32 − 1 unsigned)
  B.part16.resize(paddedSize<uint16_t>(cols));
  B.part32.resize(paddedSize<uint32_t>(cols));
  B.count.resize(static_cast<size_t>(cols));
  if (B.finalRows.rows < nCh * nOff * kBlock || B.finalRows.cols != cols || B.finalRows.type() != type)
    B.finalRows.create(nCh * nOff * kBlock, cols, type);
  std::vector<const Sum *> &finalAt = rowPointers<Sum>(B.finalAt16, B.finalAt32);
  std::vector<const Sum *> &costRows = rowPointers<Sum>(B.costRows16, B.costRows32);
  finalAt.resize(static_cast<size_t>(nCh * nOff * kBlock));

  auto ringRow = [](int next, int ring, int t) {
    CV_Assert(t < next && t >= next - ring); // the row was made and is still in its ring
    return t & (ring - 1); // (rings are powers of two; t ≥ 0)
  };
  auto at = [&](int o, int t) { return o * ringA + ringRow(B.diffNext[static_cast<size_t>(o)], ringA, t); };
  auto diffOf = [&](int o, int t) { return B.diffRing.ptr<uint16_t>(at(o, t)); };
  auto okOf = [&](int o, int t) { return B.okRing.ptr<uint8_t>(at(o, t)); };
  auto missing = [&](int o, int t) { // (kept for every row: no ring arithmetic on this frequent test)
    CV_DbgAssert(t < B.diffNext[static_cast<size_t>(o)]);
    return B.rowMissing[static_cast<size_t>(o) * static_cast<size_t>(rows) + static_cast<size_t>(t)];
  };
  auto bad = [&](int o, int t) { return missing(o, t) != kNoneMissing; };
  // Difference and validity rows of offset o up to row t.
  auto ensureDiff = [&](int o, int t) {
    for (int &next = B.diffNext[static_cast<size_t>(o)]; next <= t; ++next) {
      const int row = o * ringA + (next & (ringA - 1));
      B.rowMissing[static_cast<size_t>(o) * static_cast<size_t>(rows) + static_cast<size_t>(next)] =
          diffRow(next, lo + o, havePred, B.diffRing.ptr<uint16_t>(row), B.okRing.ptr<uint8_t>(row));
    }
  };
  // Key rows of stream (c, o) up to row t: the vertical window sums, the horizontal ones (with the
  // valid part's count where a row of the window lacks partners), then the horizontal pass of the
  // shiftable-window minimum.
  auto ensureCost = [&](CostStream &st, int o, int t) {
    const int r = st.r;
    const int side = 2 * r + 1;
    const int area = side * side;
    const auto invalid = static_cast<Sum>(area * qScale_);
    Sum *col = nullptr;
    if constexpr (sizeof(Sum) == 2)
      col = paddedRow(st.col16);
    else
      col = paddedRow(st.col32);
    Sum *kr = B.rowKey.ptr<Sum>() + kPad; // (padded: the minimum's horizontal pass reads its border)
    Sum *part = nullptr;
    if constexpr (sizeof(Sum) == 2)
      part = paddedRow(B.part16);
    else
      part = paddedRow(B.part32);
    while (st.cNext <= t) {
      const int v = st.cNext;
      ensureDiff(o, std::min(v + r, rows - 1));
      const uint16_t *add = nullptr, *sub = nullptr;
      if (v == st.cFirst) { // the band's first key row: its window's rows summed afresh
        std::fill_n(col, cols, Sum{0});
        for (int i = -r; i <= r; ++i) columnAddOf(col, diffOf(o, reflectIndex(v + i, rows)), cols);
      } else {
        add = diffOf(o, reflectIndex(v + r, rows));
        sub = diffOf(o, reflectIndex(v - r - 1, rows));
      }
      bool anyBad = false;
      for (int i = -r; i <= r && !anyBad; ++i) anyBad = bad(o, reflectIndex(v + i, rows));
      Sum *dst = st.cost.ptr<Sum>(v & (st.ringK - 1));
      Sum *keys = st.k > 1 ? kr : dst; // before the minimum's horizontal pass
      streamRowOf(col, add, sub, colAt, cols, r, st.k, anyBad, keys, dst, part);
      if (anyBad) { // scale the sums of windows with pixels lacking a partner (partialKey)
        int *cnt = B.count.data();
        std::fill_n(cnt, cols, 0);
        for (int i = -r; i <= r; ++i) {
          const int row = reflectIndex(v + i, rows);
          const uint8_t m = missing(o, row);
          if (m == kAllMissing) continue;
          if (m == kNoneMissing) { // (n: a local, which GCC vectorises over; through the capture it would not)
            for (int u = 0, n = cols; u < n; ++u) cnt[u] += side;
            continue;
          }
          const uint8_t *ok = okOf(o, row);
          int sum = 0;
          for (int j = -r; j <= r; ++j) sum += ok[colAt[j]];
          cnt[0] += sum;
          for (int u = 1; u < cols; ++u) {
            sum += ok[colAt[u + r]] - ok[colAt[u - r - 1]];
            cnt[u] += sum;
          }
        }
        // (The centre row's ok row is written only where some of its pixels lack a partner.)
        partialKeysOf(keys, cnt, bad(o, v) ? okOf(o, v) : nullptr, cols, area, invalid);
        if (st.k > 1) WindowFilter::rowMinPadded(kr, dst, cols, st.k);
      }
      ++st.cNext;
    }
  };
  // Final key row v of stream (c, o): the vertical pass of the minimum, or the key row.
  auto finalRow = [&](CostStream &st, int o, int v, Sum *out) -> const Sum * {
    const int a = st.k / 2;
    const int first = std::max(0, v - a), last = std::min(rows - 1, v - a + st.k - 1);
    ensureCost(st, o, last);
    auto costRow = [&](int t) { return st.cost.ptr<Sum>(ringRow(st.cNext, st.ringK, t)); };
    if (st.k == 1 || first == last) return costRow(first);
    const Sum *in[kMaxSpan];
    CV_Assert(last - first < kMaxSpan);
    for (int i = first; i <= last; ++i) in[i - first] = costRow(i);
    WindowFilter::columnMin(out, in, last - first + 1, cols);
    return out;
  };

  for (int v0 = vBegin; v0 < vEnd; v0 += kBlock) {
    const int nb = std::min(kBlock, vEnd - v0);
    for (int c = 0; c < nCh; ++c)
      for (int o = 0; o < nOff; ++o) {
        CostStream &st = B.streams[static_cast<size_t>(c * nOff + o)];
        for (int b = 0; b < nb; ++b) {
          const size_t slot = static_cast<size_t>((c * nOff + o) * kBlock + b);
          finalAt[slot] = finalRow(st, o, v0 + b, B.finalRows.ptr<Sum>(static_cast<int>(slot)));
        }
      }
    costRows.resize(static_cast<size_t>(nOff));
    for (int c = 0; c < nCh; ++c)
      for (int b = 0; b < nb; ++b) {
        for (int o = 0; o < nOff; ++o)
          costRows[static_cast<size_t>(o)] = finalAt[static_cast<size_t>((c * nOff + o) * kBlock + b)];
        searchRow(c, v0 + b, costRows.data(), nOff, cols, lo, havePred, false);
      }
  }
}

void PairMatcher::search(const cv::Mat &ref, const cv::Mat &tgt, double shiftPx, const cv::Mat &prediction, int lo,
                         int hi) {
  CV_Assert(ref.type() == CV_32F && tgt.type() == CV_32F && ref.size() == tgt.size());
  CV_Assert(hi >= lo);
  const int nOff = hi - lo + 1;
  const int nCh = static_cast<int>(params_.windows.size());
  disp_.resize(static_cast<size_t>(nCh));
  conf_.resize(static_cast<size_t>(nCh));
  for (int c = 0; c < nCh; ++c) {
    disp_[static_cast<size_t>(c)].create(ref.size(), CV_32F);
    conf_[static_cast<size_t>(c)].create(ref.size(), CV_32F);
  }
  quantize(ref, tgt, static_cast<float>(shiftPx), prediction);
  const bool havePred = !prediction.empty();
  int rMax = 0;
  for (const int side : params_.windows) rMax = std::max(rMax, side / 2);
  const bool direct = costVolume_ || ref.rows <= 2 * rMax + 2;
  if (qWide_) {
    if (direct)
      searchDirect<uint32_t>(lo, nOff, havePred);
    else
      searchStreamed<uint32_t>(lo, nOff, havePred);
  } else {
    if (direct)
      searchDirect<uint16_t>(lo, nOff, havePred);
    else
      searchStreamed<uint16_t>(lo, nOff, havePred);
  }
}

// The window sums Σ(g·e + g²·f), Σg² and Σe² of channel c, streamed row by row (one WindowFilter each), so
// each row's solution Σ(g·e + g²·f) / Σg² (solveRow) and the choice's first pass are formed while its
// sums are in cache. Only the last iteration keeps Σg² and Σe² as planes: step 3 reads them.
void PairMatcher::startChannel(int c, bool last, int cols) {
  Channel &ch = chan_[static_cast<size_t>(c)];
  ch.last = last;
  ch.cols = cols;
  ch.next = 0;
  ch.prod.startBoxMean(prod_, ch.side);
  ch.hess.startBoxMean(g2_, ch.side);
  if (last || ch.reach > 0) ch.res.startBoxMean(e2_, ch.side);
  if (last) {
    hess_[c].create(prod_.size(), CV_32F);
    resid_[c].create(prod_.size(), CV_32F);
  }
  ch.rowHess.resize(static_cast<size_t>(cols));
  ch.rowSol.resize(static_cast<size_t>(cols));
  if (ch.reach == 0) return;
  // The residual and solution rows in rings of 2·reach + 1 padded rows (+∞ and 0 beyond the row's ends),
  // and pass 1 of the choice (neighbourRowMin) for rows v + reach as row v is updated, in rings of as
  // many rows.
  const int span = 2 * ch.reach + 1;
  CV_Assert(span <= kMaxSpan);
  const size_t rowLen = paddedSize<float>(cols);
  for (auto *ring : {&ch.resRing, &ch.solRing, &ch.minRing, &ch.minSolRing})
    ring->resize(rowLen * static_cast<size_t>(span));
  for (int i = 0; i < span; ++i) {
    float *res = ch.padded(ch.resRing, i), *sol = ch.padded(ch.solRing, i);
    std::fill(res - ch.reach, res, std::numeric_limits<float>::infinity());
    std::fill(res + cols, res + cols + ch.reach, std::numeric_limits<float>::infinity());
    std::fill(sol - ch.reach, sol, 0.0f);
    std::fill(sol + cols, sol + cols + ch.reach, 0.0f);
  }
}

float *PairMatcher::Channel::slot(std::vector<float> &ring, int v) const {
  return ring.data() + static_cast<size_t>(v % (2 * reach + 1)) * paddedSize<float>(cols);
}
float *PairMatcher::Channel::padded(std::vector<float> &ring, int v) const {
  const auto at = reinterpret_cast<uintptr_t>(slot(ring, v));
  return reinterpret_cast<float *>((at + 63) & ~uintptr_t{63}) + kPad;
}

// Channel c's sums of row w; its solution into q, its residual into res (when not null).
void PairMatcher::channelSums(int c, int w, float *q, float *res) {
  Channel &ch = chan_[static_cast<size_t>(c)];
  float *h = ch.last ? hess_[c].ptr<float>(w) : ch.rowHess.data();
  ch.prod.nextBoxMean(q);
  ch.hess.nextBoxMean(h);
  if (res != nullptr) ch.res.nextBoxMean(res);
  solveRow(q, h, ch.cols);
}

// Channel c's refined disparity of row v (rows in order); reads prod_, g2_, e2_ down to row v + the
// window's radius + the choice's reach.
void PairMatcher::channelRow(int c, int v) {
  Channel &ch = chan_[static_cast<size_t>(c)];
  const int rows = prod_.rows, cols = ch.cols, reach = ch.reach;
  const bool last = ch.last;
  const float *f = fused_.ptr<float>(v);
  const float *e = err_.ptr<float>(v);
  float *dp = disp_[c].ptr<float>(v);
  if (reach == 0) { // every pixel keeps its own window (and the residual is needed only at the last)
    channelSums(c, v, ch.rowSol.data(), last ? resid_[c].ptr<float>(v) : nullptr);
    const float *q = ch.rowSol.data();
    for (int u = 0; u < cols; ++u) dp[u] = refined(q[u], f[u], e[u]);
    return;
  }
  for (; ch.next <= std::min(rows - 1, v + reach); ++ch.next) {
    const int w = ch.next;
    float *res = ch.padded(ch.resRing, w), *sol = ch.padded(ch.solRing, w);
    if (last) {
      channelSums(c, w, sol, resid_[c].ptr<float>(w));
      std::copy_n(resid_[c].ptr<float>(w), cols, res);
    } else {
      channelSums(c, w, sol, res);
    }
    neighbourRowMin(res, sol, reach, cols, ch.slot(ch.minRing, w), ch.slot(ch.minSolRing, w));
  }
  const float *hr[kMaxSpan], *hs[kMaxSpan];
  int nRows = 0;
  for (int vv = std::max(0, v - reach); vv <= std::min(rows - 1, v + reach); ++vv, ++nRows) {
    hr[nRows] = ch.slot(ch.minRing, vv);
    hs[nRows] = ch.slot(ch.minSolRing, vv);
  }
  neighbourUpdate(ch.padded(ch.resRing, v), ch.padded(ch.solRing, v), hr, hs, nRows, cols, f, e, dp);
}

ICI_SIMD_CLONES void PairMatcher::match(const cv::Mat &ref, const cv::Mat &refGradV, const cv::Mat &tgt, double shiftPx,
                        const cv::Mat &prediction, int lo, int hi, PairEstimate &out) {
  CV_Assert(ref.type() == CV_32F && tgt.type() == CV_32F && ref.size() == tgt.size());
  CV_Assert(hi >= lo);
  const int rows = ref.rows;
  const int cols = ref.cols;
  const int nCh = static_cast<int>(params_.windows.size());
  const float shift = static_cast<float>(shiftPx);

  // 1. Integer search (search): per channel and offset, the window mean of the absolute difference, then
  // per pixel the best offset and a parabola through its neighbours. Streamed row by row (no cost volume
  // in memory) unless the image is too small for that or the reference is asked for (useCostVolume).
  search(ref, tgt, shiftPx, prediction, lo, hi);

  // 2. Lucas–Kanade refinement along v on the Lanczos-interpolated target: removes the pixel-locking
  // bias of the parabola fit and brings the estimate to about a hundredth of a pixel. The gradient is
  // the reference's, at whole pixels (inverse-compositional form): a gradient taken from the warped
  // target would correlate with the target's interpolated noise and bias d by a few hundredths of a
  // pixel on weak texture, depending on the fractional shift. The channels share
  // one warp per iteration (at their fused disparity) and differ only in the window of their normal
  // equations, so m channels cost one warp, not m.
  fused_.create(ref.size(), CV_32F);
  // The per-channel planes by element index (all continuous, of ref's size), so that the per-pixel loops
  // over channels below read plain arrays.
  const size_t pixels = static_cast<size_t>(rows) * static_cast<size_t>(cols);
  dispAt_.resize(static_cast<size_t>(nCh));
  confAt_.resize(static_cast<size_t>(nCh));
  for (int c = 0; c < nCh; ++c) {
    CV_Assert(disp_[c].isContinuous() && conf_[c].isContinuous());
    dispAt_[static_cast<size_t>(c)] = disp_[c].ptr<float>();
    confAt_[static_cast<size_t>(c)] = conf_[c].ptr<float>();
  }
  float *const *dispAt = dispAt_.data();
  const float *const *confAt = confAt_.data();
  hess_.resize(nCh);
  resid_.resize(nCh);
  rowDisp_.resize(static_cast<size_t>(nCh));
  rowConf_.resize(static_cast<size_t>(nCh));
  fuseChannelsOf(dispAt, confAt, nCh, pixels, fused_.ptr<float>());
  err_.create(ref.size(), CV_32F);
  prod_.create(ref.size(), CV_32F);
  g2_.create(ref.size(), CV_32F);
  e2_.create(ref.size(), CV_32F);
  warped_.resize(static_cast<size_t>(cols));
  CV_Assert(tgt.step1() * static_cast<size_t>(rows) < static_cast<size_t>(std::numeric_limits<int32_t>::max()));
  // One iteration is one pass down the rows: the target row warped and linearised as far ahead as the
  // largest window (and its choice) will read, every channel's window sums, solutions and choice for row
  // v, then the next iteration's estimate for row v. The planes err_, prod_, g2_, e2_ are written just
  // before the channels read them back (from cache). fused_ row v is overwritten only after every channel
  // has read it and the warp of every row ≥ v has been made.
  chan_.resize(static_cast<size_t>(nCh));
  int lookahead = 0; // source rows beyond v that row v needs: the window's radius and the choice's reach
  for (int c = 0; c < nCh; ++c) {
    Channel &ch = chan_[static_cast<size_t>(c)];
    ch.side = params_.windows[c];
    // Shiftable windows in the refinement too: each pixel takes the solution of the window, among
    // those containing it, whose residual is lowest (the one that does not straddle an edge).
    ch.reach = (params_.shiftableWindows && ch.side >= 5) ? (ch.side / 2 + 1) / 2 : 0;
    lookahead = std::max(lookahead, ch.side / 2 + ch.reach);
  }
  for (int it = 0; it < std::max(1, params_.refineIterations); ++it) {
    const bool last = it + 1 >= params_.refineIterations;
    int made = 0; // the next row to warp and linearise
    auto makeRows = [&](int upTo) {
      for (; made <= std::min(rows - 1, upTo); ++made) {
        const int v = made;
        // The target warped to the current estimate, tgt(v + shift + f, u), one row at a time into a
        // buffer that stays in cache.
        warpRow(tgt.ptr<float>(), tgt.step1(), rows, cols, static_cast<float>(v) + shift, fused_.ptr<float>(v),
                warped_.data());
        linearizeRow(ref.ptr<float>(v), warped_.data(), refGradV.ptr<float>(v), fused_.ptr<float>(v), cols,
                     err_.ptr<float>(v), prod_.ptr<float>(v), g2_.ptr<float>(v), e2_.ptr<float>(v));
      }
    };
    makeRows(lookahead);
    for (int c = 0; c < nCh; ++c) startChannel(c, last, cols);
    for (int v = 0; v < rows; ++v) {
      makeRows(v + lookahead);
      for (int c = 0; c < nCh; ++c) channelRow(c, v);
      if (!last) { // the next iteration's estimate (step 3 fuses the channels itself)
        const auto at = static_cast<size_t>(v) * static_cast<size_t>(cols);
        for (int c = 0; c < nCh; ++c) {
          rowDisp_[static_cast<size_t>(c)] = dispAt[c] + at;
          rowConf_[static_cast<size_t>(c)] = confAt[c] + at;
        }
        fuseChannelsOf(rowDisp_.data(), rowConf_.data(), nCh, static_cast<size_t>(cols), fused_.ptr<float>(v));
      }
    }
    if (last) noiseSigma_ = std::max(kMinNoiseSigma, robustSigma(err_, sample_) / std::sqrt(2.0));
  }

  // 3. Per-channel confidence from the noise model, then fusion over channels (DESIGN §4.3).
  const float var2 = static_cast<float>(2.0 * noiseSigma_ * noiseSigma_);
  out.disparity.create(ref.size(), CV_32F);
  out.confidence.create(ref.size(), CV_32F);
  out.sigmaPx.create(ref.size(), CV_32F);
  hessAt_.resize(static_cast<size_t>(nCh));
  residAt_.resize(static_cast<size_t>(nCh));
  areaOf_.resize(static_cast<size_t>(nCh));
  for (int c = 0; c < nCh; ++c) {
    CV_Assert(hess_[c].isContinuous() && resid_[c].isContinuous() && hess_[c].size() == ref.size() &&
              resid_[c].size() == ref.size());
    hessAt_[static_cast<size_t>(c)] = hess_[c].ptr<float>();
    residAt_[static_cast<size_t>(c)] = resid_[c].ptr<float>();
    areaOf_[static_cast<size_t>(c)] = static_cast<float>(params_.windows[c] * params_.windows[c]);
  }
  CV_Assert(out.disparity.isContinuous() && out.confidence.isContinuous() && out.sigmaPx.isContinuous());
  const FusionInputs in{.disp = dispAt,
                        .conf = confAt,
                        .hess = hessAt_.data(),
                        .resid = residAt_.data(),
                        .area = areaOf_.data(),
                        .nCh = nCh,
                        .var2 = var2,
                        .agreePx = static_cast<float>(params_.agreePx)};
  fuseEstimate(in, pixels, out.disparity.ptr<float>(), out.confidence.ptr<float>(), out.sigmaPx.ptr<float>());
}

} // namespace ici
