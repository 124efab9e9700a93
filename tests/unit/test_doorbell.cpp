// core/doorbell.h: a ring with nobody asleep makes no system call, a timed wait returns, and two threads
// handing a turn back and forth through doorbells, sleeping with no timeout to speak of, finish: a lost
// wake-up would leave both asleep and the test hanging (ctest's timeout then fails it).

#include "core/doorbell.h"

#include <atomic>
#include <cstdint>
#include <thread>

#include <gtest/gtest.h>

namespace ici {
namespace {

constexpr int64_t kForever = int64_t{3600} * 1'000'000'000; // far past ctest's timeout

// Sleeps on `bell` until turn has the parity `want`, announcing the sleep before the last look.
void waitForTurn(Doorbell &bell, const std::atomic<uint64_t> &turn, uint64_t want) {
  while (turn.load(std::memory_order_acquire) % 2 != want) {
    const uint32_t ticket = bell.prepareWait();
    if (turn.load(std::memory_order_acquire) % 2 == want)
      bell.cancelWait();
    else
      bell.wait(ticket, kForever);
  }
}

TEST(Doorbell, RingWithoutSleepersWakesNobody) {
  Doorbell bell;
  for (int i = 0; i < 1000; ++i) bell.ring();
  EXPECT_EQ(bell.wakeups(), 0u);
  const uint32_t ticket = bell.prepareWait();
  bell.cancelWait();
  bell.ring(); // the cancelled announcement is gone
  EXPECT_EQ(bell.wakeups(), 0u);
  (void)ticket;
}

TEST(Doorbell, RingAfterAnnouncementMakesTheWaitReturn) {
  Doorbell bell;
  const uint32_t ticket = bell.prepareWait();
  bell.ring(); // between the last look and the sleep: the wait must not sleep through it
  EXPECT_EQ(bell.wakeups(), 1u);
  bell.wait(ticket, kForever); // returns at once: the epoch moved past the ticket
  bell.ring();
  EXPECT_EQ(bell.wakeups(), 1u) << "the wait ended its announcement";
}

TEST(Doorbell, TimedWaitReturnsWithoutARing) {
  Doorbell bell;
  const uint32_t ticket = bell.prepareWait();
  bell.wait(ticket, 1'000'000);
  EXPECT_EQ(bell.wakeups(), 0u);
}

// Two threads pass a turn back and forth 200000 times, each sleeping on its own doorbell with no timeout
// and the other ringing it right after changing the turn: every wake-up must arrive.
TEST(Doorbell, PingPongLosesNoWakeup) {
  constexpr uint64_t kRounds = 200'000;
  Doorbell toEven, toOdd;
  std::atomic<uint64_t> turn{0};
  std::thread odd([&] {
    for (uint64_t i = 0; i < kRounds; ++i) {
      waitForTurn(toOdd, turn, 1);
      turn.fetch_add(1, std::memory_order_release);
      toEven.ring();
    }
  });
  for (uint64_t i = 0; i < kRounds; ++i) {
    waitForTurn(toEven, turn, 0);
    turn.fetch_add(1, std::memory_order_release);
    toOdd.ring();
  }
  odd.join();
  EXPECT_EQ(turn.load(), 2 * kRounds);
}

// One doorbell shared by both directions and by a third thread that only sleeps on it: a ring wakes
// every announced waiter, so the ones it was not meant for re-check and sleep again, and none is lost.
TEST(Doorbell, SharedBellWithABystanderLosesNoWakeup) {
  constexpr uint64_t kRounds = 100'000;
  Doorbell bell;
  std::atomic<uint64_t> turn{0};
  std::atomic<bool> done{false};
  std::thread bystander([&] {
    while (!done.load(std::memory_order_acquire)) {
      const uint32_t ticket = bell.prepareWait();
      if (done.load(std::memory_order_acquire))
        bell.cancelWait();
      else
        bell.wait(ticket, kForever);
    }
  });
  std::thread odd([&] {
    for (uint64_t i = 0; i < kRounds; ++i) {
      waitForTurn(bell, turn, 1);
      turn.fetch_add(1, std::memory_order_release);
      bell.ring();
    }
  });
  for (uint64_t i = 0; i < kRounds; ++i) {
    waitForTurn(bell, turn, 0);
    turn.fetch_add(1, std::memory_order_release);
    bell.ring();
  }
  odd.join();
  done.store(true, std::memory_order_release);
  bell.ring();
  bystander.join();
  EXPECT_EQ(turn.load(), 2 * kRounds);
}

} // namespace
} // namespace ici
