#pragma once
// The simulated twin of ModbusEncoder: a thread samples a scripted position (a function of the time
// since start()) at poll_hz into the same ring, so readers see the same interpolation, extrapolation
// limit and staleness as with a real stage. setAnswering(false) simulates a controller that stops
// answering (samples stop; the encoder goes stale after stale_ms), true brings it back.
// Thread-safe (see Encoder); the profile function is called on the sampling thread only.

#include <atomic>
#include <functional>
#include <string>
#include <thread>

#include "drivers/encoder/encoder.h"
#include "drivers/encoder/sample_ring.h"

namespace ici {

class SimEncoder final : public Encoder {
public:
  // mm as a function of seconds since start().
  using Profile = std::function<double(double seconds)>;

  static Profile constantSpeed(double speedMmS, double startMm = 0.0) {
    return [=](double t) { return startMm + speedMmS * t; };
  }

  explicit SimEncoder(Profile profile, double pollHz = 1000.0, int staleMs = 50, size_t ringCapacity = 4096);
  ~SimEncoder() override;

  void start() override;
  void stop() override;
  [[nodiscard]] std::optional<double> positionAt(int64_t monoNs) const override;
  [[nodiscard]] EncoderHealth health() const override;
  [[nodiscard]] std::string status() const override;
  [[nodiscard]] bool fresh() const override;

  void setAnswering(bool answering) { answering_.store(answering, std::memory_order_relaxed); }
  // CLOCK_MONOTONIC of start() (the profile's t = 0); 0 before start().
  [[nodiscard]] int64_t startNs() const { return startNs_.load(std::memory_order_acquire); }

private:
  void sampleLoop();

  Profile profile_;
  double pollHz_;
  int64_t staleNs_;
  EncoderSampleRing ring_;
  std::atomic<bool> running_{false};
  std::atomic<bool> answering_{true};
  std::atomic<int64_t> startNs_{0};
  std::thread thread_;
};

} // namespace ici
