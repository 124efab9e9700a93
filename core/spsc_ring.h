#pragma once
// A bounded lock-free single-producer / single-consumer ring (DESIGN §5: the stages of the pipeline
// hand each other handles into preallocated pools through these). Same idea as rigtorp/SPSCQueue and
// the LMAX Disruptor's ring: all memory is taken in the constructor, each index lives on its own
// cache line, and each side keeps a private copy of the other side's index so that it only touches
// the other side's line when its copy says the ring is full (producer) or empty (consumer).
//
// Indices run free (they count every push and pop since construction and are never wrapped; 2^64
// pushes do not happen), so occupancy is simply head - tail and no slot is kept spare. The storage
// is the capacity rounded up to a power of two so that a slot is found with a mask, but the ring
// holds exactly capacity() items: the configured depth is the depth you get.
//
// Thread-safety: exactly one producer thread (tryPush, tryEmplace) and one consumer thread (tryPop,
// front/popFront) at a time; size(), empty(), capacity() and highWaterMark() may be called from any
// thread. Construction and destruction are not concurrent with anything.
// Steady state: push and pop allocate nothing, lock nothing and throw nothing (T's copy, move and
// destructor must be noexcept; T is meant to be a small handle, an index into a pool).

#include <atomic>
#include <cassert>
#include <cstddef>
#include <cstdint>
#include <new>
#include <stdexcept>
#include <string>
#include <type_traits>
#include <utility>

#include "core/cache_line.h"

namespace ici {

template <typename T>
class SpscRing {
  static_assert(std::is_nothrow_destructible_v<T>, "steady state throws nothing");
  static_assert(std::is_nothrow_move_constructible_v<T> && std::is_nothrow_move_assignable_v<T>,
                "tryPop moves the item out; it must not throw");
  static_assert(alignof(T) <= kCacheLineBytes, "slots are laid out in cache-line-aligned storage");

public:
  // The largest capacity accepted; keeps the rounded-up storage size far from overflow.
  static constexpr std::size_t kMaxCapacity = std::size_t{1} << 30;

  // Allocates the storage for `capacity` items (1..kMaxCapacity). Throws std::invalid_argument
  // outside that range: the depth comes from the config and start-up fails loudly.
  explicit SpscRing(std::size_t capacity)
      : capacity_(checkedCapacity(capacity)), mask_(storageSlots(capacity_) - 1),
        storageBytes_(roundUp(storageSlots(capacity_) * sizeof(T), kCacheLineBytes)),
        // Whole cache lines, aligned: the first and last slots share no line with neighbouring heap
        // objects, so nothing else in the process false-shares with the ring.
        slots_(static_cast<T *>(::operator new(storageBytes_, std::align_val_t{kCacheLineBytes}))) {
    // Three lines: the constants, the producer's, the consumer's (see the members).
    static_assert(alignof(SpscRing) == kCacheLineBytes && sizeof(SpscRing) == 3 * kCacheLineBytes);
  }

  ~SpscRing() {
    const std::size_t head = producer_.head.load(std::memory_order_acquire);
    for (std::size_t i = consumer_.tail.load(std::memory_order_acquire); i != head; ++i) {
      slots_[i & mask_].~T();
    }
    ::operator delete(slots_, storageBytes_, std::align_val_t{kCacheLineBytes});
  }

  SpscRing(const SpscRing &) = delete;
  SpscRing &operator=(const SpscRing &) = delete;
  SpscRing(SpscRing &&) = delete;
  SpscRing &operator=(SpscRing &&) = delete;

  // Producer only. Constructs an item in place; false (and nothing constructed) when the ring is full.
  template <typename... Args>
    requires std::is_nothrow_constructible_v<T, Args &&...>
  [[nodiscard]] bool tryEmplace(Args &&...args) noexcept {
    const std::size_t head = producer_.head.load(std::memory_order_relaxed);
    if (head - producer_.tailCache == capacity_) {
      // Looks full: only now look at the consumer's line. Acquire pairs with the consumer's release
      // store of tail, so its destruction of the slot happens before we construct into it.
      producer_.tailCache = consumer_.tail.load(std::memory_order_acquire);
      if (head - producer_.tailCache == capacity_) {
        return false;
      }
    }
    ::new (static_cast<void *>(slots_ + (head & mask_))) T(std::forward<Args>(args)...);
    // Release: the constructed item is visible to the consumer once it sees the new head.
    producer_.head.store(head + 1, std::memory_order_release);
    noteOccupancy(head + 1);
    return true;
  }

  [[nodiscard]] bool tryPush(const T &item) noexcept
    requires std::is_nothrow_copy_constructible_v<T>
  {
    return tryEmplace(item);
  }
  [[nodiscard]] bool tryPush(T &&item) noexcept { return tryEmplace(std::move(item)); }

  // Consumer only. Moves the oldest item into `out`; false (and `out` untouched) when empty.
  [[nodiscard]] bool tryPop(T &out) noexcept {
    T *item = front();
    if (item == nullptr) {
      return false;
    }
    out = std::move(*item);
    popFront();
    return true;
  }

