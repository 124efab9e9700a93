#include "core/spsc_ring.h"

#include <atomic>
#include <cstdint>
#include <memory>
#include <stdexcept>
#include <thread>
#include <vector>

#include <gtest/gtest.h>

#include "tests/support/alloc_counter.h"

namespace ici {
namespace {

#if defined(__SANITIZE_THREAD__) || defined(__SANITIZE_ADDRESS__)
// Sanitizers run the same interleavings 5-20x slower; a quarter of the items still crosses every
// full/empty transition millions of times.
constexpr uint64_t kStressItems = uint64_t{1} << 18;
#else
constexpr uint64_t kStressItems = uint64_t{1} << 20;
#endif

// Counts constructions and destructions, and catches a destructor run twice on one object or on
// storage that was never constructed (the magic word is only there between the two).
struct Counted {
  static constexpr uint64_t kAlive = 0x600dcafe600dcafe;
  static inline std::atomic<int64_t> constructed{0};
  static inline std::atomic<int64_t> destroyed{0};
  static inline std::atomic<int64_t> badDestroys{0};

  static void resetCounts() {
    constructed = 0;
    destroyed = 0;
    badDestroys = 0;
  }
  static int64_t live() { return constructed - destroyed; }

  explicit Counted(uint64_t v = 0) noexcept : value(v) { ++constructed; }
  Counted(const Counted &o) noexcept : value(o.value) { ++constructed; }
  Counted(Counted &&o) noexcept : value(o.value) { ++constructed; }
  Counted &operator=(const Counted &o) noexcept = default;
  Counted &operator=(Counted &&o) noexcept = default;
  ~Counted() {
    if (magic != kAlive) {
      ++badDestroys;
    }
    magic = 0;
    ++destroyed;
  }

