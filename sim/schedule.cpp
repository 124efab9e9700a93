#include "sim/schedule.h"

#include <algorithm>
#include <cmath>
#include <set>

#include "sim/noise.h"

namespace ici::sim {

Schedule makeSchedule(const SimSpec &spec) {
  const TransportSpec &tr = spec.transport;
  const int n = tr.frames;
  const auto lights = static_cast<int64_t>(spec.lights.size());

  // Smooth speed profile: three sinusoids with seeded periods (12..60 frames) and phases, normalised
  // so |g| <= 1; jitter <= 0.9 keeps every step positive.
  double period[3], phase[3];
  for (int i = 0; i < 3; ++i) {
    period[i] = 12.0 + 48.0 * uniformOf(hashOf(spec.seed, 0x717, 2 * i));
    phase[i] = 6.283185307179586 * uniformOf(hashOf(spec.seed, 0x717, 2 * i + 1));
  }
  std::vector<double> t(static_cast<size_t>(n), 0.0);
  for (int k = 1; k < n; ++k) {
    double g = 0.0;
    for (int i = 0; i < 3; ++i) g += std::sin(6.283185307179586 * k / period[i] + phase[i]) / 3.0;
    t[static_cast<size_t>(k)] = t[static_cast<size_t>(k - 1)] + tr.stepMm() * (1.0 + tr.jitter * g);
  }
  const double mid = 0.5 * (t.front() + t.back());
  for (double &x : t) x -= mid;

  const std::set<int64_t> listed(tr.dropList.begin(), tr.dropList.end());
  Schedule s;
  s.transportMinMm = t.front();
  s.transportMaxMm = t.back();
  for (int64_t k = 0; k < n; ++k) {
    const bool drop = listed.count(k) > 0 || uniformOf(hashOf(spec.seed, 0xD209, static_cast<uint64_t>(k))) < tr.drop;
    if (drop) {
      s.dropped.push_back(k);
      continue;
    }
    FrameRecord r;
    r.index = k;
    r.timestampNs = std::llround(static_cast<double>(k) * 1e9 / tr.fps);
    r.light = static_cast<int>(k % lights);
    r.transportMm = t[static_cast<size_t>(k)];
    s.frames.push_back(r);
  }
  return s;
}

} // namespace ici::sim
