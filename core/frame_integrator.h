#pragma once
// The fuse+integrate stage of DESIGN §4.4 (FrameIntegrator): per-light frame estimates go into the
// integrator's rolling band of the object grid, and every row that no later frame can reach leaves it as a
// final GridRow. Thread-bound: owned by the fuse+integrate stage (the daemon) or the Reconstructor.

#include <cstdint>
#include <optional>
#include <utility>
#include <vector>

#include "core/function_ref.h"
#include "core/integrator.h"
#include "core/light_stack.h"
#include "core/recon_setup.h"

namespace ici {

struct IntegrateCounters {
  uint64_t estimates = 0; // frame estimates integrated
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

} // namespace ici
