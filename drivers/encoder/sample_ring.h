#pragma once
// The last N position samples of an encoder, written by its sampling thread and read by any thread
// (the acquisition thread, per frame). Each slot carries a sequence number (a per-slot seqlock): the
// writer makes it odd while it writes and 2·(i+1) once sample i is complete, so a reader knows both
// that a slot is consistent and *which* sample it holds: one overwritten by a lapping writer is
// recognised and the answer is "too old" instead of a wrong position. Every field is an atomic, so
// the read races are defined behaviour (and clean under ThreadSanitizer).
// Single writer, any number of readers; allocation-free after construction, lock-free, wait-free reads.

#include <atomic>
#include <cstdint>
#include <memory>
#include <optional>

namespace ici {

class EncoderSampleRing {
public:
  struct Sample {
    int64_t monoNs = 0;
    double positionMm = 0.0;
  };

  // capacity is rounded up to a power of two (≥ 2).
  explicit EncoderSampleRing(size_t capacity = 4096) {
    size_t n = 2;
    while (n < capacity) n <<= 1;
    mask_ = n - 1;
    slots_ = std::make_unique<Slot[]>(n);
  }
  EncoderSampleRing(const EncoderSampleRing &) = delete;
  EncoderSampleRing &operator=(const EncoderSampleRing &) = delete;

  [[nodiscard]] size_t capacity() const { return mask_ + 1; }

  // Writer thread only. Samples must come in increasing time.
  void push(int64_t monoNs, double positionMm) {
    const uint64_t i = count_.load(std::memory_order_relaxed);
    Slot &s = slots_[i & mask_];
    s.seq.store(2 * i + 1, std::memory_order_relaxed);
    // Release stores instead of a release fence: a reader that sees either new field also sees the odd
    // sequence above (ThreadSanitizer cannot model fences, GCC refuses them under -fsanitize=thread).
    s.monoNs.store(monoNs, std::memory_order_release);
    s.positionMm.store(positionMm, std::memory_order_release);
    s.seq.store(2 * (i + 1), std::memory_order_release);
    count_.store(i + 1, std::memory_order_release);
  }

  // Samples pushed so far.
  [[nodiscard]] uint64_t count() const { return count_.load(std::memory_order_acquire); }

  // Sample i (0 = first ever), if it is still in the ring.
  [[nodiscard]] std::optional<Sample> at(uint64_t i) const {
    const Slot &s = slots_[i & mask_];
    const uint64_t expected = 2 * (i + 1);
    if (s.seq.load(std::memory_order_acquire) != expected) return std::nullopt;
    // Acquire loads instead of an acquire fence: the second sequence load cannot move before them.
    Sample out{s.monoNs.load(std::memory_order_acquire), s.positionMm.load(std::memory_order_acquire)};
    if (s.seq.load(std::memory_order_relaxed) != expected) return std::nullopt;
    return out;
  }

  [[nodiscard]] std::optional<Sample> newest() const {
    const uint64_t n = count();
    return n == 0 ? std::nullopt : at(n - 1);
  }

  // Linear interpolation at monoNs (see Encoder::positionAt). maxGapNs: two samples further apart
  // than this do not bracket (an outage); maxExtrapolateNs: how far past the newest sample to go.
  [[nodiscard]] std::optional<double> positionAt(int64_t monoNs, int64_t maxGapNs, int64_t maxExtrapolateNs) const {
    const uint64_t n = count();
    if (n < 2) return std::nullopt;
    const auto hi = at(n - 1);
    const auto lo = at(n - 2);
    if (!hi || !lo) return std::nullopt;
    if (monoNs >= hi->monoNs) {
      if (monoNs - hi->monoNs > maxExtrapolateNs || hi->monoNs - lo->monoNs > maxGapNs) return std::nullopt;
      return extend(*lo, *hi, monoNs);
    }
    // Binary search for the last sample at or before monoNs among those still held. The oldest
    // quarter of the ring is left out: the writer may be lapping it while we search.
    const uint64_t held = n < capacity() ? n : capacity() - capacity() / 4;
    uint64_t first = n - held; // candidates [first, n-1)
    const auto oldest = at(first);
    if (!oldest || monoNs < oldest->monoNs) return std::nullopt;
    uint64_t a = first, b = n - 1; // invariant: t(a) <= monoNs < t(b)
    while (b - a > 1) {
      const uint64_t m = a + (b - a) / 2;
      const auto sm = at(m);
      if (!sm) return std::nullopt;
      if (sm->monoNs <= monoNs) a = m;
      else b = m;
    }
    const auto sa = at(a);
    const auto sb = at(b);
    if (!sa || !sb || sb->monoNs - sa->monoNs > maxGapNs) return std::nullopt;
    return extend(*sa, *sb, monoNs);
  }

private:
  struct alignas(32) Slot {
    std::atomic<uint64_t> seq{0};
    std::atomic<int64_t> monoNs{0};
    std::atomic<double> positionMm{0.0};
  };

  static double extend(const Sample &a, const Sample &b, int64_t t) {
    const double dt = static_cast<double>(b.monoNs - a.monoNs);
    if (dt <= 0) return b.positionMm;
    return a.positionMm + (b.positionMm - a.positionMm) * (static_cast<double>(t - a.monoNs) / dt);
  }

  std::unique_ptr<Slot[]> slots_;
  size_t mask_ = 1;
  // Its own cache line: readers poll it, the writer bumps it once per sample.
  alignas(64) std::atomic<uint64_t> count_{0};
};

} // namespace ici
