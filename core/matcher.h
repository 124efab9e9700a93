#pragma once
// Two-view matching along v between frames of one light (DESIGN §4.2). Thread-bound: one PairMatcher per
// worker; it keeps scratch buffers sized at the first call so later calls of the same size do not allocate.
// It owns them (matcher.cpp's State) and moves, never copies; a moved-from PairMatcher may only be
// destroyed or assigned to. The row kernels are core/matcher_kernels.h's.

#include <memory>

#include <opencv2/core.hpp>

#include "core/recon_params.h"

namespace ici {

// Result of matching a reference frame against a target frame: per pixel of the reference.
struct PairEstimate {
  cv::Mat disparity;  // CV_32F, px: total residual disparity d (target row = v + shift + d); NaN invalid
  cv::Mat confidence; // CV_32F in [0, 1]: distinctiveness · residual plausibility · channel agreement
  cv::Mat sigmaPx;    // CV_32F, px: predicted standard deviation of d (Lucas–Kanade Hessian and noise)
};

class PairMatcher {
public:
  explicit PairMatcher(const MatchParams &params);
  ~PairMatcher();
  PairMatcher(PairMatcher &&) noexcept;
  PairMatcher &operator=(PairMatcher &&) noexcept;

  // ref, tgt: CV_32F images of the same size; refGradV: ∂ref/∂v (CV_32F, see gradientV).
  // shiftPx: known transport shift ΔT/p between the frames (target = reference + shift along v).
  // prediction: CV_32F predicted d per reference pixel, or empty for 0.
  // Integer search offsets [lo, hi] relative to the prediction.
  void match(const cv::Mat &ref, const cv::Mat &refGradV, const cv::Mat &tgt, double shiftPx,
             const cv::Mat &prediction, int lo, int hi, PairEstimate &out);

  // Step 1 of match alone, the part that cv::StereoBM also does: per window channel, the integer search
  // (window mean of the absolute difference, the best offset, a parabola through it and its neighbours)
  // and its distinctiveness; searchDisparity(c) is then channel c's disparity (px, as PairEstimate's).
  // With a prediction the offsets are relative to it rounded to whole pixels.
  void search(const cv::Mat &ref, const cv::Mat &tgt, double shiftPx, const cv::Mat &prediction, int lo, int hi);
  [[nodiscard]] const cv::Mat &searchDisparity(int c) const;
  // ... and its confidence: the distinctiveness ramp (match.min_distinctiveness, distinctiveness_range), 0 where
  // the best offset lies on the border of the searched range.
  [[nodiscard]] const cv::Mat &searchConfidence(int c) const;

  // Noise standard deviation (image units) estimated from the residuals of the last match.
  [[nodiscard]] double lastNoiseSigma() const;

  // The integer search streams rows through the window filters and keeps no cost image (the default).
  // On: it keeps every offset's key image of every channel instead, each window summed and each minimum
  // taken pixel by pixel, every column decided by the scalar code: the plain reference that the streamed
  // search equals bit for bit (it is slow). Images too small to stream use it anyway.
  void useCostVolume(bool on);

  // The streamed search in n row bands side by side (cv::parallel_for_, so at most cv::getNumThreads()
  // at once; each band at least 32 rows), for a caller with cores to spare: the daemon's matcher threads
  // already keep every core busy and leave it at 1, the default (in the calling thread). The result does
  // not depend on n, bit for bit.
  void setSearchBands(int n);

private:
  struct State; // matcher.cpp: the scratch buffers and the steps of match over them
  std::unique_ptr<State> s_;
};

// ∂I/∂v by central differences (one-sided at the borders), CV_32F.
void gradientV(const cv::Mat &image, cv::Mat &grad);

} // namespace ici
