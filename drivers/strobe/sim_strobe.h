#pragma once
// The simulated twin of the GPIO strobe: records every pulse (light, frame counter, rise and fall
// CLOCK_MONOTONIC ns) into a ring preallocated at construction; when it is full the oldest pulse is
// overwritten (droppedPulses() counts them). failNextWrites(n) makes the next n line writes fail, to
// exercise the error path. Thread-bound (see Strobe): read pulses() from the driving thread or after
// it stopped.

#include <cstdint>
#include <vector>

#include "drivers/strobe/strobe.h"

namespace ici {

struct StrobePulse {
  int light = -1;
  int64_t frameCounter = -1;
  int64_t riseNs = 0, fallNs = 0;
};

class SimStrobe final : public Strobe {
public:
  SimStrobe(int lightCount, int settleUs = 0, size_t capacity = 65536);

  [[nodiscard]] std::string name() const override { return "sim strobe"; }
  // The recorded pulses, oldest first (a copy: not for the steady state).
  [[nodiscard]] std::vector<StrobePulse> pulses() const;
  [[nodiscard]] uint64_t droppedPulses() const { return total_ > ring_.size() ? total_ - ring_.size() : 0; }
  // Lines currently up (bit per light).
  [[nodiscard]] uint64_t levels() const { return levels_; }
  void failNextWrites(int n) { failWrites_ = n; }

protected:
  void openLines() override {}
  void closeLines() override {}
  bool setLine(int light, bool on, int64_t frameCounter, const char **why) override;

private:
  std::vector<StrobePulse> ring_;
  std::vector<StrobePulse> open_; // per light: the pulse whose rise was seen
  uint64_t total_ = 0;
  uint64_t levels_ = 0;
  int failWrites_ = 0;
};

} // namespace ici
