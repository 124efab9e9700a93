#pragma once
// The encoder interface (DESIGN §6 transport.source: encoder): a stage position sampled on the host's
// CLOCK_MONOTONIC, so that each camera frame gets the transport position at its own time stamp.
//
//   start() → positionAt(t)… / health() / status() → stop()
//
// A backend samples on its own thread into an EncoderSampleRing and reconnects on its own; readers
// interpolate between the samples around a time. Where the samples cannot say (too old, too new, a gap
// of an outage) positionAt() says nothing rather than a stale constant.
// Thread-safe: start()/stop() from the owning thread; positionAt(), health(), status() from any thread.

#include <cstdint>
#include <optional>
#include <stdexcept>
#include <string>

#include "drivers/device.h"

namespace ici {

class EncoderError : public std::runtime_error {
public:
  using std::runtime_error::runtime_error;
};

struct EncoderHealth {
  bool connected = false;  // the transport to the controller is up
  bool stale = true;       // no fresh sample within stale_ms (or none yet)
  uint64_t samples = 0;    // samples taken since start()
  uint64_t errors = 0;     // failed requests and connection attempts
  uint64_t discarded = 0;  // answers slower than max_round_trip_us, not used
  uint64_t reconnects = 0; // connections re-established after a failure
  int64_t ageMs = -1;      // since the newest sample; -1 = no sample yet
  double positionMm = 0.0; // newest sample (valid when samples > 0)
  double roundTripUsMax = 0.0; // worst request/response time seen (the time-stamp uncertainty is half)
  std::string lastError;   // the last failure, in words; kept after recovery
};

// The Device lifecycle (drivers/device.h) of an encoder: open() and close() have nothing to do (the
// sampling thread connects and reconnects on its own); start() and stop() run that thread.
class Encoder : public Device {
public:
  // Starts the sampling thread (connecting is its job: start() itself does not fail on a dead peer).
  void start() override = 0;
  // Stops and joins the sampling thread; positionAt() keeps answering from the samples taken.
  void stop() override = 0;

  // Position in mm at CLOCK_MONOTONIC time monoNs: linear between the two samples around it;
  // extrapolated at most a few ms past the newest; nullopt when too old for the ring, beyond the
  // extrapolation limit, or inside a gap longer than stale_ms. Allocation-free and lock-free.
  [[nodiscard]] virtual std::optional<double> positionAt(int64_t monoNs) const = 0;

  [[nodiscard]] virtual EncoderHealth health() const = 0;
  // One line for logs and health: "encoder 127.0.0.1:5020: ok, 1000 samples/s" or the failure
  // ("encoder 127.0.0.1:5020: no answer for 120 ms (last error: Connection refused)").
  [[nodiscard]] virtual std::string status() const = 0;
  // True when a fresh sample exists (health().stale == false), without building the health snapshot.
  [[nodiscard]] virtual bool fresh() const = 0;
  [[nodiscard]] DeviceHealth deviceHealth() const override { return {!health().stale, status()}; }
};

} // namespace ici
