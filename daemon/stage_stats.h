#pragma once
// Per-stage counters of the pipeline (issue: frames in/out, drops, ring high-water mark, latency
// p50/p99). Each counter has one writer (its stage thread) and any number of readers (status, health):
// relaxed atomics, no locks, no allocation.

#include <array>
#include <atomic>
#include <cmath>
#include <cstdint>
#include <string>
#include <vector>

namespace ici {

// Latency histogram with buckets growing by 2^(1/4) from 1 µs (≈ 19% resolution up to ~ 4.5 hours).
class LatencyHistogram {
public:
  static constexpr int kBuckets = 128;

  void record(int64_t ns) noexcept {
    const double us = std::max(1.0, static_cast<double>(ns) / 1e3);
    const int b = std::min(kBuckets - 1, static_cast<int>(4.0 * std::log2(us)));
    buckets_[static_cast<size_t>(b)].fetch_add(1, std::memory_order_relaxed);
    count_.fetch_add(1, std::memory_order_relaxed);
  }
  [[nodiscard]] uint64_t count() const noexcept { return count_.load(std::memory_order_relaxed); }
  // Upper edge of the bucket holding quantile q, in ms; 0 when empty.
  [[nodiscard]] double quantileMs(double q) const noexcept {
    const uint64_t n = count();
    if (n == 0) return 0.0;
    const auto target = static_cast<uint64_t>(std::ceil(q * static_cast<double>(n)));
    uint64_t seen = 0;
    for (int b = 0; b < kBuckets; ++b) {
      seen += buckets_[static_cast<size_t>(b)].load(std::memory_order_relaxed);
      if (seen >= target) return std::exp2((b + 1) / 4.0) / 1e3;
    }
    return std::exp2(kBuckets / 4.0) / 1e3;
  }
  void reset() noexcept {
    for (auto &b : buckets_) b.store(0, std::memory_order_relaxed);
    count_.store(0, std::memory_order_relaxed);
  }

private:
  std::array<std::atomic<uint64_t>, kBuckets> buckets_{};
  std::atomic<uint64_t> count_{0};
};

struct StageStats {
  std::string name;
  std::atomic<uint64_t> in{0};
  std::atomic<uint64_t> out{0};
  std::atomic<uint64_t> drops{0};
  LatencyHistogram latency; // time an item spends in this stage's work
  std::atomic<uint64_t> ringHighWater{0}; // of the stage's input ring(s)

  explicit StageStats(std::string n) : name(std::move(n)) {}
  void bump(std::atomic<uint64_t> &c, uint64_t n = 1) noexcept { c.fetch_add(n, std::memory_order_relaxed); }
};

// A stage's counters at one moment (status, scan.json).
struct StageSnapshot {
  std::string name;
  uint64_t in = 0, out = 0, drops = 0;
  uint64_t ringHighWater = 0;
  double latencyP50Ms = 0.0, latencyP99Ms = 0.0;
};

[[nodiscard]] inline StageSnapshot snapshotOf(const StageStats &s) {
  return {s.name,
          s.in.load(),
          s.out.load(),
          s.drops.load(),
          s.ringHighWater.load(),
          s.latency.quantileMs(0.5),
          s.latency.quantileMs(0.99)};
}

// [{"name":..,"in":..,"out":..,"drops":..,"ring_high_water":..,"latency_p50_ms":..,"latency_p99_ms":..},...]
std::string stagesJson(const std::vector<StageSnapshot> &stages);

} // namespace ici
