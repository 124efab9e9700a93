#pragma once
// The one definition of "which light fires for camera frame counter n", shared by the strobe drivers
// (which set the lines) and the demux (which sorts the frames): light = pattern[(n - origin) mod len].
// The light follows the counter, never the arrival order, so a dropped or late frame shifts nothing.
// Value type; thread-safe to read.

#include <cstdint>
#include <utility>
#include <vector>

#include "core/light_sequence.h"

namespace ici {

class StrobeSequence {
public:
  // pattern[i]: light fired for counters ≡ origin + i (mod pattern.size()). originCounter: the frame
  // counter the pattern starts at (0 = a controller that follows the camera's counter; the first
  // frame of the acquisition for one restarted with it, see geometry.sequence_origin).
  explicit StrobeSequence(std::vector<int> pattern, int64_t originCounter = 0)
      : lights_(std::move(pattern)), originCounter_(originCounter) {}
  StrobeSequence(LightSequence lights, int64_t originCounter) : lights_(std::move(lights)), originCounter_(originCounter) {}

  [[nodiscard]] int lightFor(int64_t frameCounter) const { return lights_.lightOf(frameCounter - originCounter_); }
  // Position of the frame within its own light's stack (LightSequence::ordinalOf from the origin).
  [[nodiscard]] int64_t ordinalFor(int64_t frameCounter) const { return lights_.ordinalOf(frameCounter - originCounter_); }
  [[nodiscard]] int period() const { return lights_.period(); }
  [[nodiscard]] int64_t originCounter() const { return originCounter_; }
  [[nodiscard]] const LightSequence &lights() const { return lights_; }

private:
  LightSequence lights_;
  int64_t originCounter_ = 0;
};

} // namespace ici
