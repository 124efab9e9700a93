#pragma once
// The cascade root's search over a height range wider than its fine window (DESIGN §4.2; docs/
// reconstruction.md, "The root: coarse to fine"). A wide range searched at full resolution finds false
// minima on weak or periodic texture, and costs one window pass per offset. So the root searches the
// whole range on a downsampled level (each window covering factor² as much texture, factor² fewer pixels
// and factor fewer offsets), keeps only the coarse disparities that are distinctive, agree across the
// window channels and with their neighbours, and lie outside the fine window around the default centre;
// the fine search (the matcher's, with its refinement) then runs ±search_px + 1 around them, and around
// the default centre everywhere else, as a narrow root would. Thread-bound, like PairMatcher.

#include <opencv2/core.hpp>

#include "core/matcher.h"
#include "core/recon_params.h"

namespace ici {

// How one root pair is searched.
struct RootSearch {
  int lo = 0, hi = 0;             // full-resolution integer offsets, relative to the prediction (or to 0 without one)
  int factor = 1;                 // 1: a single search over [lo, hi]; else the coarse level's downsampling (2, 4, 8)
  int coarseLo = 0, coarseHi = 0; // the coarse level's offsets (coarse pixels)
  double centre = 0.0;            // px: the fine search's centre where the coarse level found nothing
};

// The plan for a pair whose height range spans disparities [dLo, dHi] px (dLo < dHi): one search over it
// when it lies within ±(searchPx + 1) (the narrow root), else coarse to fine.
RootSearch planRootSearch(double dLo, double dHi, double searchPx);

class CoarseRoot {
public:
  explicit CoarseRoot(const MatchParams &params);

  // ref, tgt: the pair's images as PairMatcher::match takes them (CV_32F, same size; target = reference +
  // shiftPx along v); plan.factor > 1. Fills pred (CV_32F, ref's size) with each pixel's search centre in
  // px, or leaves it empty when every pixel's centre is 0 (the search then equals a narrow root's).
  // Returns the number of full-resolution pixels that take a coarse disparity.
  int predict(const cv::Mat &ref, const cv::Mat &tgt, double shiftPx, const RootSearch &plan, cv::Mat &pred);

private:
  MatchParams params_;
  PairMatcher matcher_;
  cv::Mat refS_, tgtS_, disp_, accepted_, predBuf_; // predBuf_: pred's memory, kept across pairs
};

} // namespace ici
