#pragma once
// The camera interface (DESIGN §5): every backend (aravis, sim, replay) has the same lifecycle
//
//   open() → start() → grab()… → stop() → close()      (open() again after an error)
//
// and delivers each frame with the camera's own frame counter and exposure time stamp. grab() copies
// the pixels into a buffer the caller owns (a slot of the daemon's frame pool), so a backend never
// hands out memory that outlives the call and steady state allocates nothing.
// Thread-bound: one acquisition thread drives a Camera; health() alone may be called from any thread.

#include <chrono>
#include <cstdint>
#include <memory>
#include <optional>
#include <stdexcept>
#include <string>

#include <opencv2/core.hpp>

#include "core/scan.h"
#include "drivers/device.h"

namespace ici {

// A camera that cannot be opened or configured, or that failed while streaming. what() names the
// device and the cause in words a person can act on ("127.0.0.1: no GigE Vision device answers").
class CameraError : public std::runtime_error {
public:
  using std::runtime_error::runtime_error;
};

struct FrameMeta {
  int64_t frameId = 0;         // the camera's frame counter; gaps are dropped frames
  int64_t timestampNs = 0;     // exposure time stamp, camera clock (ns)
  int64_t hostTimestampNs = 0; // CLOCK_MONOTONIC when the frame reached the host (ns)
  // Middle of the exposure on CLOCK_MONOTONIC when the backend knows it (sim: the exposure it paced).
  // Empty for a camera on its own clock: the daemon estimates it from hostTimestampNs
  // (transport.exposure_delay_us). The encoder is interpolated at this time.
  std::optional<int64_t> exposureMonoNs;
  // Stage position at exposure when the camera itself knows it (replay: recorded; sim: the simulated
  // stage). Empty for a real camera: the transport source of the config supplies it.
  std::optional<double> transportMm;
  // Light that lit the frame when the backend knows it (replay, sim). The daemon checks it against the
  // strobe sequence; the sequence decides.
  std::optional<int> light;
};

// The meta of a frame whose record a finite source plays (replay, sim): counter, time stamp, position
// and light as recorded; hostNs = CLOCK_MONOTONIC at delivery.
inline FrameMeta recordedMeta(const FrameRecord &rec, int64_t hostNs) {
  FrameMeta m;
  m.frameId = rec.index;
  m.timestampNs = rec.timestampNs;
  m.hostTimestampNs = hostNs;
  m.transportMm = rec.transportMm;
  m.light = rec.light;
  return m;
}

enum class GrabStatus {
  Frame,       // dst and meta hold a complete frame
  Timeout,     // nothing arrived within the timeout; not an error by itself
  EndOfStream, // a finite source (replay, sim) has delivered its last frame
  Error,       // the device failed; lastError() says why; close() and open() again to recover
};

// Counters of the camera and its transport, monotonic since open(). Zero where a backend has no
// such counter (the sim camera loses no packets).
struct CameraHealth {
  bool connected = false;
  uint64_t framesCompleted = 0;  // complete frames delivered by grab()
  uint64_t framesIncomplete = 0; // buffers that arrived incomplete or failed (re-queued, not delivered)
  uint64_t underruns = 0;        // frames lost because no buffer was free
  uint64_t missingPackets = 0;
  uint64_t resentPackets = 0;
  uint64_t reconnects = 0; // successful open() calls after the first
  std::string lastError;   // empty when none
};

// What a finite source knows about the scan it plays: the geometry and the plan of ici-recon.
struct SourceScan {
  ScanInfo info;
  ScanPlan plan;
  int64_t frameCount = 0; // frames it will deliver (dropped ones excluded)
};

// The Device lifecycle (drivers/device.h) of a camera: open() connects and configures, start()/stop()
// stream one scan's frames, close() disconnects; the acquisition stage drives all four.
class Camera : public Device {
public:
  // Connects and configures the device. Throws CameraError naming the device and the cause.
  void open() override = 0;
  // Sensor size and bit depth (8 or 16); valid after open().
  [[nodiscard]] virtual Sensor sensor() const = 0;
  // Starts acquisition; the frame counter of the next frame is reported by grab().
  void start() override = 0;
  void stop() override = 0;
  void close() override = 0;

  // Waits up to `timeout` for the next complete frame and copies its pixels into dst, which the caller
  // has allocated as CV_8UC1 (bit depth 8) or CV_16UC1 (16) of sensor(). Never allocates once started.
  virtual GrabStatus grab(cv::Mat &dst, FrameMeta &meta, std::chrono::milliseconds timeout) = 0;

  [[nodiscard]] virtual std::string lastError() const = 0;
  // Thread-safe snapshot.
  [[nodiscard]] virtual CameraHealth health() const = 0;
  [[nodiscard]] DeviceHealth deviceHealth() const override;

  // Finite sources (replay, sim) describe the scan they play; a live camera returns nothing and the
  // daemon takes geometry, lights and sequence from its config.
  [[nodiscard]] virtual std::optional<SourceScan> sourceScan() const { return std::nullopt; }
};

} // namespace ici
