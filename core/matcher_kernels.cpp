#include "core/matcher_kernels.h"

#include <algorithm>
#include <bit>
#include <cmath>
#include <cstdint>
#include <cstring>
#include <limits>
#include <type_traits>

#include "core/box_filter.h"
#include "core/simd_clones.h"

// The kernels' contracts are in matcher_kernels.h; here, how each row loop is written so that GCC
// vectorises it (and why). The helpers in the anonymous namespaces are this file's own.

namespace ici::matcher_kernels {

// Eight floats (or ints) in one vector register (GCC vector extensions: AVX in the AVX2 clone, two SSE
// halves in the baseline). Every lane does the same IEEE operations as the scalar code would, so both
// clones give the same bits. Vectors pass by reference: by value they would change the baseline's ABI.
using F8 = float __attribute__((vector_size(32)));
using I8 = int32_t __attribute__((vector_size(32)));
constexpr int kLanes = 8;

// --- The integer search

namespace {

// x · scale rounded, clamped to [0, 65535]: a negative intensity (dark noise) is black to the search.
inline uint16_t toFixed(float x, float scale) {
  const float y = std::min(std::max(x * scale, 0.0f), 65535.0f);
  return static_cast<uint16_t>(std::floor(y + 0.5f));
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

// partialKey over a row (partialKeys16, partialKeys32).
template <class Sum>
inline __attribute__((always_inline)) void partialKeysAny(Sum *__restrict keys, const int *__restrict count,
                                                          const uint8_t *__restrict centre, int cols, int area,
                                                          Sum invalid) {
  if (centre == nullptr)
    for (int u = 0; u < cols; ++u) keys[u] = partialKey<Sum>(keys[u], count[u], true, area, invalid);
  else
    for (int u = 0; u < cols; ++u) keys[u] = partialKey<Sum>(keys[u], count[u], centre[u] != 0, area, invalid);
}

// streamRow16, streamRow32 (matcher_kernels.h) for either width of sums.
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

// One pixel of decideRowScalar; decideRow16 does the same operations lane by lane.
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

} // namespace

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

// In 16-bit vector registers, |a − b| as max − min: written on scalars, GCC promotes to int and turns the
// difference into blends (~5× the instructions); the last columns go through the scalar form.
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

// The partner row of a pixel follows its prediction, which is the same over most runs of 16 columns: such a
// run reads one target row and is done in vector registers (as diffRowFull, with the masks); a run whose
// predictions differ, or whose row lies outside the target, is gathered pixel by pixel. Same results.
ICI_SIMD_CLONES RowMissing diffRowGather(const uint16_t *__restrict a, const uint8_t *__restrict aok,
                                         const uint16_t *__restrict tq, const uint8_t *__restrict tok, size_t stride,
                                         const int32_t *__restrict pq, int base, int last, uint16_t *__restrict d,
                                         uint8_t *__restrict ok, int cols, int cap) {
  using U = uint16_t __attribute__((vector_size(32)));
  using M = uint8_t __attribute__((vector_size(16)));
  using P = int32_t __attribute__((vector_size(64)));
  constexpr int kN = 16;
  const auto c = static_cast<uint16_t>(cap);
  const U cv = U{} + c;
  int found = 0;
  auto gathered = [&](int u) {
    const int j = base + pq[u];
    const int in = static_cast<int>(j >= 0) & static_cast<int>(j <= last);
    const size_t at = static_cast<size_t>(in ? j : 0) * stride + static_cast<size_t>(u);
    const int valid = in & aok[u] & tok[at];
    const int x = std::min(std::abs(static_cast<int>(a[u]) - static_cast<int>(tq[at])), cap);
    d[u] = static_cast<uint16_t>(valid ? x : 0);
    ok[u] = static_cast<uint8_t>(valid);
    found += valid;
  };
  int u = 0;
  for (; u + kN <= cols; u += kN) {
    P pv;
    std::memcpy(&pv, pq + u, sizeof pv);
    const int32_t p0 = pq[u];
    const P differ = pv ^ p0;
    uint64_t dw[sizeof(P) / 8];
    std::memcpy(dw, &differ, sizeof differ);
    uint64_t any = 0;
    for (const uint64_t w : dw) any |= w;
    const int j = base + p0;
    if (any != 0 || j < 0 || j > last) {
      for (int l = 0; l < kN; ++l) gathered(u + l);
      continue;
    }
    const size_t at = static_cast<size_t>(j) * stride + static_cast<size_t>(u);
    U x, y;
    M ma, mb;
    std::memcpy(&x, a + u, sizeof x);
    std::memcpy(&y, tq + at, sizeof y);
    std::memcpy(&ma, aok + u, sizeof ma);
    std::memcpy(&mb, tok + at, sizeof mb);
    const M valid = ma & mb;
    U e = (x > y ? x : y) - (x < y ? x : y);
    e = e < cv ? e : cv;
    e = __builtin_convertvector(valid, U) != 0 ? e : U{};
    std::memcpy(d + u, &e, sizeof e);
    std::memcpy(ok + u, &valid, sizeof valid);
    uint64_t vw[2]; // each byte 0 or 1: its population count is the number of valid pixels
    std::memcpy(vw, &valid, sizeof valid);
    found += std::popcount(vw[0]) + std::popcount(vw[1]);
  }
  for (; u < cols; ++u) gathered(u);
  return found == cols ? kNoneMissing : found == 0 ? kAllMissing : kSomeMissing;
}

ICI_SIMD_CLONES void columnAdd16(uint16_t *col, const uint16_t *add, int cols) { columnAdd(col, add, cols); }
ICI_SIMD_CLONES void columnAdd32(uint32_t *col, const uint16_t *add, int cols) { columnAdd(col, add, cols); }

ICI_SIMD_CLONES void partialKeys16(uint16_t *k, const int *n, const uint8_t *c, int cols, int area, uint16_t inv) {
  partialKeysAny(k, n, c, cols, area, inv);
}
ICI_SIMD_CLONES void partialKeys32(uint32_t *k, const int *n, const uint8_t *c, int cols, int area, uint32_t inv) {
  partialKeysAny(k, n, c, cols, area, inv);
}

ICI_SIMD_CLONES void streamRow16(uint16_t *col, const uint16_t *add, const uint16_t *sub, const int *colAt, int cols,
                                 int r, int k, bool partial, uint16_t *keys, uint16_t *dst, uint16_t *part) {
  streamRowAny(col, add, sub, colAt, cols, r, k, partial, keys, dst, part);
}
ICI_SIMD_CLONES void streamRow32(uint32_t *col, const uint16_t *add, const uint16_t *sub, const int *colAt, int cols,
                                 int r, int k, bool partial, uint32_t *keys, uint32_t *dst, uint32_t *part) {
  streamRowAny(col, add, sub, colAt, cols, r, k, partial, keys, dst, part);
}

template <class Key>
void decideRowScalar(const Key *const *cp, int nOff, int from, int cols, const int32_t *pq, const Decision &k,
                     float *dp, float *qp) {
  for (int u = from; u < cols; ++u) decideColumn(cp, nOff, u, pq[u], k, dp[u], qp[u]);
}
template void decideRowScalar(const uint16_t *const *, int, int, int, const int32_t *, const Decision &, float *,
                              float *);
template void decideRowScalar(const uint32_t *const *, int, int, int, const int32_t *, const Decision &, float *,
                              float *);

// Sixteen pixels per vector, two vectors side by side (each offset's step depends on the one before;
// independent vectors hide that latency).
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
        cq[g] = at[g] == before ? x : cq[g];   // the right neighbour of the best so far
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

// --- The refinement

namespace {

// The refinement's residual energy of a pixel whose partner falls outside the target frame: as bad as
// the largest possible difference of normalised intensities, so windows touching the border lose the
// shiftable-window choice against real matches. (The integer search's equivalent is its largest key.)
constexpr float kInvalidCost = 1.0f;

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

// m[l][k] → m[k][l] (m[l] holds lane l's 8 taps; afterwards m[k] holds tap k of the 8 lanes).
inline void transpose8(F8 (&m)[kLanes]) {
  static_assert(kTaps == kLanes);
  F8 t[kLanes], s[kLanes];
  for (int i = 0; i < kLanes; i += 2) {
    t[i] = __builtin_shufflevector(m[i], m[i + 1], 0, 8, 1, 9, 4, 12, 5, 13);
    t[i + 1] = __builtin_shufflevector(m[i], m[i + 1], 2, 10, 3, 11, 6, 14, 7, 15);
  }
  for (int i = 0; i < kLanes; i += 4) {
    s[i] = __builtin_shufflevector(t[i], t[i + 2], 0, 1, 8, 9, 4, 5, 12, 13);
    s[i + 1] = __builtin_shufflevector(t[i], t[i + 2], 2, 3, 10, 11, 6, 7, 14, 15);
    s[i + 2] = __builtin_shufflevector(t[i + 1], t[i + 3], 0, 1, 8, 9, 4, 5, 12, 13);
    s[i + 3] = __builtin_shufflevector(t[i + 1], t[i + 3], 2, 3, 10, 11, 6, 7, 14, 15);
  }
  for (int k = 0; k < 4; ++k) {
    m[k] = __builtin_shufflevector(s[k], s[k + 4], 0, 1, 2, 3, 8, 9, 10, 11);
    m[k + 4] = __builtin_shufflevector(s[k], s[k + 4], 4, 5, 6, 7, 12, 13, 14, 15);
  }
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

} // namespace

// Blocks of kBlock columns whose taps all start on one row (the common case: the disparity changes slowly
// along u) read the 8 rows as contiguous vectors; other blocks, and the last columns, gather each tap.
// Only the weights are gathered in the former; both are gathers over computed indices, which the AVX2 and
// AVX-512 clones vectorise (matcher_kernels.cpp is compiled with GCC's gathers enabled). Every path sums
// the taps in the same order, so all give the same bits.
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
    for (int h = 0; h < kBlock; h += kLanes) {
      // Each lane's 8 weights are one row of the table: 8 loads and a transpose instead of 8 gathers.
      F8 tap[kTaps];
      for (int l = 0; l < kLanes; ++l) std::memcpy(&tap[l], w + wAt[h + l], sizeof(F8));
      transpose8(tap);
      F8 acc = F8{} + 0.0f;
#pragma GCC unroll 8
      for (int k = 0; k < kTaps; ++k) {
        F8 x;
        std::memcpy(&x, r0 + static_cast<std::ptrdiff_t>(k) * step + h, sizeof x);
        acc += tap[k] * x;
      }
      std::memcpy(out + u + h, &acc, sizeof acc);
    }
  }
  for (; u < cols; ++u) gathered(u);
}

// Where b is NaN: 0, 0 and kInvalidCost.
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

float kthSmallest(const std::vector<float> &v, size_t k, std::vector<uint32_t> &hist, std::vector<float> &bucket) {
  constexpr int kShift = 19; // 31 value bits; the top 12 index 4096 buckets
  hist.assign(size_t{1} << (31 - kShift), 0);
  for (const float x : v) ++hist[std::bit_cast<uint32_t>(x) >> kShift];
  uint32_t b = 0;
  size_t below = 0;
  while (below + hist[b] <= k) below += hist[b++];
  bucket.clear();
  for (const float x : v)
    if (std::bit_cast<uint32_t>(x) >> kShift == b) bucket.push_back(x);
  const auto at = bucket.begin() + static_cast<std::ptrdiff_t>(k - below);
  std::nth_element(bucket.begin(), at, bucket.end());
  return *at;
}

} // namespace ici::matcher_kernels
