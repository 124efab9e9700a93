#include "core/matcher.h"

#include <algorithm>
#include <bit>
#include <cmath>
#include <cstdint>
#include <cstring>
#include <limits>

#include <opencv2/imgproc.hpp>

#include "core/simd_clones.h"

namespace ici {
namespace {

// Cost of a pixel whose partner falls outside the target frame: as bad as the largest possible
// difference of normalised intensities, so windows touching the border lose against real matches.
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

// dst(v, u) = src(v + shift + d(v, u), u), Lanczos-4 interpolated; NaN where the sample falls outside
// the frame. `disp(v)` returns a pointer to the row of per-pixel offsets d, or nullptr for a constant
// `offset`. (The integer search interpolates linearly, once per pair: PairMatcher::quantize.)
template <class DispRow>
void warpV(const cv::Mat &src, cv::Mat &dst, float shift, float offset, DispRow disp) {
  const int rows = src.rows;
  const int cols = src.cols;
  dst.create(src.size(), CV_32F);
  const LanczosTable &lt = lanczos();
  const float maxY = static_cast<float>(rows - 1);
  const size_t stride = src.step1();
  for (int v = 0; v < rows; ++v) {
    const float *dr = disp(v);
    float *out = dst.ptr<float>(v);
    for (int u = 0; u < cols; ++u) {
      const float y = static_cast<float>(v) + shift + (dr ? dr[u] : offset);
      if (!(y >= 0.0f && y <= maxY)) {
        out[u] = NAN;
        continue;
      }
      const int y0 = static_cast<int>(y);
      const float t = y - static_cast<float>(y0);
      const float *w = lt.w[static_cast<int>(t * kFrac + 0.5f)];
      float acc = 0.0f;
      if (y0 >= 3 && y0 + 4 < rows) {
        const float *col = src.ptr<float>(y0 - 3) + u;
        for (int k = 0; k < kTaps; ++k) acc += w[k] * col[k * stride];
      } else {
        for (int k = 0; k < kTaps; ++k) {
          const int yy = std::clamp(y0 + k - 3, 0, rows - 1);
          acc += w[k] * src.ptr<float>(yy)[u];
        }
      }
      out[u] = acc;
    }
  }
}

// Branch-free selection, bit for bit the same as `m ? a : b` for a mask m of all ones or all zeros: GCC
// vectorises the loops written with it, where it leaves a ternary of floats as a branch.
inline int32_t bitsOf(float x) { return std::bit_cast<int32_t>(x); }
inline float pick(int32_t m, float a, float b) { return std::bit_cast<float>((bitsOf(a) & m) | (bitsOf(b) & ~m)); }
inline int32_t maskOf(bool c) { return -static_cast<int32_t>(c); }
// std::isfinite(x) as a mask (a comparison, which vectorises; std::isfinite does not).
inline int32_t finiteMask(float x) { return maskOf(std::abs(x) <= std::numeric_limits<float>::max()); }

// One step of a running minimum over a row, remembering where it was found: best[u] = x[u] and at[u] =
// code where x[u] < best[u] (the first of equal values wins). Written as a bit blend, which GCC
// vectorises (a conditional store it does not).
inline void argminStep(float *__restrict best, int *__restrict at, const float *__restrict x, int n, int code) {
  for (int u = 0; u < n; ++u) {
    const float b = best[u], xv = x[u];
    const int a = at[u];
    const int lower = -static_cast<int>(xv < b);
    best[u] = std::min(b, xv);
    at[u] = (code & lower) | (a & ~lower);
  }
}

// The integer search in fixed point (DESIGN §4.2's window cost, issue 6's kernel). Normalised
// intensities become integers (· qScale), the absolute differences 16-bit, and the window sums exact
// integers: 16-bit where the largest window cannot overflow them, else 32-bit. Being exact, the sums
// do not depend on the order they are formed in, so the streamed search (incremental sums over rows
// and columns) and the reference (every window summed afresh) agree to the bit by construction.
constexpr int kMaxScale = 4096;  // finer than any camera's grey levels after normalisation
constexpr int kMinScale16 = 512; // below this, use 32-bit sums with kMaxScale instead
constexpr int kMaxSpan = 32;     // shiftable-window span: windows up to 41 (config) give 21
// A rounded prediction meaning "no prediction here" (it was not finite): no offset has a partner.
constexpr int32_t kNoPartner = std::numeric_limits<int32_t>::min() / 4;

inline int16_t toFixed(float x, float scale) {
  const float y = std::min(std::max(x * scale, -32768.0f), 32767.0f);
  return static_cast<int16_t>(std::floor(y + 0.5f));
}

// One row of PairMatcher::quantize: aq = a · scale and bq = (b0 interpolated towards b1 by t) · scale,
// rounded, with ak, bk = 1 where finite (and 0 in aq, bq elsewhere). Returns bit 0: all of a finite,
// bit 1: all of b.
ICI_SIMD_CLONES int quantizeRow(const float *__restrict a, const float *__restrict b0, const float *__restrict b1,
                                float t, float scale, int16_t *__restrict aq, int16_t *__restrict bq,
                                uint8_t *__restrict ak, uint8_t *__restrict bk, int cols) {
  int32_t aAll = -1, bAll = -1;
  for (int u = 0; u < cols; ++u) {
    const float b = t > 0.0f ? (1.0f - t) * b0[u] + t * b1[u] : b0[u];
    const int32_t ma = finiteMask(a[u]), mb = finiteMask(b);
    aq[u] = toFixed(pick(ma, a[u], 0.0f), scale);
    bq[u] = toFixed(pick(mb, b, 0.0f), scale);
    ak[u] = static_cast<uint8_t>(ma & 1);
    bk[u] = static_cast<uint8_t>(mb & 1);
    aAll &= ma;
    bAll &= mb;
  }
  return (aAll & 1) | ((bAll & 1) << 1);
}

// d[u] = min(|a[u] − b[u]|, cap): every pixel has a partner.
ICI_SIMD_CLONES void diffRowFull(const int16_t *__restrict a, const int16_t *__restrict b, uint16_t *__restrict d,
                                 int cols, int cap) {
  for (int u = 0; u < cols; ++u) {
    const int x = std::abs(static_cast<int>(a[u]) - static_cast<int>(b[u]));
    d[u] = static_cast<uint16_t>(std::min(x, cap));
  }
}

// How many pixels of a difference row lack a partner.
enum RowMissing : uint8_t { kNoneMissing = 0, kSomeMissing = 1, kAllMissing = 2 };

// Per-pixel partner rows: row base + pq[u] of the target (valid when in [0, last] and both pixels are
// finite). d = 0 and ok = 0 where there is no partner; returns how many pixels have none.
ICI_SIMD_CLONES RowMissing diffRowGather(const int16_t *__restrict a, const uint8_t *__restrict aok,
                                   const int16_t *__restrict tq, const uint8_t *__restrict tok, size_t stride,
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
ICI_SIMD_CLONES void columnStep16(uint16_t *col, const uint16_t *add, const uint16_t *sub, int cols) {
  columnStep(col, add, sub, cols);
}
ICI_SIMD_CLONES void columnStep32(uint32_t *col, const uint16_t *add, const uint16_t *sub, int cols) {
  columnStep(col, add, sub, cols);
}
ICI_SIMD_CLONES void columnAdd16(uint16_t *col, const uint16_t *add, int cols) { columnAdd(col, add, cols); }
ICI_SIMD_CLONES void columnAdd32(uint32_t *col, const uint16_t *add, int cols) { columnAdd(col, add, cols); }
inline void columnStepOf(uint16_t *c, const uint16_t *a, const uint16_t *s, int n) { columnStep16(c, a, s, n); }
inline void columnStepOf(uint32_t *c, const uint16_t *a, const uint16_t *s, int n) { columnStep32(c, a, s, n); }
inline void columnAddOf(uint16_t *c, const uint16_t *a, int n) { columnAdd16(c, a, n); }
inline void columnAddOf(uint32_t *c, const uint16_t *a, int n) { columnAdd32(c, a, n); }

// Horizontal window sums of a row of vertical sums (col[u] valid for u in [−r, cols + r), the border
// reflected): sum[u] = Σ_{|j| ≤ r} col[u + j]. Then, when `scale` > 0, the cost of the whole window
// cost[u] = sum[u] · scale; otherwise the sums themselves, in `sums`.
template <class Sum, int R>
inline __attribute__((always_inline)) void windowRowFixed(const Sum *__restrict col, float *__restrict cost,
                                                          uint32_t *__restrict sums, int cols, float scale) {
  if (scale > 0.0f) {
    for (int u = 0; u < cols; ++u) {
      Sum s = col[u - R];
      for (int j = -R + 1; j <= R; ++j) s = static_cast<Sum>(s + col[u + j]);
      cost[u] = static_cast<float>(s) * scale;
    }
  } else {
    for (int u = 0; u < cols; ++u) {
      Sum s = col[u - R];
      for (int j = -R + 1; j <= R; ++j) s = static_cast<Sum>(s + col[u + j]);
      sums[u] = s;
    }
  }
}
template <class Sum>
inline __attribute__((always_inline)) void windowRowAny(const Sum *__restrict col, float *__restrict cost,
                                                        uint32_t *__restrict sums, int cols, int r, float scale) {
  switch (r) {
  case 0: return windowRowFixed<Sum, 0>(col, cost, sums, cols, scale);
  case 1: return windowRowFixed<Sum, 1>(col, cost, sums, cols, scale);
  case 2: return windowRowFixed<Sum, 2>(col, cost, sums, cols, scale);
  case 3: return windowRowFixed<Sum, 3>(col, cost, sums, cols, scale);
  case 4: return windowRowFixed<Sum, 4>(col, cost, sums, cols, scale);
  case 5: return windowRowFixed<Sum, 5>(col, cost, sums, cols, scale);
  case 6: return windowRowFixed<Sum, 6>(col, cost, sums, cols, scale);
  case 7: return windowRowFixed<Sum, 7>(col, cost, sums, cols, scale);
  default: break;
  }
  // Larger windows: tap by tap over the row.
  for (int u = 0; u < cols; ++u) sums[u] = col[u - r];
  for (int j = -r + 1; j <= r; ++j)
    for (int u = 0; u < cols; ++u) sums[u] = static_cast<Sum>(sums[u] + col[u + j]);
  if (scale > 0.0f)
    for (int u = 0; u < cols; ++u) cost[u] = static_cast<float>(sums[u]) * scale;
}
ICI_SIMD_CLONES void windowRow16(const uint16_t *col, float *cost, uint32_t *sums, int cols, int r, float scale) {
  windowRowAny(col, cost, sums, cols, r, scale);
}
ICI_SIMD_CLONES void windowRow32(const uint32_t *col, float *cost, uint32_t *sums, int cols, int r, float scale) {
  windowRowAny(col, cost, sums, cols, r, scale);
}
inline void windowRowOf(const uint16_t *c, float *k, uint32_t *s, int n, int r, float f) { windowRow16(c, k, s, n, r, f); }
inline void windowRowOf(const uint32_t *c, float *k, uint32_t *s, int n, int r, float f) { windowRow32(c, k, s, n, r, f); }

// Cost of windows with pixels lacking a partner: the mean over the valid part, sum / (qScale · count),
// where the centre pixel has a partner and more than a quarter of the window does; kInvalidCost
// elsewhere. A window whose pixels all have partners gets the whole-window cost bit for bit (count =
// area: the same reciprocal, formed the same way).
ICI_SIMD_CLONES void partialCost(const uint32_t *__restrict sums, const int *__restrict count,
                                 const uint8_t *__restrict centreOk, float *__restrict cost, int cols, int area,
                                 int qScale) {
  for (int u = 0; u < cols; ++u) {
    const int n = count[u];
    const float inv = 1.0f / static_cast<float>(qScale * std::max(n, 1));
    const bool use = centreOk[u] != 0 && 4 * n > area;
    cost[u] = use ? static_cast<float>(sums[u]) * inv : kInvalidCost;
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

// The integer search's decision for one row of channel c, from the final cost rows cp[o] of its nOff
// offsets: the lowest cost and its offset (the first, on ties), the lowest cost more than one offset
// away from it, the parabola through the best and its neighbours; disparity and distinctiveness.
// Eight pixels at a time in vector registers, every offset's cost read once for the minimum (the
// parabola's neighbours are caught on the way) and once for the second minimum; the last columns one by
// one with the same operations.
ICI_SIMD_CLONES void PairMatcher::searchRow(int c, int v, const float *const *cp, int nOff, int cols, int lo,
                                            bool havePred) {
  using F = float __attribute__((vector_size(32)));
  using I = int32_t __attribute__((vector_size(32)));
  constexpr int kLanes = 8;
  // (By reference: a 32-byte vector returned by value would change the baseline clone's ABI.)
  auto load = [](F &x, const float *p) { std::memcpy(&x, p, sizeof x); };
  const auto minDistinct = static_cast<float>(params_.minDistinctiveness);
  const auto distinctRange = static_cast<float>(params_.distinctivenessRange);
  float *dp = disp_[c].ptr<float>(v);
  float *qp = conf_[c].ptr<float>(v);
  const int32_t *pp = havePred ? predQ_.ptr<int32_t>(v) : zeroRow_.data();
  const float inf = std::numeric_limits<float>::infinity();
  // kGroup vectors side by side: each offset's step depends on the one before, and independent groups
  // hide that latency.
  constexpr int kGroup = 2;
  int u = 0;
  for (; u + kGroup * kLanes <= cols; u += kGroup * kLanes) {
    F best[kGroup], prev[kGroup], cm[kGroup], cq[kGroup], second[kGroup];
    I at[kGroup];
    for (int g = 0; g < kGroup; ++g) {
      load(best[g], cp[0] + u + g * kLanes);
      prev[g] = cm[g] = cq[g] = best[g];
      at[g] = I{} + 0;
      second[g] = F{} + inf;
    }
    for (int o = 1; o < nOff; ++o) {
      for (int g = 0; g < kGroup; ++g) {
        F x;
        load(x, cp[o] + u + g * kLanes);
        cq[g] = at[g] == o - 1 ? x : cq[g]; // the right neighbour of the best so far
        const I lower = x < best[g];
        cm[g] = lower ? prev[g] : cm[g];
        best[g] = lower ? x : best[g];
        at[g] = lower ? I{} + o : at[g];
        prev[g] = x;
      }
    }
    for (int o = 0; o < nOff; ++o) {
      for (int g = 0; g < kGroup; ++g) {
        F x;
        load(x, cp[o] + u + g * kLanes);
        const I d = at[g] - o;
        second[g] = ((d > 1) | (d < -1)) & (x < second[g]) ? x : second[g];
      }
    }
    for (int g = 0; g < kGroup; ++g) {
      const I interior = (at[g] > 0) & (at[g] < nOff - 1);
      const F den = cm[g] - 2.0f * best[g] + cq[g];
      F sub = 0.5f * (cm[g] - cq[g]) / den;
      sub = sub < -0.5f ? F{} - 0.5f : sub;
      sub = sub > 0.5f ? F{} + 0.5f : sub;
      sub = interior & (den > 1e-12f) ? sub : F{} + 0.0f;
      const F edge = interior ? F{} + 1.0f : F{} + 0.0f;
      const F floor2 = second[g] > 1e-9f ? second[g] : F{} + 1e-9f;
      const F distinct =
          second[g] <= std::numeric_limits<float>::max() ? (second[g] - best[g]) / floor2 : F{} + 0.5f;
      F q = (distinct - minDistinct) / distinctRange;
      q = q < 0.0f ? F{} + 0.0f : q;
      q = q > 1.0f ? F{} + 1.0f : q;
      q = edge * q;
      I centre;
      std::memcpy(&centre, pp + u + g * kLanes, sizeof centre);
      F d = __builtin_convertvector(centre + lo + at[g], F) + sub;
      d = centre == kNoPartner ? F{} + NAN : d;
      std::memcpy(dp + u + g * kLanes, &d, sizeof d);
      std::memcpy(qp + u + g * kLanes, &q, sizeof q);
    }
  }
  for (; u < cols; ++u) {
    float best = cp[0][u], prev = best, cm = best, cq = best;
    int at = 0;
    for (int o = 1; o < nOff; ++o) {
      const float x = cp[o][u];
      cq = at == o - 1 ? x : cq;
      const bool lower = x < best;
      cm = lower ? prev : cm;
      best = lower ? x : best;
      at = lower ? o : at;
      prev = x;
    }
    float second = inf;
    for (int o = 0; o < nOff; ++o) {
      const float x = cp[o][u];
      const int d = at - o;
      second = (d > 1 || d < -1) && x < second ? x : second;
    }
    const bool interior = at > 0 && at < nOff - 1;
    const float den = cm - 2.0f * best + cq;
    float sub = 0.5f * (cm - cq) / den;
    sub = sub < -0.5f ? -0.5f : sub;
    sub = sub > 0.5f ? 0.5f : sub;
    sub = interior && den > 1e-12f ? sub : 0.0f;
    const float edge = interior ? 1.0f : 0.0f; // a minimum on the border of the range: the truth may lie outside
    const float floor2 = second > 1e-9f ? second : 1e-9f;
    const float distinct = second <= std::numeric_limits<float>::max() ? (second - best) / floor2 : 0.5f;
    float q = (distinct - minDistinct) / distinctRange;
    q = q < 0.0f ? 0.0f : q;
    q = q > 1.0f ? 1.0f : q;
    q = edge * q;
    const int32_t centre = pp[u];
    dp[u] = centre == kNoPartner ? NAN : static_cast<float>(centre + lo + at) + sub;
    qp[u] = q;
  }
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
  refQ_.create(rows, cols, CV_16S);
  tgtQ_.create(rows, cols, CV_16S);
  refOk_.create(rows, cols, CV_8U);
  tgtOk_.create(rows, cols, CV_8U);
  refRowOk_.assign(static_cast<size_t>(rows), 1);
  tgtRowOk_.assign(static_cast<size_t>(rows), 1);
  for (int v = 0; v < rows; ++v) {
    const float *a = ref.ptr<float>(v);
    const float *b0 = tgt.ptr<float>(v);
    const float *b1 = tgt.ptr<float>(std::min(v + 1, rows - 1));
    int16_t *aq = refQ_.ptr<int16_t>(v);
    int16_t *bq = tgtQ_.ptr<int16_t>(v);
    uint8_t *ak = refOk_.ptr<uint8_t>(v);
    uint8_t *bk = tgtOk_.ptr<uint8_t>(v);
    const int all = quantizeRow(a, b0, b1, t, scale, aq, bq, ak, bk, cols);
    refRowOk_[static_cast<size_t>(v)] = static_cast<uint8_t>(all & 1);
    tgtRowOk_[static_cast<size_t>(v)] = static_cast<uint8_t>(all >> 1);
  }
  zeroRow_.assign(static_cast<size_t>(cols), 0);
  if (prediction.empty()) return;
  CV_Assert(prediction.type() == CV_32F && prediction.size() == ref.size());
  predQ_.create(rows, cols, CV_32S);
  for (int v = 0; v < rows; ++v) {
    const float *p = prediction.ptr<float>(v);
    int32_t *q = predQ_.ptr<int32_t>(v);
    for (int u = 0; u < cols; ++u)
      q[u] = std::abs(p[u]) < 1e6f ? static_cast<int32_t>(std::lround(p[u])) : kNoPartner;
  }
}

uint8_t PairMatcher::diffRow(int v, int r, bool havePred, uint16_t *d, uint8_t *ok) const {
  const int cols = refQ_.cols;
  const int base = v + qShift_ + r;
  const int16_t *a = refQ_.ptr<int16_t>(v);
  if (!havePred) {
    if (base < 0 || base > qLast_) { // the whole partner row lies outside the target
      std::fill_n(d, cols, uint16_t{0});
      std::fill_n(ok, cols, uint8_t{0});
      return kAllMissing;
    }
    if (refRowOk_[static_cast<size_t>(v)] && tgtRowOk_[static_cast<size_t>(base)]) {
      diffRowFull(a, tgtQ_.ptr<int16_t>(base), d, cols, qScale_);
      return kNoneMissing;
    }
  }
  const int32_t *pq = havePred ? predQ_.ptr<int32_t>(v) : zeroRow_.data();
  return diffRowGather(a, refOk_.ptr<uint8_t>(v), tgtQ_.ptr<int16_t>(), tgtOk_.ptr<uint8_t>(), tgtQ_.step1(), pq,
                       base, qLast_, d, ok, cols, qScale_);
}

// The reference integer search: every offset's cost image of every channel, each window summed afresh
// over its reflected pixels (no running sums), kept whole (nCh · nOff images).
template <class Sum> void PairMatcher::searchDirect(int lo, int nOff, bool havePred) {
  const int rows = refQ_.rows;
  const int cols = refQ_.cols;
  const int nCh = static_cast<int>(params_.windows.size());
  costs_.resize(static_cast<size_t>(nCh));
  for (auto &c : costs_) { // grow only: the cascade root searches more offsets than the rest
    if (c.size() < static_cast<size_t>(nOff)) c.resize(static_cast<size_t>(nOff));
  }
  diffImg_.create(rows, cols, CV_16U);
  okImg_.create(rows, cols, CV_8U);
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
      cv::Mat &cost = costs_[static_cast<size_t>(c)][static_cast<size_t>(o)];
      cost.create(rows, cols, CV_32F);
      for (int v = 0; v < rows; ++v) {
        bool anyBad = false;
        for (int i = -r; i <= r; ++i) anyBad |= bad[static_cast<size_t>(reflectIndex(v + i, rows))] != 0;
        float *cp = cost.ptr<float>(v);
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
          const auto s = static_cast<uint32_t>(sum);
          if (!anyBad) {
            cp[u] = static_cast<float>(s) * (1.0f / static_cast<float>(qScale_ * area));
          } else {
            const uint8_t centre = okImg_.ptr<uint8_t>(v)[u];
            partialCost(&s, &n, &centre, cp + u, 1, area, qScale_);
          }
        }
      }
      // Shiftable windows: each pixel takes the best of the windows that contain it, not only the one
      // centred on it, so a window straddling a height discontinuity does not drag the pixels on the
      // far side to the near side's disparity ("foreground fattening"). A min filter over the window
      // of the centred costs is exactly that.
      if (params_.shiftableWindows && side >= 5) filter_.minFilter(cost, side / 2 + 1);
    }
  }
  costRows_.resize(static_cast<size_t>(nOff)); // capacity kept between calls
  for (int c = 0; c < nCh; ++c) {
    for (int v = 0; v < rows; ++v) {
      for (int o = 0; o < nOff; ++o)
        costRows_[static_cast<size_t>(o)] = costs_[static_cast<size_t>(c)][static_cast<size_t>(o)].ptr<float>(v);
      searchRow(c, v, costRows_.data(), nOff, cols, lo, havePred);
    }
  }
}

// The streamed integer search: the same values as searchDirect (test Matcher.TheStreamedSearchEqualsTheCostVolume)
// with row rings in place of the cost images. Per offset, a ring of difference and validity rows, shared
// by every window channel; per channel and offset (a CostStream), one row of vertical window sums carried
// from row to row, and a ring of cost rows after the horizontal pass of the shiftable-window minimum.
// Blocks of kBlock output rows go through every stream in turn, so each stream's rings stay in cache.
// The valid fraction of a window is counted only for rows whose window holds a pixel without a partner
// (elsewhere the count is the area, and the cost the whole window's).
template <class Sum> void PairMatcher::searchStreamed(int lo, int nOff, bool havePred) {
  constexpr int kBlock = 8;
  const int rows = refQ_.rows;
  const int cols = refQ_.cols;
  const int nCh = static_cast<int>(params_.windows.size());
  int rMax = 0, kMax = 1;
  for (const int side : params_.windows) {
    rMax = std::max(rMax, side / 2);
    kMax = std::max(kMax, side / 2 + 1);
  }
  // Ring sizes: a stream looks ahead by at most its window's half plus the minimum's span and looks back
  // as far; the ring covers both with room to spare. Every read checks that its row is still in its ring.
  // Buffers only grow: the cascade root searches more offsets than the rest, and the per-frame path must
  // not allocate once warm (test SteadyState.PerFramePathAllocatesNothing).
  const int ringA = 2 * (rMax + kMax) + 2 * kBlock + 16;
  if (diffRing_.rows < nOff * ringA || diffRing_.cols != cols) {
    diffRing_.create(nOff * ringA, cols, CV_16U);
    okRing_.create(nOff * ringA, cols, CV_8U);
  }
  rowBad_.assign(static_cast<size_t>(nOff * ringA), 0);
  diffNext_.assign(static_cast<size_t>(nOff), 0);
  colReflect_.resize(static_cast<size_t>(cols + 2 * rMax + 2));
  for (int i = -rMax - 1; i <= cols + rMax; ++i)
    colReflect_[static_cast<size_t>(i + rMax + 1)] = reflectIndex(i, cols);
  const int *colAt = colReflect_.data() + rMax + 1;
  if (streams_.size() < static_cast<size_t>(nCh * nOff)) streams_.resize(static_cast<size_t>(nCh * nOff));
  for (int c = 0; c < nCh; ++c) {
    const int side = params_.windows[static_cast<size_t>(c)];
    const int k = params_.shiftableWindows && side >= 5 ? side / 2 + 1 : 1;
    for (int o = 0; o < nOff; ++o) {
      CostStream &st = streams_[static_cast<size_t>(c * nOff + o)];
      st.r = side / 2;
      st.k = k;
      // The same ring size for every stream, so a stream's ring fits whichever channel it serves next.
      st.ringK = kMax + kBlock + 2;
      if constexpr (sizeof(Sum) == 2)
        st.col16.resize(static_cast<size_t>(cols + 2 * rMax));
      else
        st.col32.resize(static_cast<size_t>(cols + 2 * rMax));
      st.cost.create(st.ringK, cols, CV_32F);
      st.cNext = 0;
    }
  }
  rowCost_.resize(static_cast<size_t>(cols));
  rowSum_.resize(static_cast<size_t>(cols));
  count_.resize(static_cast<size_t>(cols));
  if (finalRows_.rows < nCh * nOff * kBlock || finalRows_.cols != cols)
    finalRows_.create(nCh * nOff * kBlock, cols, CV_32F);
  finalAt_.resize(static_cast<size_t>(nCh * nOff * kBlock));

  auto ringRow = [](int next, int ring, int t) {
    CV_Assert(t < next && t >= next - ring); // the row was made and is still in its ring
    return t % ring;
  };
  auto at = [&](int o, int t) { return o * ringA + ringRow(diffNext_[static_cast<size_t>(o)], ringA, t); };
  auto diffOf = [&](int o, int t) { return diffRing_.ptr<uint16_t>(at(o, t)); };
  auto okOf = [&](int o, int t) { return okRing_.ptr<uint8_t>(at(o, t)); };
  auto missing = [&](int o, int t) { return rowBad_[static_cast<size_t>(at(o, t))]; };
  auto bad = [&](int o, int t) { return missing(o, t) != kNoneMissing; };
  // Difference and validity rows of offset o up to row t.
  auto ensureDiff = [&](int o, int t) {
    for (int &next = diffNext_[static_cast<size_t>(o)]; next <= t; ++next) {
      const int row = o * ringA + next % ringA;
      rowBad_[static_cast<size_t>(row)] =
          diffRow(next, lo + o, havePred, diffRing_.ptr<uint16_t>(row), okRing_.ptr<uint8_t>(row));
    }
  };
  // Cost rows of stream (c, o) up to row t: the vertical window sums, the horizontal ones with the
  // valid-fraction normalisation, then the horizontal pass of the shiftable-window minimum.
  auto ensureCost = [&](CostStream &st, int o, int t) {
    const int r = st.r;
    const int side = 2 * r + 1;
    const int area = side * side;
    const float whole = 1.0f / static_cast<float>(qScale_ * area);
    Sum *col = nullptr;
    if constexpr (sizeof(Sum) == 2)
      col = st.col16.data() + rMax;
    else
      col = st.col32.data() + rMax;
    float *cr = rowCost_.data();
    while (st.cNext <= t) {
      const int v = st.cNext;
      ensureDiff(o, std::min(v + r, rows - 1));
      if (v == 0) {
        std::fill_n(col, cols, Sum{0});
        for (int i = -r; i <= r; ++i) columnAddOf(col, diffOf(o, reflectIndex(i, rows)), cols);
      } else {
        columnStepOf(col, diffOf(o, reflectIndex(v + r, rows)), diffOf(o, reflectIndex(v - r - 1, rows)), cols);
      }
      for (int j = 1; j <= r; ++j) { // the reflected border columns
        col[-j] = col[colAt[-j]];
        col[cols - 1 + j] = col[colAt[cols - 1 + j]];
      }
      bool anyBad = false;
      for (int i = -r; i <= r && !anyBad; ++i) anyBad = bad(o, reflectIndex(v + i, rows));
      if (!anyBad) {
        windowRowOf(col, cr, rowSum_.data(), cols, r, whole);
      } else { // mean over the valid part of the window (see partialCost)
        windowRowOf(col, cr, rowSum_.data(), cols, r, 0.0f);
        int *cnt = count_.data();
        std::fill_n(cnt, cols, 0);
        for (int i = -r; i <= r; ++i) {
          const int row = reflectIndex(v + i, rows);
          const uint8_t m = missing(o, row);
          if (m == kAllMissing) continue;
          if (m == kNoneMissing) {
            for (int u = 0; u < cols; ++u) cnt[u] += side;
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
        const uint8_t *centre = okOf(o, v);
        if (!bad(o, v)) // the centre row has all its partners (its ok row was not written)
          std::fill_n(okRing_.ptr<uint8_t>(at(o, v)), cols, uint8_t{1});
        partialCost(rowSum_.data(), cnt, centre, cr, cols, area, qScale_);
      }
      float *dst = st.cost.ptr<float>(v % st.ringK);
      if (st.k > 1)
        WindowFilter::rowMin(cr, dst, cols, st.k);
      else
        std::copy_n(cr, cols, dst);
      ++st.cNext;
    }
  };
  // Final cost row v of stream (c, o): the vertical pass of the minimum (minFilter), or the cost row.
  auto finalRow = [&](CostStream &st, int o, int v, float *out) -> const float * {
    const int a = st.k / 2;
    const int first = std::max(0, v - a), last = std::min(rows - 1, v - a + st.k - 1);
    ensureCost(st, o, last);
    auto costRow = [&](int t) { return st.cost.ptr<float>(ringRow(st.cNext, st.ringK, t)); };
    if (st.k == 1 || first == last) return costRow(first);
    const float *in[kMaxSpan];
    CV_Assert(last - first < kMaxSpan);
    for (int i = first; i <= last; ++i) in[i - first] = costRow(i);
    WindowFilter::columnMinOf(out, in, last - first + 1, cols);
    return out;
  };

  for (int v0 = 0; v0 < rows; v0 += kBlock) {
    const int nb = std::min(kBlock, rows - v0);
    for (int c = 0; c < nCh; ++c)
      for (int o = 0; o < nOff; ++o) {
        CostStream &st = streams_[static_cast<size_t>(c * nOff + o)];
        for (int b = 0; b < nb; ++b) {
          const size_t slot = static_cast<size_t>((c * nOff + o) * kBlock + b);
          finalAt_[slot] = finalRow(st, o, v0 + b, finalRows_.ptr<float>(static_cast<int>(slot)));
        }
      }
    costRows_.resize(static_cast<size_t>(nOff));
    for (int c = 0; c < nCh; ++c)
      for (int b = 0; b < nb; ++b) {
        for (int o = 0; o < nOff; ++o)
          costRows_[static_cast<size_t>(o)] = finalAt_[static_cast<size_t>((c * nOff + o) * kBlock + b)];
        searchRow(c, v0 + b, costRows_.data(), nOff, cols, lo, havePred);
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
  auto fuseChannels = [&] {
    float *f = fused_.ptr<float>();
    for (size_t n = 0; n < pixels; ++n) {
      float sw = 0, swd = 0;
      for (int c = 0; c < nCh; ++c) {
        const float q = confAt[c][n];
        const float dv = dispAt[c][n];
        if (q > 0 && std::isfinite(dv)) {
          sw += q;
          swd += q * dv;
        }
      }
      if (sw > 0) {
        f[n] = swd / sw;
      } else { // no channel is confident: keep the unweighted mean so refinement still runs
        float s = 0;
        for (int c = 0; c < nCh; ++c) s += dispAt[c][n];
        f[n] = s / static_cast<float>(nCh);
      }
    }
  };
  hess_.resize(nCh);
  resid_.resize(nCh);
  fuseChannels();
  err_.create(ref.size(), CV_32F);
  prod_.create(ref.size(), CV_32F);
  g2_.create(ref.size(), CV_32F);
  e2_.create(ref.size(), CV_32F);
  for (int it = 0; it < std::max(1, params_.refineIterations); ++it) {
    warpV(tgt, warped_, shift, 0.0f, [&](int v) { return fused_.ptr<float>(v); });
    for (int v = 0; v < rows; ++v) {
      const float *__restrict a = ref.ptr<float>(v);
      const float *__restrict b = warped_.ptr<float>(v);
      const float *__restrict g = refGradV.ptr<float>(v);
      float *__restrict e = err_.ptr<float>(v);
      float *__restrict pr = prod_.ptr<float>(v);
      float *__restrict gg = g2_.ptr<float>(v);
      float *__restrict ee = e2_.ptr<float>(v);
      const float *__restrict fr = fused_.ptr<float>(v);
      for (int u = 0; u < cols; ++u) {
        const int32_t ok = finiteMask(b[u]);
        const float ev = pick(ok, a[u] - b[u], 0.0f);
        e[u] = pick(ok, ev, NAN);
        // Gauss–Newton for one disparity per window, each pixel linearised at its own current estimate
        // f: δ = Σ g²·f + Σ g·e over Σ g². (The plain update f + Σ g·e / Σ g² would keep each pixel's
        // deviation from its window mean forever, and with it the noise of the cascade prediction.)
        pr[u] = pick(ok, g[u] * ev + g[u] * g[u] * fr[u], 0.0f);
        gg[u] = pick(ok, g[u] * g[u], 0.0f);
        ee[u] = pick(ok, ev * ev, kInvalidCost);
      }
    }
    const bool last = it + 1 >= params_.refineIterations;
    for (int c = 0; c < nCh; ++c) {
      const int side = params_.windows[c];
      // Shiftable windows in the refinement too: each pixel takes the solution of the window, among
      // those containing it, whose residual is lowest (the one that does not straddle an edge).
      const int reach = (params_.shiftableWindows && side >= 5) ? (side / 2 + 1) / 2 : 0;
      filter_.boxMean(prod_, box_, side);
      filter_.boxMean(g2_, hess_[c], side);
      if (last || reach > 0) filter_.boxMean(e2_, resid_[c], side);
      // Every window's solution Σ(g·e + g²·f) / Σg², divided here in one vectorised pass; the pass below
      // only looks up the chosen window's (and uses it where that window's Σg² > 1e-12).
      for (int v = 0; v < rows; ++v) {
        float *__restrict q = box_.ptr<float>(v);
        const float *__restrict h = hess_[c].ptr<float>(v);
        for (int u = 0; u < cols; ++u) q[u] = q[u] / h[u];
      }
      const int span = 2 * reach + 1;
      rowMin_.resize(static_cast<size_t>(cols));
      rowBest_.resize(static_cast<size_t>(cols));
      float *bestRes = rowMin_.data();
      int *bestAt = rowBest_.data(); // 0: the pixel's own window; k > 0: neighbour k − 1 in scan order
      // The planes read at the chosen window's centre, by element index (all are continuous, ref's size).
      const float *hessAt = hess_[c].ptr<float>();
      const float *solAt = box_.ptr<float>();
      const float *resAt = resid_[c].ptr<float>();
      CV_Assert(hess_[c].isContinuous() && box_.isContinuous() && (resid_[c].empty() || resid_[c].isContinuous()));
      const auto stride = static_cast<std::ptrdiff_t>(cols);
      // Index step from a pixel to neighbour k − 1 (row-major scan of the span × span neighbourhood).
      neighbourStep_.assign(1, 0);
      for (int k = 1; k <= span * span; ++k)
        neighbourStep_.push_back(((k - 1) / span - reach) * stride + ((k - 1) % span - reach));
      // Interior columns, whose neighbourhood lies inside the row: neighbour by neighbour over the
      // whole row, in the same scan order as the border columns below, so that the comparisons vectorise.
      const int uLo = std::min(reach, cols), uHi = std::max(uLo, cols - reach);
      for (int v = 0; v < rows; ++v) {
        const float *f = fused_.ptr<float>(v);
        const float *e = err_.ptr<float>(v);
        float *dp = disp_[c].ptr<float>(v);
        const std::ptrdiff_t rowAt = static_cast<std::ptrdiff_t>(v) * stride;
        if (reach > 0) {
          std::copy_n(resAt + rowAt, cols, bestRes);
          std::fill_n(bestAt, cols, 0);
          for (int dv = -reach; dv <= reach; ++dv) {
            const int vv = v + dv;
            if (vv < 0 || vv >= rows) continue;
            const float *rr = resAt + static_cast<std::ptrdiff_t>(vv) * stride;
            for (int du = -reach; du <= reach; ++du) {
              const int code = (dv + reach) * span + (du + reach) + 1;
              argminStep(bestRes + uLo, bestAt + uLo, rr + du + uLo, uHi - uLo, code);
            }
          }
        }
        for (int u = 0; u < cols; ++u) {
          if (!std::isfinite(e[u])) { // the pixel's own partner lies outside the target frame
            dp[u] = NAN;
            continue;
          }
          std::ptrdiff_t at = rowAt + u;
          if (reach > 0 && u >= uLo && u < uHi) {
            at += neighbourStep_[static_cast<size_t>(bestAt[u])];
          } else if (reach > 0) { // border columns: the neighbourhood is cut at the row's ends
            float best = resAt[at];
            int bv = v, bu = u;
            for (int dv = -reach; dv <= reach; ++dv) {
              const int vv = v + dv;
              if (vv < 0 || vv >= rows) continue;
              const float *rr = resAt + static_cast<std::ptrdiff_t>(vv) * stride;
              for (int du = -reach; du <= reach; ++du) {
                const int uu = u + du;
                if (uu < 0 || uu >= cols || !(rr[uu] < best)) continue;
                best = rr[uu];
                bv = vv;
                bu = uu;
              }
            }
            at = static_cast<std::ptrdiff_t>(bv) * stride + bu;
          }
          const float den = hessAt[at];
          const float solved = den > 1e-12f ? solAt[at] : f[u];
          dp[u] = std::clamp(solved, f[u] - 0.5f, f[u] + 0.5f);
        }
      }
    }
    if (last) noiseSigma_ = std::max(kMinNoiseSigma, robustSigma(err_, sample_) / std::sqrt(2.0));
    fuseChannels();
  }

  // 3. Per-channel confidence from the noise model, then fusion over channels (DESIGN §4.3).
  const float var2 = static_cast<float>(2.0 * noiseSigma_ * noiseSigma_);
  out.disparity.create(ref.size(), CV_32F);
  out.confidence.create(ref.size(), CV_32F);
  out.sigmaPx.create(ref.size(), CV_32F);
  const auto agreePx = static_cast<float>(params_.agreePx);
  constexpr float kModelFloorPx = 0.02f; // interpolation and model error no window averages away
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
  const float *const *hessAt = hessAt_.data();
  const float *const *residAt = residAt_.data();
  const float *areaOf = areaOf_.data();
  for (int v = 0; v < rows; ++v) {
    float *od = out.disparity.ptr<float>(v);
    float *oc = out.confidence.ptr<float>(v);
    float *os = out.sigmaPx.ptr<float>(v);
    const size_t rowAt = static_cast<size_t>(v) * static_cast<size_t>(cols);
    for (int u = 0; u < cols; ++u) {
      const size_t at = rowAt + static_cast<size_t>(u);
      float sw = 0, swd = 0, swd2 = 0, sc = 0, sws = 0;
      for (int c = 0; c < nCh; ++c) {
        const float dv = dispAt[c][at];
        if (!std::isfinite(dv)) continue;
        float q = confAt[c][at];
        const float n = areaOf[c];
        const float h = hessAt[c][at];
        const float sigma = std::sqrt(var2 / std::max(n * h, 1e-12f) + kModelFloorPx * kModelFloorPx);
        const float rho = residAt[c][at] / var2; // ≈ 1 for a correct match
        q *= std::exp(-std::max(0.0f, rho - 1.5f));
        sc += q;
        if (q <= 0) continue;
        sw += q;
        swd += q * dv;
        swd2 += q * dv * dv;
        sws += q * sigma;
      }
      if (sw <= 0) {
        od[u] = NAN;
        oc[u] = 0.0f;
        os[u] = INFINITY;
        continue;
      }
      const float mean = swd / sw;
      const float var = std::max(0.0f, swd2 / sw - mean * mean);
      od[u] = mean;
      oc[u] = std::clamp(sc / static_cast<float>(nCh) * std::exp(-0.5f * var / (agreePx * agreePx)), 0.0f, 1.0f);
      os[u] = sws / sw;
    }
  }
}

} // namespace ici
