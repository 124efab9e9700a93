#pragma once
// Multi-view matching within one light's stack (DESIGN §4.2–4.3), streaming: frames arrive one at a
// time in ordinal order; the stack keeps only the frames that a later pair can still use (the largest
// baseline plus one) and hands each frame on as soon as every pair it belongs to has been matched.
// Each frame is the reference only over its band of rows (StackGeometry::oversampling; all rows when
// full): the rows whose object points moved past the band's fixed edge since the frame `oversampling`
// frames before it, so every object point is the reference of `oversampling` frames whatever the speed.
// Partners are read wherever the baseline puts the band's points. Slot buffers are recycled and grow to
// the largest band seen, so once the window is full a frame allocates nothing new (a band wider than any
// before, after a gap, allocates once).
// Thread-bound: one LightStack per matching worker. With a ForkJoin (setForkJoin) two pairs of a frame
// (or, with match.match_both_directions, the two directions of a pair) run on two threads; the results are
// the same bits either way. With the band and each pair matched once, a frame's pairs are one cascade on one
// reference and run in order.

#include <cstdint>
#include <functional>
#include <memory>
#include <optional>
#include <vector>

#include <opencv2/core.hpp>

#include "core/fork_join.h"
#include "core/function_ref.h"
#include "core/geometry.h"
#include "core/matcher.h"
#include "core/motion_check.h"
#include "core/recon_params.h"
#include "core/root_search.h"
#include "core/scan.h"

namespace ici {

// A frame whose matching is complete: per-pixel height in its own sensor coordinates, over the frame's
// band: plane row r is sensor row firstRow + r (every plane has the band's rows and the sensor's width).
// The planes are borrowed from the stack: valid for the duration of the sink call only.
struct FrameEstimate {
  FrameRecord record;
  cv::Mat image;      // CV_32F normalised intensity (for the texture)
  cv::Mat height;     // CV_32F mm, NaN where no pair gave an estimate
  cv::Mat confidence; // CV_32F [0, 1]
  cv::Mat weight;     // CV_32F ≥ 0: information (Σ confidence · precision) behind the height
  int firstRow = 0;   // sensor row of the planes' row 0
};

// What every stack shares: the optics and the constants derived from them at scan start.
struct StackGeometry {
  Optics optics;
  std::vector<int> baselines; // in same-light frames (ordinals), ascending, unique
  double hMinMm = 0.0;        // height range: match.height_range_mm, or ±match.search_px at the smallest
  double hMaxMm = 0.0;        // baseline (the grid, the bands' overlap and the rows read follow it)
  double rootMinMm = 0.0;     // heights the cascade root searches: the range above, and without
  double rootMaxMm = 0.0;     // height_range_mm ±match.depth_zc · |Zc| too (core/root_search.h)
  double sigmaRefMm = 0.0;    // height scale of the confidence model

  // The matching band (DESIGN §4.2; docs/reconstruction.md, "The matching band"). oversampling 0 = full:
  // every frame is the reference over all its rows.
  int oversampling = 0;
  double stepMm = 0.0;      // nominal transport between two frames of one light (signed): the band of a
                            // frame with no frame `oversampling` before it
  double bandEdgePx = 0.0;  // sensor row where every band starts upstream (its first row when the
                            // transport grows and content moves toward +v, one past its last otherwise)
  int overlapRows = 0;      // rows a band reaches past its share on each side (parallax, bilinear splat)
  int contextRows = 0;      // reference rows matched beyond the band on each side, then discarded
  int readLo = 0, readHi = 0; // sensor rows some band or partner can read: only these are converted
  int sampleLo = 0, sampleHi = 0; // sensor rows a band normally holds (both included): the grid's extent

  [[nodiscard]] bool full() const { return oversampling == 0; }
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
  // Reference rows matched (bands and their context rows, every pair): the matching's cost.
  [[nodiscard]] uint64_t rowsMatched() const { return rowsMatched_; }
  // Frames whose band was empty: the transport did not advance since the frame `oversampling` before.
  [[nodiscard]] uint64_t emptyBands() const { return emptyBands_; }
  // The transport check (core/motion_check.h): the first conclusive measurement of this light's image
  // motion that the next conclusive pair repeated (MotionMeasurement::agreesWith), or nullopt. push()
  // throws ReconError when it disagrees with the transport.
  [[nodiscard]] const std::optional<MotionMeasurement> &motion() const { return motion_; }

