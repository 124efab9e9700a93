#pragma once
// The offline/streaming reconstruction of DESIGN §4 wired together: demultiplex → per-light multi-view
// matching → integration into the object grid → light fusion → photometric stereo → TGV on tiles.
// Frames are fed one at a time; state is bounded by the largest baseline per light plus the grid
// accumulators (which hold sums, never frames). Thread-bound.

#include <cstdint>
#include <memory>
#include <stdexcept>
#include <vector>

#include <opencv2/core.hpp>

#include "core/geometry.h"
#include "core/integrator.h"
#include "core/io/result_io.h"
#include "core/light_sequence.h"
#include "core/light_stack.h"
#include "core/recon_params.h"
#include "core/scan.h"

namespace ici {

// A scan that cannot be reconstructed (telecentric optics, no motion, ...). what() gives the reason.
class ReconError : public std::runtime_error {
public:
  using std::runtime_error::runtime_error;
};

// What the reconstruction must know before the first frame arrives.
struct ScanPlan {
  LightSequence sequence{std::vector<int>{0}};
  double frameStepMm = 0.0; // nominal transport between consecutive camera frames (signed)
  double transportMinMm = 0.0;
  double transportMaxMm = 0.0;
};

// Derives the plan of a recorded scan from its frame table. Throws ReconError with the reason.
ScanPlan planFromFrames(const ScanInfo &info, const std::vector<FrameRecord> &frames);

// Height that one pixel of disparity means at a baseline of one third of the field of view: the unit in
// which confidence scales, TGV weights and ici-eval's default tolerance are expressed.
double heightUnitMm(const ScanInfo &info);

struct ReconStats {
  uint64_t framesIn = 0;
  uint64_t framesIntegrated = 0;
  uint64_t pairsMatched = 0;
  std::vector<int> baselines; // same-light frames
  double hMinMm = 0.0, hMaxMm = 0.0;
};

class Reconstructor {
public:
  // Throws ReconError when the scan cannot measure height (telecentric optics, no transport).
  Reconstructor(const ScanInfo &info, const ScanPlan &plan, const ReconParams &params);

  // raw: CV_8UC1 or CV_16UC1 of the sensor size.
  void addFrame(const FrameRecord &record, const cv::Mat &raw);
  // Flushes the stacks and produces the result (DESIGN §3 content; writing is the caller's).
  Result finish();

  [[nodiscard]] const ReconStats &stats() const { return stats_; }
  [[nodiscard]] const Grid &grid() const { return integrator_->grid(); }

private:
  ScanInfo info_;
  ScanPlan plan_;
  ReconParams params_;
  StackGeometry geometry_;
  double heightUnitMm_ = 0.0;
  std::vector<std::unique_ptr<LightStack>> stacks_;
  std::unique_ptr<Integrator> integrator_;
  ReconStats stats_;
};

} // namespace ici