  // Consumer only. The oldest item, in place, or nullptr when empty; stays valid until popFront().
  // For a consumer that looks before it decides to take (e.g. to wait for a partner frame).
  [[nodiscard]] T *front() noexcept {
    const std::size_t tail = consumer_.tail.load(std::memory_order_relaxed);
    if (tail == consumer_.headCache) {
      // Looks empty: refresh from the producer's line. Acquire pairs with the producer's release
      // store of head, so the item's construction is visible.
      consumer_.headCache = producer_.head.load(std::memory_order_acquire);
      if (tail == consumer_.headCache) {
        return nullptr;
      }
    }
    return slots_ + (tail & mask_);
  }

  // Consumer only, after front() returned an item: destroys it and frees its slot.
  void popFront() noexcept {
    const std::size_t tail = consumer_.tail.load(std::memory_order_relaxed);
    assert(tail != consumer_.headCache && "popFront() on an empty ring");
    slots_[tail & mask_].~T();
    // Release: the slot's destruction happens before the producer may reuse it.
    consumer_.tail.store(tail + 1, std::memory_order_release);
  }

  // Any thread. Items in the ring at some moment during the call (exact when neither side is active).
  [[nodiscard]] std::size_t size() const noexcept {
    // Tail first: the head read after it is at least the head of that moment, so the difference
    // never goes negative; a push in between can push it past capacity, hence the clamp.
    const std::size_t tail = consumer_.tail.load(std::memory_order_acquire);
    const std::size_t head = producer_.head.load(std::memory_order_acquire);
    const std::size_t n = head - tail;
    return n < capacity_ ? n : capacity_;
  }
  [[nodiscard]] bool empty() const noexcept { return size() == 0; }
  [[nodiscard]] std::size_t capacity() const noexcept { return capacity_; }

  // Any thread. The largest occupancy seen right after a push since construction (or the last
  // resetHighWaterMark()); capacity() means the producer has filled the ring at least once. Exact up
  // to pops that race with the push that set it.
  [[nodiscard]] std::size_t highWaterMark() const noexcept {
    return producer_.highWater.load(std::memory_order_relaxed);
  }
  // Producer only (e.g. at the start of a scan).
  void resetHighWaterMark() noexcept { producer_.highWater.store(size(), std::memory_order_relaxed); }

private:
  static std::size_t checkedCapacity(std::size_t capacity) {
    if (capacity == 0 || capacity > kMaxCapacity) {
      throw std::invalid_argument("SpscRing: capacity " + std::to_string(capacity) + " outside 1.." +
                                  std::to_string(kMaxCapacity));
    }
    return capacity;
  }
  static constexpr std::size_t storageSlots(std::size_t capacity) noexcept {
    std::size_t n = 1;
    while (n < capacity) {
      n <<= 1;
    }
    return n;
  }
  static constexpr std::size_t roundUp(std::size_t n, std::size_t to) noexcept { return (n + to - 1) / to * to; }

  // The high-water mark without a cache-line transfer per push: head - tailCache is an upper bound of
  // the occupancy (tailCache only lags), so while that bound does not exceed the mark nothing can have
  // beaten it. Only when it does is the consumer's index read to learn the true occupancy. Where the
  // consumer keeps up the mark stays small and the tail is read often, but then the consumer is
  // re-reading head at every pop anyway; where the ring runs full the mark is capacity() and the extra
  // read never happens.
  void noteOccupancy(std::size_t head) noexcept {
    const std::size_t mark = producer_.highWater.load(std::memory_order_relaxed);
    if (head - producer_.tailCache <= mark) {
      return;
    }
    producer_.tailCache = consumer_.tail.load(std::memory_order_acquire);
    const std::size_t occupancy = head - producer_.tailCache;
    if (occupancy > mark) {
      producer_.highWater.store(occupancy, std::memory_order_relaxed);
    }
  }

  // What the producer writes, on its own line: the consumer reads head only when it looks empty.
  struct alignas(kCacheLineBytes) ProducerSide {
    std::atomic<std::size_t> head{0}; // index of the next push
    std::size_t tailCache = 0;        // producer's copy of consumer_.tail, never ahead of it
    std::atomic<std::size_t> highWater{0};
  };
  // What the consumer writes, on its own line.
  struct alignas(kCacheLineBytes) ConsumerSide {
    std::atomic<std::size_t> tail{0}; // index of the next pop
    std::size_t headCache = 0;        // consumer's copy of producer_.head, never ahead of it
  };
  static_assert(sizeof(ProducerSide) == kCacheLineBytes && sizeof(ConsumerSide) == kCacheLineBytes,
                "each side's indices fill exactly one cache line");
  static_assert(std::atomic<std::size_t>::is_always_lock_free);

  // Read-only after construction and read by both sides: on a line of its own (the class is
  // over-aligned by the two members below), so no write by either side invalidates it.
  const std::size_t capacity_;
  const std::size_t mask_;
  const std::size_t storageBytes_;
  T *const slots_; // storage for mask_ + 1 items; constructed exactly in [tail, head)
  ProducerSide producer_;
  ConsumerSide consumer_;
};

} // namespace ici
