#include "core/matcher.h"

#include <algorithm>
#include <bit>
#include <cmath>
#include <cstdint>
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
// `offset`. (The integer search interpolates linearly, fused with its difference: absDiffV.)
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

// second[u] = min(second[u], x[u]) over the offsets o more than one away from best[u].
inline void secondStep(float *__restrict second, const int *__restrict best, const float *__restrict x, int n,
                       int o) {
  for (int u = 0; u < n; ++u) {
    const int d = best[u] - o;
    const float c = second[u], xv = x[u];
    second[u] = ((d > 1) | (d < -1)) & (xv < c) ? xv : c;
  }
}

// The integer search's cost image in one pass over the frames: diff(v, u) = |ref(v, u) − tgt(y)| with
// y = v + shift + (pred(v, u) + r) linearly interpolated along v (pred = 0 without a prediction), and
// ok(v, u) = 1 where y falls inside the target frame (diff = 0 and ok = 0 elsewhere). Returns whether any
// pixel fell outside, and how. The same arithmetic, in the same order, as a linear warp of the whole
// target followed by the difference, without the warped image in between.
enum class Outside { None, WholeRows, Pixels }; // WholeRows: each row of `ok` is all 0 or all 1
// One row v of it: returns None (every pixel has a partner), WholeRows (none has: the row's partner row
// lies outside the target) or Pixels (some have not).
inline Outside absDiffRow(const cv::Mat &ref, const cv::Mat &tgt, float shift, float r, const float *pr, int v,
                          float *d, float *k) {
  const int rows = ref.rows;
  const int cols = ref.cols;
  const float maxY = static_cast<float>(rows - 1);
  const float *a = ref.ptr<float>(v);
  const float base = static_cast<float>(v) + shift;
  if (pr == nullptr) { // one y for the whole row
    const float y = base + r;
    if (!(y >= 0.0f && y <= maxY)) {
      std::fill_n(d, cols, 0.0f);
      std::fill_n(k, cols, 0.0f);
      return Outside::WholeRows;
    }
    const int y0 = static_cast<int>(y);
    const float t = y - static_cast<float>(y0);
    const float *__restrict s0 = tgt.ptr<float>(y0);
    const float *__restrict s1 = tgt.ptr<float>(std::min(y0 + 1, rows - 1));
    const float *__restrict ar = a;
    float *__restrict dr = d;
    float *__restrict kr = k;
    int32_t outside = 0;
    for (int u = 0; u < cols; ++u) {
      const float b = (1.0f - t) * s0[u] + t * s1[u];
      const int32_t in = finiteMask(b);
      dr[u] = pick(in, std::abs(ar[u] - b), 0.0f);
      kr[u] = pick(in, 1.0f, 0.0f);
      outside |= ~in;
    }
    return outside != 0 ? Outside::Pixels : Outside::None; // a non-finite target pixel
  }
  bool pixelsOut = false;
  for (int u = 0; u < cols; ++u) {
    const float y = base + (pr[u] + r);
    float b = NAN;
    if (y >= 0.0f && y <= maxY) {
      const int y0 = static_cast<int>(y);
      const float t = y - static_cast<float>(y0);
      const int y1 = std::min(y0 + 1, rows - 1);
      b = (1.0f - t) * tgt.ptr<float>(y0)[u] + t * tgt.ptr<float>(y1)[u];
    }
    const bool in = std::isfinite(b);
    d[u] = in ? std::abs(a[u] - b) : 0.0f;
    k[u] = in ? 1.0f : 0.0f;
    pixelsOut |= !in;
  }
  return pixelsOut ? Outside::Pixels : Outside::None;
}

