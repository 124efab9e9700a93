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

  // Step 1 of match alone, the part that cv::StereoBM also does: per window channel, the integer search
  // (window mean of the absolute difference, the best offset, a parabola through it and its neighbours)
  // and its distinctiveness; searchDisparity(c) is then channel c's disparity (px, as PairEstimate's).
  // With a prediction the offsets are relative to it rounded to whole pixels.
  void search(const cv::Mat &ref, const cv::Mat &tgt, double shiftPx, const cv::Mat &prediction, int lo, int hi);
  [[nodiscard]] const cv::Mat &searchDisparity(int c) const { return disp_[static_cast<size_t>(c)]; }

  // Noise standard deviation (image units) estimated from the residuals of the last match.
  [[nodiscard]] double lastNoiseSigma() const { return noiseSigma_; }

  // The integer search streams rows through the window filters and keeps no cost image (the default).
  // On: it keeps every offset's key image of every channel instead, each window summed and each minimum
  // taken pixel by pixel, every column decided by the scalar code: the plain reference that the streamed
  // search equals bit for bit (it is slow). Images too small to stream use it anyway.
  void useCostVolume(bool on) { costVolume_ = on; }

  // The streamed search in n row bands side by side (cv::parallel_for_, so at most cv::getNumThreads()
  // at once; each band at least 32 rows), for a caller with cores to spare: the daemon's matcher threads
  // already keep every core busy and leave it at 1, the default (in the calling thread). The result does
  // not depend on n, bit for bit.
  void setSearchBands(int n) { searchBands_ = std::max(1, n); }