  uint64_t value;
  uint64_t magic = kAlive;
};

TEST(SpscRing, CapacityIsExactlyWhatWasAsked) {
  for (std::size_t capacity : {1u, 2u, 3u, 5u, 8u, 100u}) {
    SpscRing<uint32_t> ring(capacity);
    EXPECT_EQ(ring.capacity(), capacity);
    for (std::size_t i = 0; i < capacity; ++i) {
      ASSERT_TRUE(ring.tryPush(static_cast<uint32_t>(i))) << "capacity " << capacity << " item " << i;
    }
    EXPECT_FALSE(ring.tryPush(999u)) << "capacity " << capacity;
    EXPECT_EQ(ring.size(), capacity);
  }
}

TEST(SpscRing, RejectsZeroAndAbsurdCapacity) {
  EXPECT_THROW(SpscRing<uint32_t>(0), std::invalid_argument);
  EXPECT_THROW(SpscRing<uint32_t>(SpscRing<uint32_t>::kMaxCapacity + 1), std::invalid_argument);
}

TEST(SpscRing, FifoWithFullAndEmptyEdges) {
  SpscRing<uint32_t> ring(5);
  uint32_t out = 42;
  EXPECT_TRUE(ring.empty());
  EXPECT_FALSE(ring.tryPop(out));
  EXPECT_EQ(out, 42u) << "a failed pop leaves the output alone";
  for (uint32_t i = 0; i < 5; ++i) {
    ASSERT_TRUE(ring.tryPush(i));
    EXPECT_EQ(ring.size(), i + 1);
  }
  EXPECT_FALSE(ring.tryPush(5u));
  for (uint32_t i = 0; i < 5; ++i) {
    ASSERT_TRUE(ring.tryPop(out));
    EXPECT_EQ(out, i);
  }
  EXPECT_FALSE(ring.tryPop(out));
  EXPECT_EQ(out, 4u);
  EXPECT_TRUE(ring.empty());
}

TEST(SpscRing, WrapsAroundManyTimes) {
  // Capacity 3 lives in storage of 4: every lap shifts where the ring starts and ends.
  SpscRing<uint32_t> ring(3);
  uint32_t next = 0;
  uint32_t expected = 0;
  for (int lap = 0; lap < 1000; ++lap) {
    const int burst = 1 + lap % 3;
    for (int i = 0; i < burst; ++i) {
      ASSERT_TRUE(ring.tryPush(next++));
    }
    ASSERT_EQ(ring.size(), static_cast<std::size_t>(burst));
    for (int i = 0; i < burst; ++i) {
      uint32_t out = 0;
      ASSERT_TRUE(ring.tryPop(out));
      ASSERT_EQ(out, expected++);
    }
  }
  // Partially full across the wrap point as well.
  ASSERT_TRUE(ring.tryPush(next++));
  for (int i = 0; i < 500; ++i) {
    ASSERT_TRUE(ring.tryPush(next++));
    ASSERT_TRUE(ring.tryPush(next++));
    EXPECT_FALSE(ring.tryPush(0u));
    uint32_t out = 0;
    ASSERT_TRUE(ring.tryPop(out));
    ASSERT_EQ(out, expected++);
    ASSERT_TRUE(ring.tryPop(out));
    ASSERT_EQ(out, expected++);
  }
}

TEST(SpscRing, ConstructsAndDestroysEachItemOnce) {
  Counted::resetCounts();
  {
    SpscRing<Counted> ring(4);
    EXPECT_EQ(Counted::live(), 0) << "the ring constructs nothing up front";
    Counted a(1);
    ASSERT_TRUE(ring.tryPush(a));            // copy
    ASSERT_TRUE(ring.tryPush(Counted(2)));   // move
    ASSERT_TRUE(ring.tryEmplace(uint64_t{3})); // in place
    EXPECT_EQ(Counted::live(), 1 + 3);
    Counted out;
    ASSERT_TRUE(ring.tryPop(out));
    EXPECT_EQ(out.value, 1u);
    EXPECT_EQ(Counted::live(), 2 + 2) << "a popped item is destroyed in its slot";
    for (int lap = 0; lap < 10; ++lap) { // the slots are reused: still one object per item
      ASSERT_TRUE(ring.tryEmplace(uint64_t{10}));
      ASSERT_TRUE(ring.tryPop(out));
    }
    EXPECT_EQ(Counted::live(), 2 + 2);
    ASSERT_TRUE(ring.tryPush(Counted(4)));
    ASSERT_TRUE(ring.tryPush(Counted(5)));
    EXPECT_FALSE(ring.tryPush(Counted(6)));
    EXPECT_EQ(Counted::live(), 2 + 4);
    // The ring goes out of scope holding four items.
  }
  EXPECT_EQ(Counted::live(), 0);
  EXPECT_EQ(Counted::badDestroys, 0);
}

TEST(SpscRing, CarriesMoveOnlyItems) {
  SpscRing<std::unique_ptr<int>> ring(2);
  ASSERT_TRUE(ring.tryPush(std::make_unique<int>(7)));
  std::unique_ptr<int> out;
  ASSERT_TRUE(ring.tryPop(out));
  ASSERT_NE(out, nullptr);
  EXPECT_EQ(*out, 7);
}

TEST(SpscRing, FrontPeeksWithoutTaking) {
  SpscRing<uint32_t> ring(2);
  EXPECT_EQ(ring.front(), nullptr);
  ASSERT_TRUE(ring.tryPush(11u));
  ASSERT_TRUE(ring.tryPush(12u));
  ASSERT_NE(ring.front(), nullptr);
  EXPECT_EQ(*ring.front(), 11u);
  EXPECT_EQ(ring.size(), 2u);
  ring.popFront();
  ASSERT_NE(ring.front(), nullptr);
  EXPECT_EQ(*ring.front(), 12u);
  ring.popFront();
  EXPECT_EQ(ring.front(), nullptr);
}

TEST(SpscRing, HighWaterMarkIsTheLargestOccupancy) {
  SpscRing<uint32_t> ring(6);
  EXPECT_EQ(ring.highWaterMark(), 0u);
  uint32_t out = 0;
  for (uint32_t i = 0; i < 3; ++i) {
    ASSERT_TRUE(ring.tryPush(i));
  }
  ASSERT_TRUE(ring.tryPop(out));
  ASSERT_TRUE(ring.tryPop(out));
  ASSERT_TRUE(ring.tryPush(3u)); // occupancy 2: the mark stays 3
  EXPECT_EQ(ring.highWaterMark(), 3u);
  // Many pushes and pops at occupancy ≤ 2 leave it there (the cached tail must not inflate it).
  for (uint32_t i = 0; i < 100; ++i) {
    ASSERT_TRUE(ring.tryPush(i));
    ASSERT_TRUE(ring.tryPop(out));
  }
  EXPECT_EQ(ring.highWaterMark(), 3u);
  while (ring.tryPush(0u)) {
  }
  EXPECT_EQ(ring.highWaterMark(), 6u);
  while (ring.tryPop(out)) {
  }
  ring.resetHighWaterMark();
  EXPECT_EQ(ring.highWaterMark(), 0u);
  ASSERT_TRUE(ring.tryPush(0u));
  EXPECT_EQ(ring.highWaterMark(), 1u);
}

TEST(SpscRing, PushAndPopAllocateNothing) {
  SpscRing<uint32_t> ring(16);
  test::AllocationCounter counter;
  uint64_t sum = 0;
  for (uint32_t i = 0; i < 100000; ++i) {
    if (!ring.tryPush(i)) {
      uint32_t out = 0;
      while (ring.tryPop(out)) {
        sum += out;
      }
      ASSERT_TRUE(ring.tryPush(i));
    }
  }
  uint32_t out = 0;
  while (ring.tryPop(out)) {
    sum += out;
  }
  EXPECT_EQ(sum, uint64_t{99999} * 100000 / 2);
  EXPECT_EQ(counter.allocations(), 0u);
}

// One producer and one consumer hammer a small ring: every item arrives once, in order.
template <typename Item, typename Make, typename Value>
void stress(std::size_t capacity, uint64_t items, Make make, Value value) {
  SpscRing<Item> ring(capacity);
  std::atomic<bool> consumerOk{true};
  uint64_t consumedSum = 0;
  std::thread consumer([&] {
    uint64_t expected = 0;
    Item item{};
    while (expected < items) {
      if (!ring.tryPop(item)) {
        std::this_thread::yield(); // two shared cores: let the producer run
        continue;
      }
      const uint64_t v = value(item);
      if (v != expected) {
        consumerOk = false;
        return;
      }
      consumedSum += v;
      ++expected;
    }
  });
  uint64_t producedSum = 0;
  for (uint64_t i = 0; i < items; ++i) {
    while (!ring.tryPush(make(i))) {
      std::this_thread::yield();
      if (!consumerOk) {
        break;
      }
    }
    if (!consumerOk) {
      break;
    }
    producedSum += i;
  }
  consumer.join();
  ASSERT_TRUE(consumerOk) << "an item arrived out of order";
  EXPECT_EQ(consumedSum, producedSum);
  EXPECT_EQ(producedSum, items * (items - 1) / 2);
  EXPECT_TRUE(ring.empty());
  EXPECT_GE(ring.highWaterMark(), 1u);
  EXPECT_LE(ring.highWaterMark(), capacity);
}

TEST(SpscRing, TwoThreadStressHandles) {
  stress<uint32_t>(
      64, kStressItems, [](uint64_t i) { return static_cast<uint32_t>(i); },
      [](uint32_t v) { return uint64_t{v}; });
}

TEST(SpscRing, TwoThreadStressCapacityOne) {
  // Every push waits for the pop before it: the tightest full/empty alternation.
  stress<uint32_t>(
      1, kStressItems / 16, [](uint64_t i) { return static_cast<uint32_t>(i); },
      [](uint32_t v) { return uint64_t{v}; });
}

TEST(SpscRing, TwoThreadStressCountedItems) {
  Counted::resetCounts();
  stress<Counted>(
      7, kStressItems / 4, [](uint64_t i) { return Counted(i); }, [](const Counted &c) { return c.value; });
  EXPECT_EQ(Counted::live(), 0);
  EXPECT_EQ(Counted::badDestroys, 0);
}

} // namespace
} // namespace ici
