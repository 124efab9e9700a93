#include "tests/support/alloc_counter.h"

#include <cstdint>
#include <new>
#include <thread>
#include <vector>

#include <gtest/gtest.h>
#include <opencv2/core.hpp>

namespace ici::test {
namespace {

// Keeps the compiler from proving an allocation unused and removing the new/delete pair.
void escape(const void *p) { asm volatile("" : : "g"(p) : "memory"); }

TEST(AllocationCounter, CountsVectorGrowth) {
  AllocationCounter counter;
  std::vector<int> v;
  for (int i = 0; i < 1000; ++i) {
    v.push_back(i);
    escape(v.data());
  }
  // Doubling growth: 1, 2, 4, ... 1024 → 11 allocations, 10 of them freed again.
  EXPECT_EQ(counter.thread().allocations, 11u);
  EXPECT_EQ(counter.thread().deallocations, 10u);
  EXPECT_GE(counter.thread().bytes, 1000 * sizeof(int));
}

TEST(AllocationCounter, AReusedBufferCountsNothing) {
  std::vector<int> v;
  v.reserve(1000);
  AllocationCounter counter;
  for (int round = 0; round < 10; ++round) {
    v.clear();
    for (int i = 0; i < 1000; ++i) {
      v.push_back(i);
    }
    escape(v.data());
  }
  EXPECT_EQ(counter.allocations(), 0u);
  EXPECT_EQ(counter.thread().deallocations, 0u);
}

TEST(AllocationCounter, CountsEveryForm) {
  AllocationCounter counter;
  auto *a = new int(1);
  escape(a);
  delete a;
  auto *b = new int[4];
  escape(b);
  delete[] b;
  struct alignas(128) Wide {
    char c[128];
  };
  auto *w = new Wide; // aligned new
  escape(w);
  EXPECT_EQ(reinterpret_cast<uintptr_t>(w) % 128, 0u);
  delete w;
  auto *ws = new Wide[2];
  escape(ws);
  delete[] ws;
  auto *n = new (std::nothrow) int(2);
  escape(n);
  delete n;
  auto *na = new (std::nothrow) Wide;
  escape(na);
  delete na;
  EXPECT_EQ(counter.thread().allocations, 6u);
  EXPECT_EQ(counter.thread().deallocations, 6u);
}

TEST(AllocationCounter, SeesOpenCvBuffers) {
  AllocationCounter counter;
  {
    cv::Mat m(480, 640, CV_8UC1);
    escape(m.data);
  }
  EXPECT_GE(counter.allocations(), 1u) << "cv::Mat's allocator news a header with each buffer";
  cv::Mat reused(480, 640, CV_8UC1);
  AllocationCounter inPlace;
  reused.create(480, 640, CV_8UC1); // same size and type: no new buffer
  reused = cv::Scalar::all(3);      // (not setTo(): OpenCV 4.6's setTo allocates on every call)
  EXPECT_EQ(inPlace.allocations(), 0u);
}

TEST(AllocationCounter, ThreadCountsAreThisThreadsOnly) {
  AllocationCounter counter;
  std::thread other([] {
    for (int i = 0; i < 100; ++i) {
      auto *p = new int(i);
      escape(p);
      delete p;
    }
  });
  other.join();
  const uint64_t mine = counter.allocations();
  // std::thread allocates its state on this thread; the hundred ints are the other thread's.
  EXPECT_LT(mine, 100u);
  EXPECT_GE(counter.global().allocations, mine + 100);
}

} // namespace
} // namespace ici::test
