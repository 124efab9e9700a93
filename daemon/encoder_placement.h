#pragma once
// Frame placement by the stage encoder (transport.source: encoder; docs/encoder.md): each frame's
// transport position is the encoder's at the frame's exposure (host CLOCK_MONOTONIC), relative to the
// scan's first frame, which sits at the plan's start. It also watches the motion: a stage that runs
// backwards reaches grid rows already closed, and a frozen counter puts a moving part in one place; both
// would make a wrong result look complete, so both fail the scan. Without a position, the fallback
// (transport.encoder.fallback: nominal) places the frame at transport.speed_mm_s from the last one, and
// the encoder's origin is set so that positions continue from there once it answers again.
//
// Thread: the acquisition thread (one instance per pipeline, begin() per scan).

#include <cstdint>
#include <optional>
#include <string>

#include "drivers/encoder/encoder.h"

namespace ici {

struct EncoderPlacementSettings {
  double speedMmS = 100.0;      // transport.speed_mm_s: the fallback's speed
  bool fallbackNominal = false; // transport.encoder.fallback == nominal
  int64_t staleNs = 50'000'000; // transport.encoder.stale_ms: how long to wait for the sample after an exposure
  int stallFrames = 16;         // transport.encoder_stall_frames (0: never)
};

class EncoderPlacement {
public:
  enum class Outcome {
    Placed,   // from the encoder
    Fallback, // no position: placed at the nominal speed (why: the encoder's status)
    Failed,   // the scan must fail (why: the reason, in words)
  };
  struct Placement {
    Outcome outcome = Outcome::Placed;
    double transportMm = 0.0;
    std::string why;
    bool originSet = false; // this frame set the encoder origin (originMm() has it from now on)
  };

  EncoderPlacement(const Encoder &encoder, EncoderPlacementSettings settings);

  // A new scan: its first frame sits at startMm; frameStepMm (signed) is the plan's step between frames.
  void begin(double startMm, double frameStepMm);
  // Frame `index` exposed at exposureNs (CLOCK_MONOTONIC). Waits at most stale_ms for the sample after
  // the exposure while the encoder is fresh.
  Placement place(int64_t index, int64_t exposureNs);
  // The encoder position of the scan's first frame (set by the first frame the encoder placed).
  [[nodiscard]] std::optional<double> originMm() const {
    return haveOrigin_ ? std::optional<double>(originMm_) : std::nullopt;
  }

private:
  const Encoder &encoder_;
  EncoderPlacementSettings settings_;
  double startMm_ = 0.0, stepMm_ = 0.0;
  bool haveOrigin_ = false, haveFirstPlaced_ = false;
  double originMm_ = 0.0;
  double lastMm_ = 0.0; // the last placed frame (the fallback continues from it)
  int64_t lastExposureNs_ = 0;
  // Motion checks: the furthest position along the plan's direction, and where and since which frame the
  // position last moved on by a tenth of a step.
  double furthestMm_ = 0.0, movedMm_ = 0.0;
  int64_t movedIndex_ = 0;
};

} // namespace ici
