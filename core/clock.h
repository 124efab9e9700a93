#pragma once
// The host clocks, in nanoseconds: CLOCK_MONOTONIC for every host time stamp (camera arrival, encoder
// samples, strobe edges, stage latencies) and for pacing; CLOCK_REALTIME only for the wall-clock
// times a person reads (scan ids, started_at). Free functions; thread-safe.

#include <time.h>

#include <cerrno>
#include <cstdint>

namespace ici {

[[nodiscard]] inline int64_t monotonicNs() {
  timespec ts{};
  clock_gettime(CLOCK_MONOTONIC, &ts);
  return static_cast<int64_t>(ts.tv_sec) * 1'000'000'000 + ts.tv_nsec;
}

[[nodiscard]] inline int64_t realtimeNs() {
  timespec ts{};
  clock_gettime(CLOCK_REALTIME, &ts);
  return static_cast<int64_t>(ts.tv_sec) * 1'000'000'000 + ts.tv_nsec;
}

// Sleeps until CLOCK_MONOTONIC reaches tNs (returns at once when it has). An absolute deadline does
// not drift when the sleep is interrupted and restarted.
inline void sleepUntilNs(int64_t tNs) {
  timespec ts{};
  ts.tv_sec = static_cast<time_t>(tNs / 1'000'000'000);
  ts.tv_nsec = static_cast<long>(tNs % 1'000'000'000);
  while (clock_nanosleep(CLOCK_MONOTONIC, TIMER_ABSTIME, &ts, nullptr) == EINTR) {
  }
}

inline void sleepForNs(int64_t ns) { sleepUntilNs(monotonicNs() + ns); }

} // namespace ici