// The whole image: Pixels if any row has such pixels, else WholeRows if any row is out, else None.
template <class PredRow>
Outside absDiffV(const cv::Mat &ref, const cv::Mat &tgt, float shift, float r, PredRow pred, cv::Mat &diff,
                 cv::Mat &ok) {
  bool rowsOut = false, pixelsOut = false;
  for (int v = 0; v < ref.rows; ++v) {
    const Outside row = absDiffRow(ref, tgt, shift, r, pred(v), v, diff.ptr<float>(v), ok.ptr<float>(v));
    rowsOut |= row == Outside::WholeRows;
    pixelsOut |= row == Outside::Pixels;
  }
  return pixelsOut ? Outside::Pixels : rowsOut ? Outside::WholeRows : Outside::None;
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
ICI_SIMD_CLONES void PairMatcher::searchRow(int c, int v, const float *const *cp, int nOff, int cols, int lo,
                            const cv::Mat &prediction) {
  const auto minDistinct = static_cast<float>(params_.minDistinctiveness);
  const auto distinctRange = static_cast<float>(params_.distinctivenessRange);
  rowBest_.resize(static_cast<size_t>(cols));
  rowMin_.resize(static_cast<size_t>(cols));
  rowSecond_.resize(static_cast<size_t>(cols));
  int *bestOf = rowBest_.data();
  float *c1Of = rowMin_.data();
  float *c2Of = rowSecond_.data();
  float *dp = disp_[c].ptr<float>(v);
  float *qp = conf_[c].ptr<float>(v);
  const float *pp = prediction.empty() ? nullptr : prediction.ptr<float>(v);
  // Offset by offset over the whole row, so that the comparisons vectorise.
  std::copy_n(cp[0], cols, c1Of);
  std::fill_n(bestOf, cols, 0);
  for (int o = 1; o < nOff; ++o) argminStep(c1Of, bestOf, cp[o], cols, o);
  std::fill_n(c2Of, cols, std::numeric_limits<float>::infinity());
  for (int o = 0; o < nOff; ++o) secondStep(c2Of, bestOf, cp[o], cols, o);
  for (int u = 0; u < cols; ++u) {
    const int best = bestOf[u];
    const float c1 = c1Of[u];
    const float c2 = c2Of[u];
    float sub = 0.0f;
    float edge = 1.0f;
    if (best > 0 && best < nOff - 1) {
      const float cm = cp[best - 1][u];
      const float cq = cp[best + 1][u];
      const float den = cm - 2.0f * c1 + cq;
      if (den > 1e-12f) sub = std::clamp(0.5f * (cm - cq) / den, -0.5f, 0.5f);
    } else {
      edge = 0.0f; // the minimum sits on the border of the search range: the truth may lie outside
    }
    const float distinct = std::isfinite(c2) ? (c2 - c1) / std::max(c2, 1e-9f) : 0.5f;
    dp[u] = (pp ? pp[u] : 0.0f) + static_cast<float>(lo + best) + sub;
    qp[u] = edge * std::clamp((distinct - minDistinct) / distinctRange, 0.0f, 1.0f);
  }
}

// The reference integer search: every offset's cost image of every channel is kept (nCh · nOff images).
ICI_SIMD_CLONES void PairMatcher::searchVolume(const cv::Mat &ref, const cv::Mat &tgt, float shift,
                                               const cv::Mat &prediction, int lo, int nOff) {
  const int rows = ref.rows;
  const int cols = ref.cols;
  const int nCh = static_cast<int>(params_.windows.size());
  const bool havePred = !prediction.empty();
  costs_.resize(nCh);
  for (auto &c : costs_) { // grow only: the cascade root searches more offsets than the rest
    if (c.size() < static_cast<size_t>(nOff)) c.resize(static_cast<size_t>(nOff));
  }
  absDiff_.create(ref.size(), CV_32F);
  valid_.create(ref.size(), CV_32F);
  for (int o = 0; o < nOff; ++o) {
    const float r = static_cast<float>(lo + o);
    // Offsets are relative to the per-pixel prediction, when there is one.
    const Outside outside =
        havePred ? absDiffV(ref, tgt, shift, r, [&](int v) { return prediction.ptr<float>(v); }, absDiff_, valid_)
                 : absDiffV(ref, tgt, shift, r, [](int) { return static_cast<const float *>(nullptr); }, absDiff_,
                            valid_);
    if (outside == Outside::WholeRows) {
      rowOn_.resize(static_cast<size_t>(rows));
      for (int v = 0; v < rows; ++v) rowOn_[static_cast<size_t>(v)] = valid_.ptr<float>(v)[0] > 0;
    }
    // Mean absolute difference over the valid part of each window: a window that reaches past the
    // target's border must not prefer the offsets that push fewer of its pixels outside.
    for (int c = 0; c < nCh; ++c) {
      filter_.boxMean(absDiff_, costs_[c][o], params_.windows[c]);
      if (outside == Outside::None) continue;
      if (outside == Outside::WholeRows) {
        // Whole rows outside (no prediction: the offset pushes the frame's first or last rows past the
        // target): the valid fraction is one number per row, the same boxMean of the row mask gives.
        // Rows whose window is all valid divide by exactly 1 and are left as they are.
        filter_.rowMaskMean(rowOn_, params_.windows[c], rowMean_);
        for (int v = 0; v < rows; ++v) {
          float *cp = costs_[c][o].ptr<float>(v);
          const float n = rowMean_[static_cast<size_t>(v)];
          if (!rowOn_[static_cast<size_t>(v)] || !(n > 0.25f)) {
            std::fill_n(cp, cols, kInvalidCost);
          } else if (n != 1.0f) {
            for (int u = 0; u < cols; ++u) cp[u] = cp[u] / n;
          }
        }
        continue;
      }
      filter_.boxMean(valid_, box_, params_.windows[c]);
      for (int v = 0; v < rows; ++v) {
        float *__restrict cp = costs_[c][o].ptr<float>(v);
        const float *__restrict n = box_.ptr<float>(v);
        const float *__restrict ok = valid_.ptr<float>(v);
        for (int u = 0; u < cols; ++u) { // n > 0.25 where it is used: the std::max changes nothing there
          cp[u] = pick(maskOf((ok[u] > 0) & (n[u] > 0.25f)), cp[u] / std::max(n[u], 0.25f), kInvalidCost);
        }
      }
    }
    // Shiftable windows: each pixel takes the best of the windows that contain it, not only the one
    // centred on it, so a window straddling a height discontinuity does not drag the pixels on the
    // far side to the near side's disparity ("foreground fattening"). A min filter over the window
    // of the centred costs is exactly that.
    if (params_.shiftableWindows) {
      for (int c = 0; c < nCh; ++c) {
        const int side = params_.windows[c];
        if (side < 5) continue;
        const int reach = side / 2 + 1; // odd kernel of window centres around the pixel (half the window)
        filter_.minFilter(costs_[c][o], reach);
      }
    }
  }

  for (int c = 0; c < nCh; ++c) {
    costRows_.resize(static_cast<size_t>(nOff)); // capacity kept between calls
    for (int v = 0; v < rows; ++v) {
      for (int o = 0; o < nOff; ++o) costRows_[static_cast<size_t>(o)] = costs_[c][o].ptr<float>(v);
      searchRow(c, v, costRows_.data(), nOff, cols, lo, prediction);
    }
  }
}

// The streamed integer search: the same arithmetic as searchVolume, in the same order per value, so the
// result is the same bit for bit (test Matcher.TheStreamedSearchEqualsTheCostVolume), with row rings in
// place of the cost images. Per offset, a ring of difference and validity rows; per channel and offset
// (a CostStream), the window filters' state: a ring of horizontal sums, the vertical running sums, and
// a ring of cost rows after the horizontal pass of the shiftable-window minimum. Blocks of kBlock
// output rows go through every stream in turn, so each stream's rings stay in cache while it works.
//   - boxMean's vertical running sum is carried from row to row, exactly as over the whole image;
//   - the valid fraction of a window is a count of whole pixels, exact in any order, so it is counted
//     only for rows whose window holds a pixel without a partner (elsewhere it is exactly 1, and the
//     division by it changes nothing, as in searchVolume's shortcuts).
ICI_SIMD_CLONES void PairMatcher::searchStreamed(const cv::Mat &ref, const cv::Mat &tgt, float shift,
                                                 const cv::Mat &prediction, int lo, int nOff) {
  constexpr int kBlock = 8;
  const int rows = ref.rows;
  const int cols = ref.cols;
  const int nCh = static_cast<int>(params_.windows.size());
  const bool havePred = !prediction.empty();
  int rMax = 0, kMax = 1;
  for (const int side : params_.windows) {
    rMax = std::max(rMax, side / 2);
    kMax = std::max(kMax, side / 2 + 1);
  }
  // Ring sizes: a stream looks ahead by at most its window's half plus the minimum's span (and a batch of
  // four rows of horizontal sums) and looks back as far; the rings cover both with room to spare. Every
  // read checks that its row is still in its ring.
  // Buffers only grow: the cascade root searches more offsets than the rest, and the per-frame path must
  // not allocate once warm (test SteadyState.PerFramePathAllocatesNothing).
  const int ringA = 2 * (rMax + kMax) + 2 * kBlock + 16;
  if (diffRing_.rows < nOff * ringA || diffRing_.cols != cols) {
    diffRing_.create(nOff * ringA, cols, CV_32F);
    okRing_.create(nOff * ringA, cols, CV_32F);
  }
  rowBad_.assign(static_cast<size_t>(nOff * ringA), 0);
  diffNext_.assign(static_cast<size_t>(nOff), 0);
  colReflect_.resize(static_cast<size_t>(cols + 2 * rMax + 2));
  for (int i = -rMax - 1; i <= cols + rMax; ++i)
    colReflect_[static_cast<size_t>(i + rMax + 1)] = reflectIndex(i, cols);
  const int *colAt = colReflect_.data() + rMax + 1;
  if (streams_.size() < static_cast<size_t>(nCh * nOff)) streams_.resize(static_cast<size_t>(nCh * nOff));
  for (int c = 0; c < nCh; ++c) {
    const int side = params_.windows[c];
    const int k = params_.shiftableWindows && side >= 5 ? side / 2 + 1 : 1;
    for (int o = 0; o < nOff; ++o) {
      CostStream &st = streams_[static_cast<size_t>(c * nOff + o)];
      st.r = side / 2;
      st.k = k;
      // The same ring sizes for every stream, so a stream's rings fit whichever channel it serves next.
      st.ringH = 2 * rMax + 8;
      st.ringK = kMax + kBlock + 2;
      st.colSum.resize(static_cast<size_t>(cols));
      st.h.create(st.ringH, cols, CV_32F);
      st.cost.create(st.ringK, cols, CV_32F);
      st.hNext = st.cNext = 0;
    }
  }
  rowCost_.resize(static_cast<size_t>(cols));
  count_.resize(static_cast<size_t>(cols));
  if (finalRows_.rows < nCh * nOff * kBlock || finalRows_.cols != cols)
    finalRows_.create(nCh * nOff * kBlock, cols, CV_32F);
  finalAt_.resize(static_cast<size_t>(nCh * nOff * kBlock));

  auto ringRow = [](int next, int ring, int t) {
    CV_Assert(t < next && t >= next - ring); // the row was made and is still in its ring
    return t % ring;
  };
  auto diffRow = [&](int o, int t) { return diffRing_.ptr<float>(o * ringA + ringRow(diffNext_[o], ringA, t)); };
  auto okRow = [&](int o, int t) { return okRing_.ptr<float>(o * ringA + ringRow(diffNext_[o], ringA, t)); };
  auto bad = [&](int o, int t) { return rowBad_[static_cast<size_t>(o * ringA + ringRow(diffNext_[o], ringA, t))]; };
  // Difference and validity rows of offset o up to row t.
  auto ensureDiff = [&](int o, int t) {
    const float r = static_cast<float>(lo + o);
    for (int &next = diffNext_[static_cast<size_t>(o)]; next <= t; ++next) {
      const int at = o * ringA + next % ringA;
      const Outside out = absDiffRow(ref, tgt, shift, r, havePred ? prediction.ptr<float>(next) : nullptr, next,
                                     diffRing_.ptr<float>(at), okRing_.ptr<float>(at));
      rowBad_[static_cast<size_t>(at)] = out != Outside::None;
    }
  };
  // Horizontal sums of stream (c, o) up to row t, four rows at a time (WindowFilter::rowSums).
  auto ensureH = [&](CostStream &st, int o, int t) {
    while (st.hNext <= t) {
      const int n = std::min(4, rows - st.hNext);
      ensureDiff(o, st.hNext + n - 1);
      const float *src[4];
      float *dst[4];
      for (int j = 0; j < n; ++j) {
        src[j] = diffRow(o, st.hNext + j);
        dst[j] = st.h.ptr<float>((st.hNext + j) % st.ringH);
      }
      filter_.rowSums(src, dst, n, cols, st.r);
      st.hNext += n;
    }
  };
  auto hRow = [](const CostStream &st, int t) { return st.h.ptr<float>(t % st.ringH); };
  // Cost rows of stream (c, o) up to row t: boxMean's vertical pass, the valid-fraction normalisation,
  // then the horizontal pass of the shiftable-window minimum.
  auto ensureCost = [&](CostStream &st, int o, int t) {
    const int r = st.r;
    const int side = 2 * r + 1;
    const double norm = 1.0 / (static_cast<double>(side) * side); // as boxMean
    double *colSum = st.colSum.data();
    float *cr = rowCost_.data();
    while (st.cNext <= t) {
      const int v = st.cNext;
      ensureH(st, o, std::min(v + r, rows - 1));
      if (v == 0) {
        std::fill_n(colSum, cols, 0.0);
        for (int i = -r; i <= r; ++i) {
          const int row = reflectIndex(i, rows);
          ringRow(st.hNext, st.ringH, row);
          const float *h = hRow(st, row);
          for (int u = 0; u < cols; ++u) colSum[u] += h[u];
        }
        WindowFilter::columnMean(colSum, nullptr, nullptr, cr, cols, norm);
      } else {
        const int addAt = reflectIndex(v + r, rows), subAt = reflectIndex(v - r - 1, rows);
        ringRow(st.hNext, st.ringH, addAt);
        ringRow(st.hNext, st.ringH, subAt);
        WindowFilter::columnMean(colSum, hRow(st, addAt), hRow(st, subAt), cr, cols, norm);
      }
      // Mean over the valid part of the window (see searchVolume).
      bool anyBad = false;
      for (int i = -r; i <= r && !anyBad; ++i) anyBad = bad(o, reflectIndex(v + i, rows)) != 0;
      if (anyBad) {
        int *cnt = count_.data();
        std::fill_n(cnt, cols, 0);
        for (int i = -r; i <= r; ++i) {
          const int row = reflectIndex(v + i, rows);
          if (!bad(o, row)) {
            for (int u = 0; u < cols; ++u) cnt[u] += side;
            continue;
          }
          const float *ok = okRow(o, row);
          int sum = 0;
          for (int j = -r; j <= r; ++j) sum += ok[colAt[j]] > 0 ? 1 : 0;
          cnt[0] += sum;
          for (int u = 1; u < cols; ++u) {
            sum += (ok[colAt[u + r]] > 0 ? 1 : 0) - (ok[colAt[u - r - 1]] > 0 ? 1 : 0);
            cnt[u] += sum;
          }
        }
        const float *ok = okRow(o, v);
        for (int u = 0; u < cols; ++u) {
          const float n = static_cast<float>(static_cast<double>(cnt[u]) * norm);
          cr[u] = pick(maskOf((ok[u] > 0) & (n > 0.25f)), cr[u] / std::max(n, 0.25f), kInvalidCost);
        }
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
    if (st.k == 1) return costRow(v);
    std::copy_n(costRow(first), cols, out);
    for (int i = first + 1; i <= last; ++i) WindowFilter::columnMin(out, costRow(i), cols);
    return out;
  };

  for (int v0 = 0; v0 < rows; v0 += kBlock) {
    const int nb = std::min(kBlock, rows - v0);
    for (int c = 0; c < nCh; ++c)
      for (int o = 0; o < nOff; ++o) {
        CostStream &st = streams_[static_cast<size_t>(c * nOff + o)];
        for (int b = 0; b < nb; ++b) {
          const size_t at = static_cast<size_t>((c * nOff + o) * kBlock + b);
          finalAt_[at] = finalRow(st, o, v0 + b, finalRows_.ptr<float>(static_cast<int>(at)));
        }
      }
    costRows_.resize(static_cast<size_t>(nOff));
    for (int c = 0; c < nCh; ++c)
      for (int b = 0; b < nb; ++b) {
        for (int o = 0; o < nOff; ++o)
          costRows_[static_cast<size_t>(o)] = finalAt_[static_cast<size_t>((c * nOff + o) * kBlock + b)];
        searchRow(c, v0 + b, costRows_.data(), nOff, cols, lo, prediction);
      }
  }
}

ICI_SIMD_CLONES void PairMatcher::match(const cv::Mat &ref, const cv::Mat &refGradV, const cv::Mat &tgt, double shiftPx,
                        const cv::Mat &prediction, int lo, int hi, PairEstimate &out) {
  CV_Assert(ref.type() == CV_32F && tgt.type() == CV_32F && ref.size() == tgt.size());
  CV_Assert(hi >= lo);
  const int rows = ref.rows;
  const int cols = ref.cols;
  const int nOff = hi - lo + 1;
  const int nCh = static_cast<int>(params_.windows.size());
  const float shift = static_cast<float>(shiftPx);

  // 1. Integer search: per channel and offset, the window mean of the absolute difference, then per pixel
  // the best offset and a parabola through its neighbours. Streamed row by row (no cost volume in
  // memory) unless the image is too small for that or the reference is asked for (useCostVolume).
  disp_.resize(nCh);
  conf_.resize(nCh);
  for (int c = 0; c < nCh; ++c) {
    disp_[c].create(ref.size(), CV_32F);
    conf_[c].create(ref.size(), CV_32F);
  }
  int rMax = 0;
  for (const int side : params_.windows) rMax = std::max(rMax, side / 2);
  if (costVolume_ || rows <= 2 * rMax + 2)
    searchVolume(ref, tgt, shift, prediction, lo, nOff);
  else
    searchStreamed(ref, tgt, shift, prediction, lo, nOff);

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