  // Matches every second pair of a frame (or the reverse direction of each pair) through `fork` (a helper
  // thread may run it), or all on the calling thread (nullptr, the default). The ForkJoin must outlive its
  // use here.
  void setForkJoin(ForkJoin *fork) { fork_ = fork; }

private:
  struct Slot {
    int64_t ordinal = 0;
    FrameRecord record;
    cv::Mat image;              // sensor size, converted over [readLo, readHi)
    cv::Mat gradV, gradBuf;     // ∂image/∂v over the chunk's rows (a view of gradBuf, which grows to the largest)
    int bandLo = 0, bandHi = 0; // the band: sensor rows [bandLo, bandHi) (empty when equal)
    int chunkLo = 0, chunkRows = 0; // the reference rows matched: the band and its context rows
    cv::Mat accBuf[4];          // capacity of the accumulators below (grows to the largest band)
    cv::Mat sw, swh, swh2, swc; // per-pixel accumulators in height space, the band's rows
    bool any = false;
  };

  // One direction of a pair: the matcher and the buffers it fills (two, so both directions can run at once).
  struct PairJob {
    explicit PairJob(const MatchParams &params) : matcher(params), coarse(params) {}
    PairMatcher matcher;
    CoarseRoot coarse; // the root's coarse level, when its range is wider than the fine window
    PairEstimate est;
    cv::Mat pred;
    std::vector<float> sample;
    double shiftPx = 0.0;
    int chunkLo = 0; // sensor row of est's row 0
    bool matched = false;
  };
  // The jobs of one role (forward, backward, mirrored) by chunk height: a matcher keeps its buffers for one
  // size, and bands vary by a few rows with the transport, so a few sizes are kept (least recently used out).
  struct JobCache {
    std::vector<std::pair<int, std::unique_ptr<PairJob>>> jobs; // most recently used first
    PairJob &get(int rows, const MatchParams &params);
  };

  // Matches ref's chunk against tgt into job (reads the slots only); then accumulate() adds its band rows to
  // ref.
  void matchInto(PairJob &job, const Slot &ref, const Slot &tgt, bool cascadeRoot) const;
  void accumulate(Slot &ref, const PairJob &job);
  // The band of a frame at transportMm, from the transport `oversampling` frames before it (or the
  // nominal step when there is none); sets slot.band*, chunk* and the accumulators' views.
  void placeBand(Slot &slot);
  // The reverse direction of `fwd` (older → newer) mapped onto the newer frame's pixels, into `rev`.
  void mirror(const PairJob &fwd, PairJob &rev) const;
  // push() when each pair is matched once (match.match_both_directions false): whole frames, mirrored.
  void pushMatchedOnce(Slot &cur);
  // The same with the band: the new frame's band against the older frames only.
  void pushBandOnce(Slot &cur);
  // The transport check on (older, cur), consecutive frames of this light; throws ReconError on disagreement.
  void checkMotion(const Slot &older, const Slot &cur, int readLo, int readHi);
  static constexpr int kMaxBaselines = 8; // match.baselines_fov holds at most 8
  void prediction(const Slot &slot, double shiftPx, std::vector<float> &sample, cv::Mat &pred) const;
  PairJob &forwardJob(const Slot &ref) { return forward_.get(ref.chunkRows, params_.match); }
  PairJob &backwardJob(const Slot &ref) { return backward_.get(ref.chunkRows, params_.match); }
  void complete(Slot &slot, const Sink &sink);
  void retireFront(const Sink &sink); // completes the oldest slot and keeps its buffers for reuse
  Slot *find(int64_t ordinal);

  StackGeometry geometry_;
  ReconParams params_;
  JobCache forward_;  // older → newer, and both directions without a ForkJoin
  JobCache backward_; // newer → older when a ForkJoin may run it, or the second pair matched at once
  JobCache mirrored_; // a pair's estimate mapped onto its newer frame
  ForkJoin *fork_ = nullptr;
  Slot &slotAt(size_t i); // i-th oldest frame of the window

  // The window, oldest first, in a ring of slots whose buffers the next frames reuse.
  std::vector<Slot> ring_;
  size_t head_ = 0;
  size_t count_ = 0;
  FrameEstimate estimate_;  // planes reused for every completed frame (views of the buffers below)
  cv::Mat estHeightBuf_, estConfBuf_;
  // Transport of this light's last `oversampling` frames, oldest at histHead_ once full.
  std::vector<double> hist_;
  size_t histHead_ = 0, histCount_ = 0;
  uint64_t pairs_ = 0, rowsMatched_ = 0, emptyBands_ = 0;
  // The transport check runs on the first pairs of consecutive frames until one is conclusive.
  static constexpr int kMotionChecks = 6;
  int motionChecks_ = 0;
  std::optional<MotionMeasurement> motion_;
  std::optional<MotionMeasurement> firstConclusive_; // waiting for a second pair to repeat it
};

} // namespace ici
