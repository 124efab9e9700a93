#pragma once
// A fixed set of objects built once at start-up and lent out by handle (DESIGN §5: the rings carry
// handles into preallocated pools, never pixels by value). The daemon pools camera frames
// (FramePool) and per-frame estimate buffers this way.
//
// A slot is reference counted: tryAcquire() lends a free slot with one reference; a holder that hands
// the same slot to a second consumer calls retain() first, and every holder calls release() once. The
// slot is free again when the count drops to zero, and only then does tryAcquire() give it out again.
//
// Thread-safety: tryAcquire() from one thread at a time (the stage that fills slots). retain() and
// release() from any thread that holds a reference, concurrently. at() from the thread that holds a
// reference to that slot: the pool does not synchronise access to the object itself; the ring that
// carries the handle does (its release/acquire orders the writes of the producer before the reads of
// the consumer), and the release() → tryAcquire() handover orders the last holder's accesses before
// the next fill. capacity() and available() from any thread.
// Steady state: acquire, retain and release allocate, lock and throw nothing; each slot's count is on
// its own cache line so releasers of different slots never contend.

#include <atomic>
#include <cassert>
#include <concepts>
#include <cstddef>
#include <cstdint>
#include <memory>
#include <optional>
#include <stdexcept>
#include <string>
#include <type_traits>
#include <utility>
#include <vector>

#include "core/cache_line.h"
#include "core/doorbell.h"

namespace ici {

using PoolHandle = uint32_t;

template <typename T>
class SlotPool {
public:
  // Builds `count` objects (1..kMaxSlots) with make(index), here and never again. Throws
  // std::invalid_argument for a count outside that range; whatever make() throws propagates.
  static constexpr uint32_t kMaxSlots = 1u << 20;

  template <typename Make>
    requires std::invocable<Make &, PoolHandle> &&
             std::constructible_from<T, std::invoke_result_t<Make &, PoolHandle>>
  SlotPool(uint32_t count, Make &&make) : counts_(std::make_unique<Count[]>(checkedCount(count))) {
    objects_.reserve(count);
    for (PoolHandle h = 0; h < count; ++h) {
      objects_.emplace_back(make(h));
    }
  }

  SlotPool(const SlotPool &) = delete;
  SlotPool &operator=(const SlotPool &) = delete;
  SlotPool(SlotPool &&) = delete;
  SlotPool &operator=(SlotPool &&) = delete;

  // Acquiring thread only. A free slot holding one reference, or nullopt when every slot is lent.
  // The search starts after the slot handed out last, so slots come round in turn (a FIFO pipeline
  // then finds the next slot free at the first look) and the cost is one load per busy slot passed.
  [[nodiscard]] std::optional<PoolHandle> tryAcquire() noexcept {
    const auto n = static_cast<PoolHandle>(objects_.size());
    for (PoolHandle i = 0; i < n; ++i) {
      PoolHandle h = cursor_ + i;
      if (h >= n) {
        h -= n;
      }
      // Acquire pairs with the last release(): that holder's accesses happen before our reuse.
      if (counts_[h].refs.load(std::memory_order_acquire) == 0) {
        // A free slot is touched by nobody else (releasing it again would be a holder's bug), so a
        // plain store is enough; the ring that carries the handle publishes it.
        counts_[h].refs.store(1, std::memory_order_relaxed);
        cursor_ = h + 1 == n ? 0 : h + 1;
        return h;
      }
    }
    return std::nullopt;
  }

  // A holder of `h` adds a reference for a second consumer (before handing the handle to it).
  void retain(PoolHandle h) noexcept {
    assert(h < objects_.size());
    // Relaxed, as for shared_ptr copies: the caller's own reference keeps the slot alive, and the
    // handover to the other consumer goes through a ring that orders it.
    [[maybe_unused]] const uint32_t before = counts_[h].refs.fetch_add(1, std::memory_order_relaxed);
    assert(before > 0 && "retain() of a slot nobody holds");
  }

  // A holder of `h` drops its reference; the last one frees the slot. Any thread.
  void release(PoolHandle h) noexcept {
    assert(h < objects_.size());
    // Release: this holder's accesses happen before the next tryAcquire() that sees zero. (Acquire is
    // not needed: the pool runs no destructor or cleanup when the count reaches zero.)
    const uint32_t before = counts_[h].refs.fetch_sub(1, std::memory_order_release);
    assert(before > 0 && "release() of a free slot (double release)");
    if (before == 1 && bell_) bell_->ring(); // the acquirer may sleep until a slot is free
  }

  // The object of slot `h`, for a thread that holds a reference to it.
  [[nodiscard]] T &at(PoolHandle h) noexcept {
    assert(h < objects_.size());
    return objects_[h];
  }
  [[nodiscard]] const T &at(PoolHandle h) const noexcept {
    assert(h < objects_.size());
    return objects_[h];
  }

  // Before the threads start: the doorbell that release() rings when it frees a slot (nullptr: none).
  void setDoorbell(Doorbell *bell) noexcept { bell_ = bell; }

  [[nodiscard]] uint32_t capacity() const noexcept { return static_cast<uint32_t>(objects_.size()); }
  // Any thread. Free slots at some moment during the call (a scan of the counts: for monitoring, not
  // for deciding whether tryAcquire() will succeed).
  [[nodiscard]] uint32_t available() const noexcept {
    uint32_t n = 0;
    for (std::size_t h = 0; h < objects_.size(); ++h) {
      n += counts_[h].refs.load(std::memory_order_relaxed) == 0 ? 1 : 0;
    }
    return n;
  }
  // Any thread. References held on `h` at some moment during the call (tests, diagnostics).
  [[nodiscard]] uint32_t useCount(PoolHandle h) const noexcept {
    assert(h < objects_.size());
    return counts_[h].refs.load(std::memory_order_relaxed);
  }

private:
  struct alignas(kCacheLineBytes) Count {
    std::atomic<uint32_t> refs{0};
  };
  static_assert(sizeof(Count) == kCacheLineBytes);

  static std::size_t checkedCount(uint32_t count) {
    if (count == 0 || count > kMaxSlots) {
      throw std::invalid_argument("SlotPool: " + std::to_string(count) + " slots outside 1.." +
                                  std::to_string(kMaxSlots));
    }
    return count;
  }

  std::unique_ptr<Count[]> counts_;
  std::vector<T> objects_;
  PoolHandle cursor_ = 0; // acquiring thread only: where the next search starts
  Doorbell *bell_ = nullptr;
};

} // namespace ici
