#pragma once
// One scan as it travels through the pipeline: identity, the reconstruction set-up fixed at start,
// counters every stage adds to, and the first fault any stage reports. Created by the controller; the
// rings carry a pointer to it next to each scan's Begin/End/Abort messages; it lives until every
// terminal stage (output, recorder) has finished with it. Thread-safe: counters are relaxed atomics;
// the fault text is written once under a mutex (a rare path, never per frame).

#include <atomic>
#include <cstdint>
#include <limits>
#include <map>
#include <mutex>
#include <string>
#include <vector>

#include "core/reconstructor.h"
#include "core/verdict.h"
#include "drivers/dds/publisher.h"

namespace ici {

// Fault codes (Modbus input register 3, status JSON, scan.json). 0 = none.
enum class FaultCode : uint16_t {
  None = 0,
  CameraLost = 1,        // the camera failed or vanished during a scan
  CameraTimeout = 2,     // no frame within scan.frame_timeout_s
  CameraUnavailable = 3, // start while the camera is not connected
  Overflow = 4,          // a ring or pool with policy `fault` was full
  Reconstruction = 5,    // the scan cannot be reconstructed (geometry, sequence)
  Output = 6,            // results could not be written (disk full, permissions)
  Record = 7,            // the raw scan could not be recorded
  Aborted = 8,           // abort command or daemon shutdown
  Internal = 9,
  EncoderLost = 10,      // transport.source encoder: no position for a frame (stale, disconnected)
  Strobe = 11,           // the strobe lines could not be driven for the scan
  Interrupted = 12,      // the daemon stopped during the scan (killed, crashed); set at the next start-up
  FramesLost = 13,       // more of the scan's frames were lost than scan.max_dropped_fraction allows
};

const char *faultName(FaultCode code);

// What the output stage wrote when the scan ended: the scan event at its end repeats it (DDS; the verdict
// is ScanContext::verdict, as the daemon reports it). Written
// by the output stage before it hands the scan's End to the publish stage (the ring orders it).
struct ScanOutcome {
  std::string status; // ok | failed | aborted
  std::string failure; // result.yaml's failure when not ok
  Grid grid;          // of the result
  bool normals = false;
  std::vector<std::string> lights;
  std::map<std::string, std::string> summary; // result.yaml's summary
  std::string scanJson;                       // scan.json as written
};

struct ScanContext {
  std::string id;
  uint32_t partId = 0;
  uint16_t recipeIndex = 0;  // Modbus holding 3 at start
  std::string recipeName;
  Tolerances tolerances;     // the recipe's, fixed at start
  ReconSetup setup;
  bool recording = false;
  int64_t startRealNs = 0; // CLOCK_REALTIME at start
  int64_t startMonoNs = 0; // CLOCK_MONOTONIC at start

  std::atomic<uint64_t> framesAcquired{0};   // complete frames from the camera during the scan
  std::atomic<uint64_t> framesDropped{0};    // by the pipeline (full ring or pool) plus gaps in the counter
  std::atomic<uint64_t> framesMatched{0};
  std::atomic<uint64_t> estimatesIntegrated{0};
  std::atomic<uint64_t> rowsClosed{0};
  std::atomic<uint64_t> tilesWritten{0};
  std::atomic<uint64_t> tgvSolves{0}, tgvIterations{0}; // TGV tile solves and their iterations in all
  std::atomic<uint64_t> tgvTilesHelped{0};              // of those solves, the ones an idle matcher ran
  // The finisher's cell counts (ReconStats; TileFinisher::normalsOnlyCells, normalOutliers, unanchoredCells);
  // −1 until the TGV stage has finished the scan.
  std::atomic<int64_t> normalsOnlyCells{-1}, normalOutliers{-1}, unanchoredCells{-1};
  std::atomic<double> tgvGapMedian{std::numeric_limits<double>::quiet_NaN()}; // with a gap tolerance only
  std::atomic<uint64_t> framesRecorded{0};
  std::atomic<uint64_t> recordDropped{0};
  std::atomic<uint64_t> lightMismatches{0}; // frames whose reported light differs from the sequence
  std::atomic<uint64_t> encoderFallbackFrames{0}; // transport.encoder.fallback nominal: frames placed by speed
  std::atomic<double> encoderOriginMm{0.0};       // encoder position of the scan's first frame
  std::atomic<uint64_t> tilesPublished{0};  // sent over DDS
  std::atomic<uint64_t> tilesUnpublished{0}; // not sent: the publisher's queue was full or a write timed out
  std::atomic<int64_t> acquisitionEndMonoNs{0};
  std::atomic<int64_t> rows{0};             // grid rows closed (set by the TGV stage at the end)
  std::atomic<int> terminalStagesLeft{0};   // output (+ recorder, + publish): the last one to finish reports the scan
  ScanOutcome outcome;                      // see ScanOutcome

  // Written by the output stage when it assembles the result, before it decrements terminalStagesLeft
  // (whose read-modify-write orders it before the scan-finished callback, which reads it). A stage that
  // fails the scan later (the recorder) makes it moot: the daemon then reports the failed-scan verdict.
  Verdict verdict;

  void fail(FaultCode code, const std::string &why) {
    std::lock_guard lock(mutex_);
    if (code_ != FaultCode::None) return; // the first cause is the one that counts
    code_ = code;
    failure_ = why;
    failed_.store(true, std::memory_order_release);
  }
  [[nodiscard]] bool failed() const { return failed_.load(std::memory_order_acquire); }
  [[nodiscard]] FaultCode code() const {
    std::lock_guard lock(mutex_);
    return code_;
  }
  [[nodiscard]] std::string failure() const {
    std::lock_guard lock(mutex_);
    return failure_;
  }

private:
  mutable std::mutex mutex_;
  FaultCode code_ = FaultCode::None;
  std::string failure_;
  std::atomic<bool> failed_{false};
};

} // namespace ici
