#pragma once
// The stage controller's position over Modbus TCP (libmodbus, wrapped here only): a thread polls the
// int32 position register (high word first) at poll_hz, unwraps counter overflow into int64 so the
// position stays continuous, stamps each sample with the midpoint of request and response on
// CLOCK_MONOTONIC and pushes it into a ring that positionAt() interpolates. Any failed request closes
// the connection; the thread reconnects on its own (every kReconnectMs) and counts it.
// Thread-safe (see Encoder).

#include <atomic>
#include <cstdint>
#include <mutex>
#include <string>
#include <thread>

#include "drivers/encoder/encoder.h"
#include "drivers/encoder/encoder_config.h"
#include "drivers/encoder/sample_ring.h"

namespace ici {

// Unwraps a 32-bit counter into a continuous 64-bit count: a step is taken as the shortest way round
// (the counter cannot move 2^31 counts between two samples). Thread-bound value type.
class CounterUnwrapper {
public:
  int64_t update(uint32_t raw) {
    if (!started_) {
      started_ = true;
      value_ = static_cast<int32_t>(raw);
    } else {
      value_ += static_cast<int32_t>(raw - last_); // modular difference, signed
    }
    last_ = raw;
    return value_;
  }
  [[nodiscard]] bool started() const { return started_; }

private:
  bool started_ = false;
  uint32_t last_ = 0;
  int64_t value_ = 0;
};

class ModbusEncoder final : public Encoder {
public:
  static constexpr int kReconnectMs = 20;
  static constexpr int64_t kMaxExtrapolateNs = 5'000'000;

  explicit ModbusEncoder(EncoderConfig config, size_t ringCapacity = 4096);
  ~ModbusEncoder() override;

  void start() override;
  void stop() override;
  [[nodiscard]] std::optional<double> positionAt(int64_t monoNs) const override;
  [[nodiscard]] EncoderHealth health() const override;
  [[nodiscard]] std::string status() const override;
  [[nodiscard]] bool fresh() const override;

  [[nodiscard]] const std::string &endpoint() const { return endpoint_; }

private:
  void pollLoop();
  void fail(const std::string &what);

  EncoderConfig config_;
  std::string endpoint_; // "host:port" for messages
  EncoderSampleRing ring_;
  int64_t staleNs_;

  std::atomic<bool> running_{false};
  std::thread thread_;
  std::atomic<bool> connected_{false};
  std::atomic<uint64_t> errors_{0}, reconnects_{0}, discarded_{0};
  std::atomic<double> roundTripUsMax_{0.0};
  std::atomic<int64_t> lastErrorNs_{0}; // CLOCK_MONOTONIC of the last failure
  mutable std::mutex errorMutex_; // the error path and health() only
  std::string lastError_;
};

} // namespace ici
