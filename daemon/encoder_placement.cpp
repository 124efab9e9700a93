#include "daemon/encoder_placement.h"

#include <cmath>

#include <fmt/format.h>

#include "core/clock.h"

namespace ici {

EncoderPlacement::EncoderPlacement(const Encoder &encoder, EncoderPlacementSettings settings)
    : encoder_(encoder), settings_(settings) {}

void EncoderPlacement::begin(double startMm, double frameStepMm) {
  startMm_ = startMm;
  stepMm_ = frameStepMm;
  haveOrigin_ = haveFirstPlaced_ = false;
}

EncoderPlacement::Placement EncoderPlacement::place(int64_t index, int64_t exposureNs) {
  if (!haveFirstPlaced_) {
    lastMm_ = startMm_;
    lastExposureNs_ = exposureNs;
    furthestMm_ = movedMm_ = startMm_; // where the first frame is placed
    movedIndex_ = index;
  }
  // The sample after the exposure is normally one poll period away: wait for it while the encoder is
  // fresh (bounded by transport.encoder.stale_ms).
  std::optional<double> p = encoder_.positionAt(exposureNs);
  const int64_t giveUpNs = monotonicNs() + settings_.staleNs;
  while (!p && encoder_.fresh() && monotonicNs() < giveUpNs) {
    sleepForNs(200'000);
    p = encoder_.positionAt(exposureNs);
  }
  const double nominalMm = lastMm_ + settings_.speedMmS * 1e-9 * static_cast<double>(exposureNs - lastExposureNs_);
  Placement out;
  if (p) {
    // The origin is set so that the first frame sits at the plan's start, and after a fallback run so
    // that the position continues from where the fallback left it.
    if (!haveOrigin_) {
      haveOrigin_ = true;
      out.originSet = true;
      originMm_ = *p - (haveFirstPlaced_ ? nominalMm - startMm_ : 0.0);
    }
    out.transportMm = startMm_ + (*p - originMm_);
    if (stepMm_ != 0.0) {
      const double dir = stepMm_ > 0.0 ? 1.0 : -1.0;
      const double step = std::abs(stepMm_);
      if (dir * (out.transportMm - furthestMm_) < -0.5 * step) {
        out.outcome = Outcome::Failed;
        out.why =
            fmt::format("encoder ran backwards: frame {} at {:.4f} mm, {:.4f} mm behind the furthest frame "
                        "(frame step {:.4f} mm; {})",
                        index, out.transportMm, std::abs(out.transportMm - furthestMm_), stepMm_, encoder_.status());
        return out;
      }
      if (dir * (out.transportMm - movedMm_) >= 0.1 * step) {
        movedMm_ = out.transportMm;
        movedIndex_ = index;
      } else if (settings_.stallFrames > 0 && index - movedIndex_ >= settings_.stallFrames) {
        out.outcome = Outcome::Failed;
        out.why = fmt::format("encoder frozen or stage stopped: frames {}..{} all within {:.4f} mm of {:.4f} mm "
                              "(transport.encoder.stall_frames {}; {})",
                              movedIndex_, index, 0.1 * step, movedMm_, settings_.stallFrames, encoder_.status());
        return out;
      }
      if (dir * (out.transportMm - furthestMm_) > 0.0) furthestMm_ = out.transportMm;
    }
  } else if (settings_.fallbackNominal) {
    out.outcome = Outcome::Fallback;
    out.transportMm = nominalMm;
    out.why = encoder_.status();
  } else {
    out.outcome = Outcome::Failed;
    out.why = "encoder lost: no position for frame " + std::to_string(index) + " (" + encoder_.status() + ")";
    return out;
  }
  haveFirstPlaced_ = true;
  lastMm_ = out.transportMm;
  lastExposureNs_ = exposureNs;
  return out;
}

} // namespace ici
