#include "drivers/strobe/sim_strobe.h"

#include "core/clock.h"

namespace ici {

SimStrobe::SimStrobe(int lightCount, int settleUs, size_t capacity)
    : Strobe(lightCount, settleUs), ring_(capacity == 0 ? 1 : capacity), open_(static_cast<size_t>(lightCount)) {}

bool SimStrobe::setLine(int light, bool on, int64_t frameCounter, const char **why) {
  if (failWrites_ > 0) {
    --failWrites_;
    *why = "sim strobe: simulated line write failure";
    return false;
  }
  const int64_t now = monotonicNs();
  const uint64_t bit = uint64_t{1} << light;
  StrobePulse &p = open_[static_cast<size_t>(light)];
  if (on) {
    if ((levels_ & bit) == 0) p = StrobePulse{light, frameCounter, now, 0};
    levels_ |= bit;
  } else {
    if ((levels_ & bit) != 0) { // a fall without a rise (the all-off at configure) is no pulse
      p.fallNs = now;
      ring_[total_ % ring_.size()] = p;
      ++total_;
    }
    levels_ &= ~bit;
  }
  return true;
}

std::vector<StrobePulse> SimStrobe::pulses() const {
  std::vector<StrobePulse> out;
  const uint64_t n = total_ < ring_.size() ? total_ : ring_.size();
  out.reserve(n);
  for (uint64_t i = total_ - n; i < total_; ++i) out.push_back(ring_[i % ring_.size()]);
  return out;
}

} // namespace ici
