#pragma once
// How long a test waits for the daemon before it calls it hung. Only hang guards: a scan of the small
// test scenes takes seconds in a release build, but under AddressSanitizer on a loaded 2-core machine the
// same 64-frame scan has taken 114 s (DaemonGigE) and missed a 120 s wait once, and under
// ThreadSanitizer opening the sim camera (it renders its scene first) has taken 10.7 s and missed a 10 s
// wait once. The guards stay below the ctest time-outs (600 s release, 900 s asan) so that a hang fails
// with the test's own message, not a kill.

#include <chrono>
#include <thread>

#include "daemon/daemon.h"

namespace ici::test {

inline constexpr std::chrono::seconds kScanHangGuard{480};
inline constexpr std::chrono::seconds kCameraOpenGuard{120};

// Waits until the daemon's camera is open; false when it is not within kCameraOpenGuard. Callers
// ASSERT on it, so that a test whose camera never opened stops there.
[[nodiscard]] inline bool waitCameraConnected(const ici::Daemon &daemon) {
  const auto until = std::chrono::steady_clock::now() + kCameraOpenGuard;
  while (!daemon.cameraConnected() && std::chrono::steady_clock::now() < until)
    std::this_thread::sleep_for(std::chrono::milliseconds(10));
  return daemon.cameraConnected();
}

} // namespace ici::test
