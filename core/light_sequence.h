#pragma once
// The strobe sequence: which light fires for which camera frame counter (DESIGN §4.1). The light of a
// frame and its position within its light's stack come from the frame counter, never from arrival
// order, so a dropped frame shifts nothing. Value type; thread-safe to read.

#include <cstdint>
#include <optional>
#include <string>
#include <vector>

namespace ici {

struct FrameRecord; // core/scan.h (which includes this header: its ScanPlan holds a LightSequence)

class LightSequence {
public:
  // pattern[i] = light fired for frame counters ≡ i (mod pattern.size()).
  explicit LightSequence(std::vector<int> pattern);

  // Infers the shortest periodic pattern consistent with every record (period ≤ 64). Returns nullopt
  // and sets `why` if no period fits (a scan whose lights do not follow a periodic sequence).
  static std::optional<LightSequence> infer(const std::vector<FrameRecord> &frames, int lightCount,
                                            std::string *why = nullptr);

  [[nodiscard]] int period() const { return static_cast<int>(pattern_.size()); }
  [[nodiscard]] int lightOf(int64_t frameIndex) const;
  // Position of a frame within the stack of its own light: consecutive frames of one light have
  // consecutive ordinals, whether or not the frames in between exist.
  [[nodiscard]] int64_t ordinalOf(int64_t frameIndex) const;
  // Frames of `light` per period.
  [[nodiscard]] int perPeriod(int light) const;
  [[nodiscard]] const std::vector<int> &pattern() const { return pattern_; }

private:
  std::vector<int> pattern_;
  std::vector<int> rank_;  // rank_[i]: how many earlier slots of the period fire the same light
  std::vector<int> count_; // count_[light]: slots per period
};

} // namespace ici
