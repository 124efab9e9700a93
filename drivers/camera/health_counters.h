#pragma once
// The counters behind Camera::health(), shared by the backends: written by the acquisition thread,
// read by any thread. Counters are relaxed atomics (a snapshot need not be consistent across fields);
// the error text sits behind a mutex that only the error path and health() take.
// Thread-safe.

#include <atomic>
#include <cstdint>
#include <mutex>
#include <string>

#include "drivers/camera/camera.h"

namespace ici::camera_detail {

class HealthCounters {
public:
  std::atomic<bool> connected{false};
  std::atomic<uint64_t> framesCompleted{0};
  std::atomic<uint64_t> framesIncomplete{0};
  std::atomic<uint64_t> underruns{0};
  std::atomic<uint64_t> missingPackets{0};
  std::atomic<uint64_t> resentPackets{0};
  std::atomic<uint64_t> reconnects{0};

  void add(std::atomic<uint64_t> &counter, uint64_t n = 1) { counter.fetch_add(n, std::memory_order_relaxed); }

  void setError(std::string message) {
    const std::lock_guard lock(mutex_);
    lastError_ = std::move(message);
  }
  void clearError() {
    const std::lock_guard lock(mutex_);
    lastError_.clear();
  }
  [[nodiscard]] std::string error() const {
    const std::lock_guard lock(mutex_);
    return lastError_;
  }

  [[nodiscard]] CameraHealth snapshot() const {
    CameraHealth h;
    h.connected = connected.load(std::memory_order_relaxed);
    h.framesCompleted = framesCompleted.load(std::memory_order_relaxed);
    h.framesIncomplete = framesIncomplete.load(std::memory_order_relaxed);
    h.underruns = underruns.load(std::memory_order_relaxed);
    h.missingPackets = missingPackets.load(std::memory_order_relaxed);
    h.resentPackets = resentPackets.load(std::memory_order_relaxed);
    h.reconnects = reconnects.load(std::memory_order_relaxed);
    h.lastError = error();
    return h;
  }

private:
  mutable std::mutex mutex_;
  std::string lastError_;
};

} // namespace ici::camera_detail
