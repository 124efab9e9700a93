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
#include <vector>

#include <opencv2/core.hpp>

#include "core/frame_integrator.h"
#include "core/light_stack.h"
#include "core/recon_params.h"
#include "core/recon_setup.h"
#include "core/result.h"
#include "core/result_assembler.h"
#include "core/scan.h"
#include "core/tile_finisher.h"

namespace ici {

struct ReconStats {
  uint64_t framesIn = 0;
  uint64_t framesIntegrated = 0;
  uint64_t pairsMatched = 0;
  uint64_t rowsMatched = 0; // reference rows matched, every pair (LightStack::rowsMatched)
  uint64_t tiles = 0;
  uint64_t tgvSolves = 0, tgvIterations = 0;                      // TGV tile solves and their iterations in all
  double tgvGapMedian = std::numeric_limits<double>::quiet_NaN(); // with a gap tolerance only
  // With the normal term (TileFinisher::normalsOnlyCells, normalOutliers); −1: not counted.
  int64_t normalsOnlyCells = -1, normalOutliers = -1;
  // Cells the anchor limit left unknown (TileFinisher::unanchoredCells); −1: not counted.
  int64_t unanchoredCells = -1;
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
