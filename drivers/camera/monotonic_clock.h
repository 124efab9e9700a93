#pragma once
// CLOCK_MONOTONIC in nanoseconds and absolute sleeps on it: the host time stamps of every backend and
// the pacing of the finite sources (sim, replay). Free functions, thread-safe.

#include <time.h>

#include <cerrno>
#include <cstdint>

namespace ici::camera_detail {

[[nodiscard]] inline int64_t monotonicNs() {
  timespec ts{};
  clock_gettime(CLOCK_MONOTONIC, &ts);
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

} // namespace ici::camera_detail
