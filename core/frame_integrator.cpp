#include "core/frame_integrator.h"

#include <algorithm>
#include <cmath>

namespace ici {

FrameIntegrator::FrameIntegrator(const ReconSetup &setup)
    : setup_(setup),
      integrator_(setup.info.optics, setup.grid, setup.integratorBandRows, static_cast<int>(setup.info.lights.size()),
                  setup.params.fusion, setup.geometry.sigmaRefMm) {
  const int lights = static_cast<int>(setup.info.lights.size());
  active_.resize(static_cast<size_t>(lights));
  for (int l = 0; l < lights; ++l) active_[static_cast<size_t>(l)] = setup.plan.sequence.perPeriod(l) > 0;
  last_.resize(static_cast<size_t>(lights));
  row_.allocate(lights, setup.grid.width);
}

std::pair<int64_t, int64_t> FrameIntegrator::rowsSeen(double transportMm) const {
  const Optics &optics = setup_.info.optics;
  const auto [hLo, hHi] = sampleHeights(setup_.geometry);
  double lo = INFINITY, hi = -INFINITY;
  for (double h : {hLo, hHi}) {
    for (double v : {0.0 + setup_.geometry.sampleLo, 0.0 + setup_.geometry.sampleHi}) {
      const double j = setup_.grid.rowOf(optics.objectFromPixel(0.0, v, h, transportMm).y);
      lo = std::min(lo, j);
      hi = std::max(hi, j);
    }
  }
  return {static_cast<int64_t>(std::floor(lo)), static_cast<int64_t>(std::ceil(hi)) + 1};
}

void FrameIntegrator::closeTo(int64_t rowEnd, const RowSink &sink) {
  while (integrator_.firstOpenRow() < rowEnd) {
    integrator_.closeRow(row_);
    ++counters_.rowsClosed;
    sink(row_);
  }
}

void FrameIntegrator::add(int light, const FrameEstimate &estimate, const RowSink &sink) {
  const double t = estimate.record.transportMm;
  // A frame that reaches past the band (transport far ahead of the other lights): make room first.
  const int64_t reach = rowsSeen(t).second;
  const int64_t need = reach - integrator_.bandRows();
  if (need > integrator_.firstOpenRow()) {
    counters_.forcedRows += static_cast<uint64_t>(need - integrator_.firstOpenRow());
    closeTo(need, sink);
  }
  integrator_.add(light, estimate);
  ++counters_.estimates;
  counters_.samples = integrator_.counters();
  auto &last = last_[static_cast<size_t>(light)];
  last = last ? (setup_.grid.direction > 0 ? std::max(*last, t) : std::min(*last, t)) : t;

  // Rows before the first row the slowest light's next frame can reach are final (two rows of slack
  // for the bilinear splat and encoder jitter).
  int64_t final = INT64_MAX;
  for (size_t l = 0; l < last_.size(); ++l) {
    if (!active_[l]) continue;
    if (!last_[l]) return; // a light that has not delivered yet may still reach any row
    final = std::min(final, rowsSeen(*last_[l]).first - 2);
  }
  closeTo(std::min(final, integrator_.rowsReached()), sink);
}

void FrameIntegrator::finish(const RowSink &sink) {
  closeTo(integrator_.rowsReached(), sink);
  counters_.samples = integrator_.counters();
}

} // namespace ici
