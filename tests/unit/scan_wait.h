#pragma once
// How long a test waits for a daemon scan to end before it calls the scan hung. Only a hang guard: a
// scan of the small test scenes takes seconds in a release build, but under AddressSanitizer on a loaded
// 2-core machine the same 64-frame scan has taken 114 s (DaemonGigE) and missed a 120 s wait once. The
// guard stays below the ctest time-outs (600 s release, 900 s asan) so that a hang fails with the
// test's own message, not a kill.

#include <chrono>

namespace ici::test {

inline constexpr std::chrono::seconds kScanHangGuard{480};

} // namespace ici::test
