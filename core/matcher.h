#pragma once
// Two-view matching along v between frames of one light (DESIGN §4.2). Thread-bound: one PairMatcher per
// worker; it keeps scratch buffers sized at the first call so later calls of the same size do not allocate.

#include <cstdint>
#include <vector>

#include <opencv2/core.hpp>

#include "core/box_filter.h"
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

  // ref, tgt: CV_32F images of the same size; refGradV: ∂ref/∂v (CV_32F, see gradientV).
  // shiftPx: known transport shift ΔT/p between the frames (target = reference + shift along v).
  // prediction: CV_32F predicted d per reference pixel, or empty for 0.
  // Integer search offsets [lo, hi] relative to the prediction.
  void match(const cv::Mat &ref, const cv::Mat &refGradV, const cv::Mat &tgt, double shiftPx,
             const cv::Mat &prediction, int lo, int hi, PairEstimate &out);

  // Noise standard deviation (image units) estimated from the residuals of the last match.
  [[nodiscard]] double lastNoiseSigma() const { return noiseSigma_; }

  // The integer search streams rows through the window filters and keeps no cost image (the default).
  // On: it keeps every offset's cost image of every channel instead, the plain reference that the
  // streamed search equals bit for bit. Images too small to stream use that path anyway.
  void useCostVolume(bool on) { costVolume_ = on; }

private:
  // One channel and offset of the streamed integer search: its window filters' state.
  struct CostStream {
    int r = 0, k = 1;          // window half side; span of the shiftable-window minimum (1 = none)
    int ringH = 0, ringK = 0;  // rows in the two rings
    std::vector<double> colSum; // boxMean's vertical running sums
    cv::Mat h;                 // ring of horizontal sums (row t at t % ringH)
    cv::Mat cost;              // ring of cost rows after the minimum's horizontal pass (t % ringK)
    int hNext = 0, cNext = 0;  // next row of each
  };
  void searchVolume(const cv::Mat &ref, const cv::Mat &tgt, float shift, const cv::Mat &prediction, int lo,
                    int nOff);
  void searchStreamed(const cv::Mat &ref, const cv::Mat &tgt, float shift, const cv::Mat &prediction, int lo,
                      int nOff);
  void searchRow(int c, int v, const float *const *cp, int nOff, int cols, int lo, const cv::Mat &prediction);

  bool costVolume_ = false;
  std::vector<CostStream> streams_;           // [channel · nOff + offset]
  cv::Mat diffRing_, okRing_;                 // per offset, a ring of difference and validity rows
  std::vector<uint8_t> rowBad_;               // ... and whether the row has pixels without a partner
  std::vector<int> diffNext_;                 // ... next row of each offset's ring
  std::vector<int> colReflect_;               // reflected column indices
  std::vector<float> rowCost_;                // one cost row before the minimum
  std::vector<int> count_;                    // valid pixels per window, one row
  cv::Mat finalRows_;                         // final cost rows of one block, every channel and offset
  std::vector<const float *> finalAt_;        // ... and where each is (a ring row or finalRows_)

  MatchParams params_;
  double noiseSigma_ = 0.0;
  // Scratch, reused between calls.
  cv::Mat warped_, absDiff_, valid_, err_, prod_, box_, g2_, e2_, fused_;
  std::vector<cv::Mat> hess_, resid_;
  std::vector<float> sample_;
  std::vector<std::vector<cv::Mat>> costs_; // [channel][offset]
  std::vector<cv::Mat> disp_, conf_;
  std::vector<const float *> costRows_;
  std::vector<int> rowBest_;                  // integer search, per column of one row: best offset,
  std::vector<float> rowMin_, rowSecond_;     // its cost, and the best cost away from it
  std::vector<uint8_t> rowOn_;                // integer search: rows of the target inside the frame
  std::vector<float> rowMean_;                // and their windowed fraction
  std::vector<std::ptrdiff_t> neighbourStep_; // refinement: index step to each shiftable-window neighbour
  std::vector<float *> dispAt_;               // per channel: the planes above by element index
  std::vector<const float *> confAt_, hessAt_, residAt_;
  std::vector<float> areaOf_;                 // per channel: window area (pixels)
  WindowFilter filter_;
};

// ∂I/∂v by central differences (one-sided at the borders), CV_32F.
void gradientV(const cv::Mat &image, cv::Mat &grad);

} // namespace ici
