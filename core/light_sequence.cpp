#include "core/light_sequence.h"

#include <algorithm>
#include <stdexcept>

#include "core/scan.h"

namespace ici {
namespace {

int64_t floorMod(int64_t a, int64_t m) { return ((a % m) + m) % m; }
int64_t floorDiv(int64_t a, int64_t m) { return (a - floorMod(a, m)) / m; }

} // namespace

LightSequence::LightSequence(std::vector<int> pattern) : pattern_(std::move(pattern)) {
  if (pattern_.empty()) throw std::invalid_argument("light sequence: empty pattern");
  const int maxLight = *std::max_element(pattern_.begin(), pattern_.end());
  if (*std::min_element(pattern_.begin(), pattern_.end()) < 0)
    throw std::invalid_argument("light sequence: negative light index");
  count_.assign(static_cast<size_t>(maxLight + 1), 0);
  rank_.resize(pattern_.size());
  for (size_t i = 0; i < pattern_.size(); ++i) rank_[i] = count_[static_cast<size_t>(pattern_[i])]++;
}

std::optional<LightSequence> LightSequence::infer(const std::vector<FrameRecord> &frames, int lightCount,
                                                  std::string *why) {
  constexpr int kMaxPeriod = 64;
  for (int period = 1; period <= kMaxPeriod; ++period) {
    std::vector<int> pattern(static_cast<size_t>(period), -1);
    bool ok = true;
    for (const auto &f : frames) {
      int &slot = pattern[static_cast<size_t>(floorMod(f.index, period))];
      if (slot < 0) {
        slot = f.light;
      } else if (slot != f.light) {
        ok = false;
        break;
      }
    }
    if (!ok) continue;
    // Slots never observed (all their frames dropped) get the light that keeps the sequence
    // round-robin when possible; they carry no frames so the choice only affects ordinals.
    for (int i = 0; i < period; ++i) {
      if (pattern[static_cast<size_t>(i)] < 0) pattern[static_cast<size_t>(i)] = i % std::max(lightCount, 1);
    }
    return LightSequence(std::move(pattern));
  }
  if (why) *why = "frame lights do not follow a periodic strobe sequence (period <= 64)";
  return std::nullopt;
}

int LightSequence::lightOf(int64_t frameIndex) const {
  return pattern_[static_cast<size_t>(floorMod(frameIndex, period()))];
}

int64_t LightSequence::ordinalOf(int64_t frameIndex) const {
  const int64_t slot = floorMod(frameIndex, period());
  const int light = pattern_[static_cast<size_t>(slot)];
  return floorDiv(frameIndex, period()) * count_[static_cast<size_t>(light)] + rank_[static_cast<size_t>(slot)];
}

int LightSequence::perPeriod(int light) const {
  return light >= 0 && light < static_cast<int>(count_.size()) ? count_[static_cast<size_t>(light)] : 0;
}

} // namespace ici
