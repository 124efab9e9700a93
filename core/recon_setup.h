#pragma once
// What a reconstruction derives before its first frame: the plan of a recorded scan (planFromFrames) and
// the setup that every stage shares (ReconSetup: the stacks' geometry, the object grid, the integrator's
// band), with the reason a scan cannot be reconstructed (ReconError). Plain values and pure functions;
// thread-safe.

#include <stdexcept>
#include <utility>
#include <vector>

#include "core/light_stack.h"
#include "core/recon_params.h"
#include "core/scan.h"
#include "core/stream_grid.h"

namespace ici {

// A scan that cannot be reconstructed (telecentric optics, no motion, ...). what() gives the reason.
class ReconError : public std::runtime_error {
public:
  using std::runtime_error::runtime_error;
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

// Heights a sample may carry: the search range, widened because the cascade may leave it a little.
std::pair<double, double> sampleHeights(const StackGeometry &g);

} // namespace ici
