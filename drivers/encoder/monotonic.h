#pragma once
// CLOCK_MONOTONIC in nanoseconds: the clock every encoder sample and camera host time stamp is on.

#include <time.h>

#include <cstdint>

namespace ici::encoder_detail {

[[nodiscard]] inline int64_t monotonicNs() {
  timespec ts{};
  clock_gettime(CLOCK_MONOTONIC, &ts);
  return static_cast<int64_t>(ts.tv_sec) * 1'000'000'000 + ts.tv_nsec;
}

inline void sleepUntilNs(int64_t tNs) {
  timespec ts{};
  ts.tv_sec = static_cast<time_t>(tNs / 1'000'000'000);
  ts.tv_nsec = static_cast<long>(tNs % 1'000'000'000);
  while (clock_nanosleep(CLOCK_MONOTONIC, TIMER_ABSTIME, &ts, nullptr) == EINTR) {
  }
}

} // namespace ici::encoder_detail