private:
  // One channel and offset of the streamed integer search: its window filters' state.
  struct CostStream {
    int r = 0, k = 1;               // window half side; span of the shiftable-window minimum (1 = none)
    int ringK = 0;                  // rows in the ring of key rows (a power of two)
    std::vector<uint16_t> col16;    // vertical window sums of the difference, one padded row (matcher.cpp's
    std::vector<uint32_t> col32;    // paddedRow; its first r border columns reflected), 16 bits where they
                                    // cannot overflow
    cv::Mat cost;                   // ring of key rows after the minimum's horizontal pass (t & (ringK − 1))
    int cFirst = 0, cNext = 0;      // first key row of the band; next key row
  };
  // One row band's state of the streamed search (its streams, rings and row buffers).
  struct SearchBand {
    std::vector<CostStream> streams;          // [channel · nOff + offset]
    cv::Mat diffRing, okRing;                 // per offset, a ring of difference and validity rows
    std::vector<uint8_t> rowMissing;          // per offset and row: how many pixels lack a partner
    std::vector<int> diffNext;                // ... next row of each offset's ring
    cv::Mat rowKey;                           // one key row before the minimum (padded)
    std::vector<uint16_t> part16;             // partial horizontal sums of one row (windowRow9)
    std::vector<uint32_t> part32;
    std::vector<int> count;                   // valid pixels per window, one row
    cv::Mat finalRows;                        // final key rows of one block, every channel and offset
    std::vector<const uint16_t *> finalAt16;  // ... and where each is (a ring row or finalRows)
    std::vector<const uint32_t *> finalAt32;
    std::vector<const uint16_t *> costRows16; // the final key rows of one row, per offset
    std::vector<const uint32_t *> costRows32;
  };
  // The integer search's inputs in fixed point (quantize): the reference and the target already
  // interpolated at the shift's fraction, so that every integer offset is a whole-row shift of it.
  void quantize(const cv::Mat &ref, const cv::Mat &tgt, float shift, const cv::Mat &prediction);
  // One row of quantized absolute differences of the reference row v against the target at offset r
  // (relative to the rounded prediction, if any), with its validity; returns how many pixels lack a
  // partner: none, some or all of them (RowMissing in matcher.cpp).
  uint8_t diffRow(int v, int r, bool havePred, uint16_t *d, uint8_t *ok) const;
  template <class Sum> void searchDirect(int lo, int nOff, bool havePred);
  template <class Sum> void searchStreamed(int lo, int nOff, bool havePred);
  // Output rows [vBegin, vEnd) of the streamed search, with one band's state.
  template <class Sum> void searchBand(SearchBand &band, int lo, int nOff, bool havePred, int vBegin, int vEnd);
  // scalar: every column by the one-pixel code (the reference), else most of them in vector registers.
  template <class Key>
  void searchRow(int c, int v, const Key *const *cp, int nOff, int cols, int lo, bool havePred, bool scalar);
  template <class Key>
  static std::vector<const Key *> &rowPointers(std::vector<const uint16_t *> &a, std::vector<const uint32_t *> &b) {
    if constexpr (sizeof(Key) == 2)
      return a;
    else
      return b;
  }

  bool costVolume_ = false;
  // Fixed point: normalised intensity · qScale_ (see quantize).
  int qScale_ = 0;
  bool qWide_ = false;                        // window sums need 32 bits
  int qShift_ = 0, qLast_ = 0;                // floor(shift); last target row a partner can be (the row below
                                              // it is interpolated with when the fraction is > 0)
  cv::Mat refQ_, tgtQ_;                       // CV_16U
  cv::Mat refOk_, tgtOk_;                     // CV_8U: finite
  std::vector<uint8_t> refRowOk_, tgtRowOk_;  // ... in the whole row
  cv::Mat predQ_;                             // CV_32S: the prediction rounded to whole pixels
  std::vector<int32_t> zeroRow_;
  std::vector<int> colReflect_;               // reflected column indices
  std::vector<SearchBand> bands_;             // the streamed search's state, per row band
  int searchBands_ = 1;
  cv::Mat diffImg_, okImg_;                   // the reference search: one offset's differences

  MatchParams params_;
  double noiseSigma_ = 0.0;
  // Scratch, reused between calls.
  std::vector<float> warped_;                 // one row of the warped target
  cv::Mat err_, prod_, g2_, e2_, fused_;
  std::vector<cv::Mat> hess_, resid_;         // per channel, the last iteration's Σg² and Σe² means
  std::vector<float> sample_;
  // One channel of the refinement, streamed row by row (startChannel, then channelRow for each row).
  struct Channel {
    int side = 0, reach = 0; // window; the shiftable-window choice's reach (0: none)
    int cols = 0;
    bool last = false;                  // the last iteration (Σg² and Σe² kept as planes)
    int next = 0;                       // the next row whose sums are made
    WindowFilter prod, hess, res;       // Σ(g·e + g²·f), Σg², Σe²
    std::vector<float> rowHess, rowSol; // one row of Σg² (not the last iteration), of solutions (no choice)
    std::vector<float> resRing, solRing, minRing, minSolRing; // the choice's rings of 2·reach + 1 rows
    [[nodiscard]] float *slot(std::vector<float> &ring, int v) const;   // row v's slot
    [[nodiscard]] float *padded(std::vector<float> &ring, int v) const; // ... aligned, with kPad border
  };
  void startChannel(int c, bool last, int cols);
  void channelSums(int c, int w, float *q, float *res);
  void channelRow(int c, int v);
  std::vector<Channel> chan_;
  std::vector<const float *> rowDisp_, rowConf_; // one row of every channel's disparity and confidence
  std::vector<std::vector<cv::Mat>> costs_; // [channel][offset]
  std::vector<cv::Mat> disp_, conf_;
  std::vector<float *> dispAt_;               // per channel: the planes above by element index
  std::vector<const float *> confAt_, hessAt_, residAt_;
  std::vector<float> areaOf_;                 // per channel: window area (pixels)
};

// ∂I/∂v by central differences (one-sided at the borders), CV_32F.
void gradientV(const cv::Mat &image, cv::Mat &grad);

} // namespace ici
