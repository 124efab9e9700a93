#pragma once
// The frame schedule of a simulated scan: transport position, time stamp and light of every frame
// index, and which indices the camera "dropped". A pure function of the spec (seeded).

#include <cstdint>
#include <vector>

#include "core/scan.h"
#include "sim/sim_spec.h"

namespace ici::sim {

struct Schedule {
  std::vector<FrameRecord> frames; // the frames that exist (written), index ascending
  std::vector<int64_t> dropped;    // indices omitted from frames.csv and frames/
  double transportMinMm = 0.0;     // over all indices, dropped ones included
  double transportMaxMm = 0.0;
};

// Frame k: T_k = T_{k−1} + (speed/fps)·(1 + jitter·g(k)) with g a smooth seeded profile in [−1, 1]
// (T strictly increasing), centred so the middle of the scan is at T = 0; timestamp k/fps;
// light = k mod S (the strobe sequence; a dropped frame shifts nothing).
[[nodiscard]] Schedule makeSchedule(const SimSpec &spec);

} // namespace ici::sim
