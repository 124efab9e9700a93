#pragma once
// CLOCK_MONOTONIC for the strobe's edge time stamps and settle waits.

#include <time.h>

#include <cerrno>
#include <cstdint>

namespace ici::strobe_detail {

[[nodiscard]] inline int64_t monotonicNs() {
  timespec ts{};
  clock_gettime(CLOCK_MONOTONIC, &ts);
  return static_cast<int64_t>(ts.tv_sec) * 1'000'000'000 + ts.tv_nsec;
}

inline void sleepForNs(int64_t ns) {
  const int64_t until = monotonicNs() + ns;
  timespec ts{};
  ts.tv_sec = static_cast<time_t>(until / 1'000'000'000);
  ts.tv_nsec = static_cast<long>(until % 1'000'000'000);
  while (clock_nanosleep(CLOCK_MONOTONIC, TIMER_ABSTIME, &ts, nullptr) == EINTR) {
  }
}

} // namespace ici::strobe_detail
