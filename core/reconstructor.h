#pragma once
// The reconstruction of DESIGN §4 wired together, streaming: demultiplex → per-light multi-view matching
// → integration into a rolling band of the object grid → light fusion per final row → occlusion fill,
// TGV, texture and normals per final tile. State is bounded by the largest baseline per light, the
// integrator's band and the finisher's band; nothing grows with scan length.
//
// The pieces are separate classes so the daemon can run each on its own pinned thread (matching per
// light, fuse+integrate, TGV+tile); Reconstructor runs them one after another on the caller's thread
// (ici-recon). Both produce the same tiles from the same frames: every piece is deterministic in the
// order it receives its input, and each light's estimates reach the integrator in frame order.

#include <cstdint>
#include <functional>
#include <limits>
#include <memory>
#include <optional>
#include <stdexcept>
#include <vector>

#include <opencv2/core.hpp>

#include "core/function_ref.h"
#include "core/geometry.h"
#include "core/integrator.h"
#include "core/io/result_io.h"
#include "core/light_sequence.h"
#include "core/light_stack.h"
#include "core/recon_params.h"
#include "core/scan.h"
#include "core/stream_grid.h"
#include "core/tiler.h"

namespace ici {

// A scan that cannot be reconstructed (telecentric optics, no motion, ...). what() gives the reason.
class ReconError : public std::runtime_error {
public:
  using std::runtime_error::runtime_error;
};

// What the reconstruction must know before the first frame arrives.
struct ScanPlan {
  LightSequence sequence{std::vector<int>{0}};
  double frameStepMm = 0.0;      // nominal transport between consecutive camera frames (signed)
  double transportStartMm = 0.0; // transport of the scan's first frame (anchors row 0 of the grid)
};

// Derives the plan of a recorded scan from its frame table. Throws ReconError with the reason.
ScanPlan planFromFrames(const ScanInfo &info, const std::vector<FrameRecord> &frames);

// Height that one pixel of disparity means at a baseline of one third of the field of view: the unit in
// which confidence scales, TGV weights and ici-eval's default tolerance are expressed.
double heightUnitMm(const ScanInfo &info);

// Everything derived from (scan, plan, parameters) at scan start; shared by all stages.
struct ReconSetup {
  ScanInfo info;
  ScanPlan plan;
  ReconParams params;
  StackGeometry geometry;
  double heightUnitMm = 0.0;
  StreamGrid grid;
  int integratorBandRows = 0;
};

// The baselines in same-light frames (ascending, distinct) for match.baselines_fov's fractions of a field of
// view that spans fovOrdinals same-light frame steps.
std::vector<int> baselineOrdinals(const std::vector<double> &fractions, double fovOrdinals);

// Throws ReconError when the scan cannot measure height (telecentric optics, no transport).
ReconSetup makeReconSetup(const ScanInfo &info, const ScanPlan &plan, const ReconParams &params);

struct IntegrateCounters {
  uint64_t estimates = 0;  // frame estimates integrated
  uint64_t rowsClosed = 0;
  uint64_t forcedRows = 0; // rows closed early because a frame reached past the band (should stay 0)
  IntegratorCounters samples;
};

// The fuse+integrate stage: integrates estimates, and closes every row that no later frame can reach
// (judged from the latest transport each light has delivered). Thread-bound.
class FrameIntegrator {
public:
  using RowSink = FunctionRef<void(const GridRow &)>;

  explicit FrameIntegrator(const ReconSetup &setup);

  // Estimates of one light arrive in its frame order.
  void add(int light, const FrameEstimate &estimate, const RowSink &sink);
  // End of scan: closes every row any sample reached.
  void finish(const RowSink &sink);

  [[nodiscard]] const IntegrateCounters &counters() const { return counters_; }
  // One past the last row any sample has reached: rows below it have been seen by some frame.
  [[nodiscard]] int64_t rowsReached() const { return integrator_.rowsReached(); }

private:
  // Smallest and largest row a frame at this transport can reach (any height of the search range).
  [[nodiscard]] std::pair<int64_t, int64_t> rowsSeen(double transportMm) const;
  void closeTo(int64_t rowEnd, const RowSink &sink);

  ReconSetup setup_;
  Integrator integrator_;
  std::vector<bool> active_;                // light is in the sequence
  std::vector<std::optional<double>> last_; // latest transport per light
  GridRow row_;
  IntegrateCounters counters_;
};

struct ReconStats {
  uint64_t framesIn = 0;
  uint64_t framesIntegrated = 0;
  uint64_t pairsMatched = 0;
  uint64_t rowsMatched = 0; // reference rows matched, every pair (LightStack::rowsMatched)
  uint64_t tiles = 0;
  uint64_t tgvSolves = 0, tgvIterations = 0; // TGV tile solves and their iterations in all
  double tgvGapMedian = std::numeric_limits<double>::quiet_NaN(); // with a gap tolerance only
  std::vector<int> baselines; // same-light frames
  double hMinMm = 0.0, hMaxMm = 0.0;
};

// Summary entries shared by ici-recon and the daemon (frames, pairs, baselines, search range).
void addReconSummary(Result &result, const ReconSetup &setup, const ReconStats &stats);

class Reconstructor {
public:
  // Throws ReconError when the scan cannot measure height (telecentric optics, no transport).
  Reconstructor(const ScanInfo &info, const ScanPlan &plan, const ReconParams &params);

  // raw: CV_8UC1 or CV_16UC1 of the sensor size.
  void addFrame(const FrameRecord &record, const cv::Mat &raw);
  // Flushes the stacks and produces the result (DESIGN §3 content; writing is the caller's).
  Result finish();

  [[nodiscard]] const ReconStats &stats() const { return stats_; }
  [[nodiscard]] const ReconSetup &setup() const { return setup_; }
  // Called with every tile as it becomes final (before finish() assembles them), when set.
  void onTile(std::function<void(const Tile &)> callback) { tileCallback_ = std::move(callback); }

private:
  ReconSetup setup_;
  std::vector<std::unique_ptr<LightStack>> stacks_;
  std::unique_ptr<FrameIntegrator> integrator_;
  std::unique_ptr<TileFinisher> finisher_;
  ResultAssembler assembler_;
  std::function<void(const Tile &)> tileCallback_;
  ReconStats stats_;
};

} // namespace ici
