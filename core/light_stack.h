#pragma once
// Multi-view matching within one light's stack (DESIGN §4.2–4.3), streaming: frames arrive one at a
// time in ordinal order; the stack keeps only the frames that a later pair can still use (the largest
// baseline plus one) and hands each frame on as soon as every pair it belongs to has been matched.
// Slot buffers are recycled, so once the window is full a frame allocates nothing new.
// Thread-bound: one LightStack per matching worker. With a ForkJoin (setForkJoin) two pairs of a frame
// (or, with match.match_both_directions, the two directions of a pair) run on two threads; the results are
// the same bits either way.

#include <cstdint>
#include <functional>
#include <memory>
#include <vector>

#include <opencv2/core.hpp>

#include "core/fork_join.h"
#include "core/function_ref.h"
#include "core/geometry.h"
#include "core/matcher.h"
#include "core/recon_params.h"
#include "core/scan.h"

namespace ici {

// A frame whose matching is complete: per-pixel height in its own sensor coordinates.
// The planes are borrowed from the stack: valid for the duration of the sink call only.
struct FrameEstimate {
  FrameRecord record;
  cv::Mat image;      // CV_32F normalised intensity (for the texture)
  cv::Mat height;     // CV_32F mm, NaN where no pair gave an estimate
  cv::Mat confidence; // CV_32F [0, 1]
  cv::Mat weight;     // CV_32F ≥ 0: information (Σ confidence · precision) behind the height
};

// What every stack shares: the optics and the constants derived from them at scan start.
struct StackGeometry {
  Optics optics;
  std::vector<int> baselines; // in same-light frames (ordinals), ascending, unique
  double hMinMm = 0.0;        // height range searched by the cascade root
  double hMaxMm = 0.0;
  double sigmaRefMm = 0.0;    // height scale of the confidence model
};

// The reverse direction of a pair matched once (DESIGN §4.2): `in` is the estimate on the reference
// frame's pixels (target row = v + shiftPx + d), `out` the same surface on the target frame's pixels
// (reference row = v − shiftPx + d'); zc: the optics' projection centre (which way height grows with d).
void mirrorEstimate(const PairEstimate &in, double shiftPx, double zc, PairEstimate &out);

class LightStack {
public:
  using Sink = FunctionRef<void(FrameEstimate &)>;

  LightStack(const StackGeometry &geometry, const ReconParams &params);

  // Adds the next frame of this light. raw: CV_8UC1 or CV_16UC1, normalised to [0, 1] into the slot's
  // own buffer. Calls sink for each frame that became complete.
  void push(int64_t ordinal, const FrameRecord &record, const cv::Mat &raw, const Sink &sink);
  // End of scan: completes all frames still waiting for partners.
  void flush(const Sink &sink);

  [[nodiscard]] uint64_t pairsMatched() const { return pairs_; }

  // Matches every second pair of a frame (or the reverse direction of each pair) through `fork` (a helper
  // thread may run it), or all on the calling thread (nullptr, the default). The ForkJoin must outlive its
  // use here.
  void setForkJoin(ForkJoin *fork) { fork_ = fork; }

private:
  struct Slot {
    int64_t ordinal = 0;
    FrameRecord record;
    cv::Mat image, gradV;
    cv::Mat sw, swh, swh2, swc; // per-pixel accumulators in height space
    bool any = false;
  };

  // One direction of a pair: the matcher and the buffers it fills (two, so both directions can run at once).
  struct PairJob {
    explicit PairJob(const MatchParams &params) : matcher(params) {}
    PairMatcher matcher;
    PairEstimate est;
    cv::Mat pred;
    std::vector<float> sample;
    double shiftPx = 0.0;
    bool matched = false;
  };

  // Matches ref against tgt into job (reads the slots only); then accumulate() adds it to ref.
  void matchInto(PairJob &job, const Slot &ref, const Slot &tgt, bool cascadeRoot) const;
  void accumulate(Slot &ref, const PairJob &job);
  // The reverse direction of `fwd` (older → newer) mapped onto the newer frame's pixels, into `rev`.
  void mirror(const PairJob &fwd, PairJob &rev) const;
  // push() when each pair is matched once (match.match_both_directions false).
  void pushMatchedOnce(Slot &cur);
  static constexpr int kMaxBaselines = 8; // match.baselines_fov holds at most 8
  void prediction(const Slot &slot, double shiftPx, std::vector<float> &sample, cv::Mat &pred) const;
  void complete(Slot &slot, const Sink &sink);
  void retireFront(const Sink &sink); // completes the oldest slot and keeps its buffers for reuse
  Slot *find(int64_t ordinal);

  StackGeometry geometry_;
  ReconParams params_;
  PairJob forward_;                   // older → newer, and both directions without a ForkJoin
  std::unique_ptr<PairJob> backward_; // newer → older when a ForkJoin may run it, or the second pair matched
                                      // at once (made on first use)
  std::unique_ptr<PairJob> mirrored_; // a pair's estimate mapped onto its newer frame
  ForkJoin *fork_ = nullptr;
  Slot &slotAt(size_t i); // i-th oldest frame of the window

  // The window, oldest first, in a ring of slots whose buffers the next frames reuse.
  std::vector<Slot> ring_;
  size_t head_ = 0;
  size_t count_ = 0;
  FrameEstimate estimate_;  // planes reused for every completed frame
  uint64_t pairs_ = 0;
};

} // namespace ici
