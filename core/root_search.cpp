#include "core/root_search.h"

#include <algorithm>
#include <cmath>

#include <opencv2/imgproc.hpp>

namespace ici {
namespace {

// A coarse disparity is trusted when the channels' mean confidence reaches this (distinctiveness well
// past the ramp: a false minimum on weak texture rarely gets there), the channels agree within
// kAgreeCoarsePx, and kMinNeighbours of its 3 × 3 neighbourhood (itself included) are trusted and within
// kNeighbourCoarsePx of it: a real surface out of the fine window is a region, a false minimum is not.
constexpr float kMinConfidence = 0.5f;
constexpr float kAgreeCoarsePx = 0.5f;
constexpr float kNeighbourCoarsePx = 1.0f;
constexpr int kMinNeighbours = 5;
constexpr int kMaxFactor = 8;

} // namespace

RootSearch planRootSearch(double dLo, double dHi, double searchPx) {
  RootSearch p;
  const double width = dHi - dLo;
  // The narrow root: a range within ±(search_px + 1) (±search_px at a pair's own shift, which jitter
  // moves) is searched at full resolution, every offset, as it always was.
  if (dLo >= -(searchPx + 1.0) && dHi <= searchPx + 1.0) {
    p.lo = static_cast<int>(std::floor(dLo)) - 1;
    p.hi = static_cast<int>(std::ceil(dHi)) + 1;
    return p;
  }
  const int r = static_cast<int>(std::ceil(searchPx)) + 1;
  p.lo = -r;
  p.hi = r;
  // The coarse level: the smallest power of two that leaves at most 4·search_px coarse pixels of range.
  p.factor = 2;
  while (p.factor < kMaxFactor && width / p.factor > 4.0 * searchPx) p.factor *= 2;
  p.coarseLo = static_cast<int>(std::floor(dLo / p.factor)) - 1;
  p.coarseHi = static_cast<int>(std::ceil(dHi / p.factor)) + 1;
  // Where the coarse level finds nothing the fine window sits on the height-0 plane, or as near to it as
  // the range allows.
  p.centre = std::clamp(0.0, dLo + searchPx, dHi - searchPx);
  return p;
}

namespace {

// The mean of each f × f block of src (its size a multiple of f) into dst, NaN where a block holds one (as
// cv::resize's INTER_AREA with a whole factor, which allocates its tables on every call: the per-frame path
// allocates nothing, tests/unit/test_steady_state.cpp).
void blockMean(const cv::Mat &src, int f, cv::Mat &dst) {
  const int cw = src.cols / f, ch = src.rows / f;
  dst.create(ch, cw, CV_32F);
  const float inv = 1.0f / static_cast<float>(f * f);
  for (int v = 0; v < ch; ++v) {
    float *out = dst.ptr<float>(v);
    std::fill(out, out + cw, 0.0f);
    for (int k = 0; k < f; ++k) {
      const float *in = src.ptr<float>(v * f + k);
      for (int u = 0; u < cw; ++u) {
        float sum = 0.0f;
        for (int j = 0; j < f; ++j) sum += in[u * f + j];
        out[u] += sum;
      }
    }
    for (int u = 0; u < cw; ++u) out[u] *= inv;
  }
}

} // namespace

CoarseRoot::CoarseRoot(const MatchParams &params) : params_(params), matcher_(params) {}

int CoarseRoot::predict(const cv::Mat &ref, const cv::Mat &tgt, double shiftPx, const RootSearch &plan, cv::Mat &pred) {
  CV_Assert(plan.factor > 1 && ref.type() == CV_32F && tgt.type() == CV_32F && ref.size() == tgt.size());
  const int f = plan.factor;
  const int cw = ref.cols / f, ch = ref.rows / f;
  const auto centre = static_cast<float>(plan.centre);
  int rMax = 0;
  for (const int side : params_.windows) rMax = std::max(rMax, side / 2);
  if (ch < 2 * rMax + 3 || cw < 2 * rMax + 3) { // too small for a coarse level: the fine window alone
    pred = cv::Mat();
    if (centre != 0.0f) {
      predBuf_.create(ref.size(), CV_32F);
      predBuf_ = cv::Scalar(centre);
      pred = predBuf_;
    }
    return 0;
  }
  // Block means (INTER_AREA with a whole factor): coarse pixel (uc, vc) is the mean of full pixels
  // [f·uc, f·uc + f) × [f·vc, f·vc + f), centred at f·vc + (f − 1)/2; a target row v + s + d is coarse row
  // vc + (s + d)/f, so the coarse shift and disparities are the full ones ÷ f. A block with an
  // unconverted (NaN) pixel is NaN: no partner.
  const cv::Rect crop(0, 0, cw * f, ch * f);
  blockMean(ref(crop), f, refS_);
  blockMean(tgt(crop), f, tgtS_);
  matcher_.search(refS_, tgtS_, shiftPx / f, cv::Mat(), plan.coarseLo, plan.coarseHi);

  // Channel fusion (confidence-weighted) and the trust rules above; disp_ holds trusted coarse
  // disparities (coarse px), NaN elsewhere.
  const int nCh = static_cast<int>(params_.windows.size());
  disp_.create(ch, cw, CV_32F);
  const float window = static_cast<float>(params_.searchPx) / static_cast<float>(f);
  for (int v = 0; v < ch; ++v) {
    float *out = disp_.ptr<float>(v);
    for (int u = 0; u < cw; ++u) {
      float sq = 0.0f, sqd = 0.0f;
      int used = 0;
      for (int c = 0; c < nCh; ++c) {
        const float d = matcher_.searchDisparity(c).at<float>(v, u);
        const float q = matcher_.searchConfidence(c).at<float>(v, u);
        if (!std::isfinite(d) || !(q > 0.0f)) continue;
        sq += q;
        sqd += q * d;
        ++used;
      }
      out[u] = NAN;
      if (used < std::min(nCh, 2) || sq < kMinConfidence * static_cast<float>(nCh)) continue;
      const float d = sqd / sq;
      bool agree = true;
      for (int c = 0; c < nCh; ++c) {
        const float dc = matcher_.searchDisparity(c).at<float>(v, u);
        const float q = matcher_.searchConfidence(c).at<float>(v, u);
        if (std::isfinite(dc) && q > 0.0f && std::abs(dc - d) > kAgreeCoarsePx) agree = false;
      }
      // Only what the fine window around the centre would not reach needs the coarse level.
      if (agree && std::abs(d - centre / static_cast<float>(f)) >= window) out[u] = d;
    }
  }
  accepted_.create(ch, cw, CV_32F);
  int coarseAccepted = 0;
  for (int v = 0; v < ch; ++v) {
    float *out = accepted_.ptr<float>(v);
    for (int u = 0; u < cw; ++u) {
      const float d = disp_.at<float>(v, u);
      out[u] = NAN;
      if (!std::isfinite(d)) continue;
      int n = 0;
      for (int dv = -1; dv <= 1; ++dv) {
        for (int du = -1; du <= 1; ++du) {
          const int vv = v + dv, uu = u + du;
          if (vv < 0 || vv >= ch || uu < 0 || uu >= cw) continue;
          const float e = disp_.at<float>(vv, uu);
          if (std::isfinite(e) && std::abs(e - d) <= kNeighbourCoarsePx) ++n;
        }
      }
      if (n >= kMinNeighbours) {
        out[u] = d * static_cast<float>(f);
        ++coarseAccepted;
      }
    }
  }
  if (coarseAccepted == 0 && centre == 0.0f) {
    pred = cv::Mat(); // no prediction; predBuf_ keeps its memory for the next pair
    return 0;
  }
  // Nearest-neighbour upsampling: each full pixel takes its block's coarse disparity; the rows and
  // columns past the last whole block take the last block's.
  predBuf_.create(ref.size(), CV_32F);
  pred = predBuf_;
  int taken = 0;
  for (int v = 0; v < ref.rows; ++v) {
    const float *a = accepted_.ptr<float>(std::min(v / f, ch - 1));
    float *p = pred.ptr<float>(v);
    for (int u = 0; u < ref.cols; ++u) {
      const float d = a[std::min(u / f, cw - 1)];
      const bool ok = std::isfinite(d);
      p[u] = ok ? d : centre;
      taken += ok ? 1 : 0;
    }
  }
  return taken;
}

} // namespace ici
