#include "core/frame_pool.h"

#include <algorithm>
#include <array>
#include <atomic>
#include <cstdint>
#include <cstdio>
#include <memory>
#include <optional>
#include <set>
#include <stdexcept>
#include <thread>
#include <vector>

#include <gtest/gtest.h>

#include "core/slot_pool.h"
#include "core/spsc_ring.h"
#include "tests/support/alloc_counter.h"

namespace ici {
namespace {

#if defined(__SANITIZE_THREAD__) || defined(__SANITIZE_ADDRESS__)
constexpr uint32_t kStressFrames = 100'000; // sanitizers are 5-20x slower
#else
constexpr uint32_t kStressFrames = 250'000;
#endif

TEST(FramePool, HandsOutEveryBufferOnceUntilReleased) {
  FramePool pool(4, cv::Size(64, 48), CV_16UC1);
  EXPECT_EQ(pool.capacity(), 4u);
  EXPECT_EQ(pool.available(), 4u);
  std::set<PoolHandle> handles;
  std::set<const uchar *> buffers;
  for (int i = 0; i < 4; ++i) {
    const auto h = pool.tryAcquire();
    ASSERT_TRUE(h.has_value());
    ASSERT_LT(*h, 4u);
    handles.insert(*h);
    const cv::Mat &m = pool.at(*h);
    EXPECT_EQ(m.size(), cv::Size(64, 48));
    EXPECT_EQ(m.type(), CV_16UC1);
    EXPECT_TRUE(m.isContinuous());
    EXPECT_EQ(cv::countNonZero(m), 0) << "buffers start zeroed (pages touched at start-up)";
    buffers.insert(m.data);
  }
  EXPECT_EQ(handles.size(), 4u);
  EXPECT_EQ(buffers.size(), 4u) << "each slot has its own pixels";
  EXPECT_EQ(pool.available(), 0u);
  EXPECT_FALSE(pool.tryAcquire().has_value());

  pool.release(2);
  EXPECT_EQ(pool.available(), 1u);
  const auto again = pool.tryAcquire();
  ASSERT_TRUE(again.has_value());
  EXPECT_EQ(*again, 2u);
  EXPECT_FALSE(pool.tryAcquire().has_value());
}

TEST(FramePool, RetainedFrameIsFreeAfterTheLastRelease) {
  FramePool pool(2, cv::Size(8, 8), CV_8UC1);
  const auto h = pool.tryAcquire();
  ASSERT_TRUE(h.has_value());
  pool.retain(*h); // handed to a second consumer
  EXPECT_EQ(pool.useCount(*h), 2u);
  pool.release(*h);
  EXPECT_EQ(pool.useCount(*h), 1u);
  EXPECT_EQ(pool.available(), 1u) << "still held by the second consumer";
  const auto other = pool.tryAcquire();
  ASSERT_TRUE(other.has_value());
  EXPECT_NE(*other, *h);
  EXPECT_FALSE(pool.tryAcquire().has_value());
  pool.release(*h);
  EXPECT_EQ(pool.useCount(*h), 0u);
  const auto reused = pool.tryAcquire();
  ASSERT_TRUE(reused.has_value());
  EXPECT_EQ(*reused, *h);
}

TEST(FramePool, SlotsComeRoundInTurn) {
  FramePool pool(3, cv::Size(4, 4), CV_8UC1);
  std::vector<PoolHandle> order;
  for (int i = 0; i < 7; ++i) {
    const auto h = pool.tryAcquire();
    ASSERT_TRUE(h.has_value());
    order.push_back(*h);
    pool.release(*h);
  }
  EXPECT_EQ(order, (std::vector<PoolHandle>{0, 1, 2, 0, 1, 2, 0}));
}

TEST(FramePool, RejectsEmptyPools) {
  EXPECT_THROW(FramePool(0, cv::Size(4, 4), CV_8UC1), std::invalid_argument);
  EXPECT_THROW(FramePool(2, cv::Size(0, 4), CV_8UC1), std::invalid_argument);
  EXPECT_THROW(FramePool(SlotPool<int>::kMaxSlots + 1, cv::Size(1, 1), CV_8UC1), std::invalid_argument);
}

TEST(FramePool, AcquireAndReleaseAllocateNothing) {
  FramePool pool(8, cv::Size(320, 240), CV_8UC1);
  const cv::Mat src(240, 320, CV_8UC1, cv::Scalar::all(7));
  test::AllocationCounter counter;
  for (int i = 0; i < 10000; ++i) {
    const auto a = pool.tryAcquire();
    const auto b = pool.tryAcquire();
    ASSERT_TRUE(a && b);
    src.copyTo(pool.at(*a)); // same size and type: written in place
    pool.retain(*b);
    pool.release(*a);
    pool.release(*b);
    pool.release(*b);
  }
  EXPECT_EQ(counter.allocations(), 0u);
  EXPECT_EQ(pool.available(), 8u);
}

// Counts how often the pool's objects are built; the pool must build them only in its constructor.
struct Plane {
  static inline int built = 0;
  explicit Plane(PoolHandle h) : index(h), pixels(16, 0.0F) { ++built; }
  PoolHandle index;
  std::vector<float> pixels;
};

TEST(SlotPool, BuildsEveryObjectOnceWithItsIndex) {
  Plane::built = 0;
  SlotPool<Plane> pool(5, [](PoolHandle h) { return Plane(h); });
  const int builtAtStart = Plane::built;
  EXPECT_EQ(builtAtStart, 5);
  for (PoolHandle h = 0; h < 5; ++h) {
    EXPECT_EQ(pool.at(h).index, h);
  }
  for (int i = 0; i < 100; ++i) {
    const auto h = pool.tryAcquire();
    ASSERT_TRUE(h.has_value());
    pool.at(*h).pixels[0] += 1.0F;
    pool.release(*h);
  }
  EXPECT_EQ(Plane::built, builtAtStart);
  float total = 0.0F;
  for (PoolHandle h = 0; h < 5; ++h) {
    total += pool.at(h).pixels[0];
  }
  EXPECT_EQ(total, 100.0F) << "the same five objects were lent over and over";
}

// One acquiring thread (the camera) and three releasing threads (consumers). The acquirer stamps
// each frame with its sequence number and hands it to one consumer, or every other frame to two
// consumers at once (retain); each consumer checks the stamp and releases. Under ThreadSanitizer this
// also checks the handover: the acquirer's next write to a buffer must not race with the last
// consumer's read of it.
TEST(FramePool, OneAcquirerThreeReleasersStress) {
  constexpr int kConsumers = 3;
  constexpr PoolHandle kStop = ~PoolHandle{0};
  FramePool pool(6, cv::Size(16, 4), CV_32SC1);
  std::array<std::unique_ptr<SpscRing<PoolHandle>>, kConsumers> rings;
  for (auto &r : rings) {
    r = std::make_unique<SpscRing<PoolHandle>>(4);
  }
  std::array<std::atomic<uint64_t>, kConsumers> released{};
  std::array<std::atomic<bool>, kConsumers> ok{};
  for (auto &o : ok) {
    o = true;
  }

  std::vector<std::thread> consumers;
  for (int c = 0; c < kConsumers; ++c) {
    consumers.emplace_back([&, c] {
      int32_t last = -1;
      PoolHandle h = 0;
      for (;;) {
        if (!rings[c]->tryPop(h)) {
          std::this_thread::yield();
          continue;
        }
        if (h == kStop) {
          return;
        }
        const cv::Mat &m = pool.at(h);
        const int32_t seq = m.at<int32_t>(0, 0);
        // Every pixel carries the stamp; each consumer sees its frames in increasing order.
        if (seq <= last || m.at<int32_t>(3, 15) != seq) {
          ok[c] = false;
        }
        last = seq;
        pool.release(h);
        released[c].fetch_add(1, std::memory_order_relaxed);
      }
    });
  }

  auto push = [&](int c, PoolHandle h) {
    while (!rings[c]->tryPush(h)) {
      std::this_thread::yield();
    }
  };
  uint64_t handedOut = 0;
  uint64_t exhausted = 0;
  for (uint32_t seq = 0; seq < kStressFrames; ++seq) {
    std::optional<PoolHandle> h;
    while (!(h = pool.tryAcquire())) {
      ++exhausted;
      std::this_thread::yield();
    }
    pool.at(*h) = cv::Scalar::all(static_cast<double>(seq)); // in place (setTo would allocate)
    const int first = static_cast<int>(seq % kConsumers);
    if (seq % 2 == 1) {
      pool.retain(*h); // the same buffer to two consumers
      push(first, *h);
      push((first + 1) % kConsumers, *h);
      handedOut += 2;
    } else {
      push(first, *h);
      handedOut += 1;
    }
  }
  for (int c = 0; c < kConsumers; ++c) {
    push(c, kStop);
  }
  for (auto &t : consumers) {
    t.join();
  }

  uint64_t totalReleased = 0;
  for (int c = 0; c < kConsumers; ++c) {
    EXPECT_TRUE(ok[c]) << "consumer " << c << " saw a frame overwritten or out of order";
    totalReleased += released[c];
  }
  EXPECT_EQ(totalReleased, handedOut);
  EXPECT_EQ(pool.available(), pool.capacity()) << "every frame came back";
  for (PoolHandle h = 0; h < pool.capacity(); ++h) {
    EXPECT_EQ(pool.useCount(h), 0u);
  }
  // Not an assertion on timing: just so the log shows the pool was actually exhausted at times.
  std::printf("pool exhausted on %llu acquire attempts\n", static_cast<unsigned long long>(exhausted));
}

} // namespace
} // namespace ici
