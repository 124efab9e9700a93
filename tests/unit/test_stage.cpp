// The one stage loop (daemon/stage.h): what runStage does for every stage, with a recording handler on
// real rings and a real thread.

#include <gtest/gtest.h>

#include <atomic>
#include <chrono>
#include <mutex>
#include <string>
#include <thread>
#include <vector>

#include "daemon/stage.h"

namespace {

using namespace std::chrono_literals;
using ici::Msg;
using ici::MsgKind;
using ici::SpscRing;

struct Recorder final : ici::StageHandler {
  std::mutex m;
  std::vector<std::string> events;
  std::atomic<int> idles{0}, ticks{0};
  void add(std::string e) {
    std::lock_guard l(m);
    events.push_back(std::move(e));
  }
  void onStart() override { add("start"); }
  void onTick() override { ticks.fetch_add(1); }
  bool onIdle() override {
    idles.fetch_add(1);
    return false;
  }
  void onBegin(ici::ScanContext &) override { add("begin"); }
  void onItem(const Msg &msg, size_t from) override {
    add("item " + std::to_string(msg.handle) + " from " + std::to_string(from));
    std::this_thread::sleep_for(1ms); // a measurable latency
  }
  void onEnd(ici::ScanContext &, bool aborted) override { add(aborted ? "abort" : "end"); }
  std::vector<std::string> snapshot() {
    std::lock_guard l(m);
    return events;
  }
};

bool waitFor(const std::function<bool()> &done) {
  for (int i = 0; i < 2000; ++i) {
    if (done()) return true;
    std::this_thread::sleep_for(1ms);
  }
  return false;
}

TEST(StageLoop, ItemsInTurnControlsOnceTheyHeadEveryInputThenForwardedAndTerminalDone) {
  std::atomic<int> finished{0}, failed{0};
  ici::StageRuntime rt(
      false, [&](ici::ScanContext &) { failed.fetch_add(1); }, [&](ici::ScanContext &) { finished.fetch_add(1); });
  SpscRing<Msg> a(16), b(16), out(16);
  ici::StageStats stats("test");
  Recorder h;
  ici::ScanContext scan;
  scan.terminalStagesLeft.store(1);
  ici::StageWiring w{{&a, &b}, {&out}, &stats, true};

  // Begin heads both rings; ring a then has items 1, 2 and the End, ring b item 3 and the End.
  ASSERT_TRUE(a.tryPush({MsgKind::Begin, 0, &scan}) && b.tryPush({MsgKind::Begin, 0, &scan}));
  ASSERT_TRUE(a.tryPush({MsgKind::Frame, 1, &scan}) && a.tryPush({MsgKind::Frame, 2, &scan}));
  ASSERT_TRUE(a.tryPush({MsgKind::End, 0, &scan}));
  ASSERT_TRUE(b.tryPush({MsgKind::Frame, 3, &scan}));

  rt.setRunning(true);
  std::thread t([&] { ici::runStage(rt, w, h); });
  // Ring a's End waits for ring b's: items 1, 2 and 3 come first, b's End not yet there.
  ASSERT_TRUE(waitFor([&] { return stats.in.load() == 3; }));
  std::this_thread::sleep_for(20ms);
  EXPECT_EQ(h.snapshot().size(), 5u); // start, begin, three items: no end yet
  EXPECT_EQ(finished.load(), 0);
  ASSERT_TRUE(b.tryPush({MsgKind::End, 0, &scan}));
  ASSERT_TRUE(waitFor([&] { return finished.load() == 1; }));
  EXPECT_TRUE(waitFor([&] { return h.idles.load() > 0; }));
  rt.setRunning(false);
  t.join();

  const std::vector<std::string> ev = h.snapshot();
  ASSERT_EQ(ev.size(), 6u);
  EXPECT_EQ(ev[0], "start");
  EXPECT_EQ(ev[1], "begin");
  // Frames in turn across the rings: a, b, a.
  EXPECT_EQ(ev[2], "item 1 from 0");
  EXPECT_EQ(ev[3], "item 3 from 1");
  EXPECT_EQ(ev[4], "item 2 from 0");
  EXPECT_EQ(ev[5], "end");
  // Begin and End forwarded once each, in order, after the handler saw them.
  Msg m;
  ASSERT_TRUE(out.tryPop(m));
  EXPECT_EQ(m.kind, MsgKind::Begin);
  ASSERT_TRUE(out.tryPop(m));
  EXPECT_EQ(m.kind, MsgKind::End);
  EXPECT_FALSE(out.tryPop(m));
  // Counted: three items in, their latency, the rings' high-water mark; the handler counts out itself.
  EXPECT_EQ(stats.in.load(), 3u);
  EXPECT_EQ(stats.out.load(), 0u);
  EXPECT_EQ(stats.latency.count(), 3u);
  EXPECT_GE(stats.latency.quantileMs(0.5), 1.0);
  EXPECT_GE(stats.ringHighWater.load(), 4u);
  EXPECT_GT(h.ticks.load(), 0);
  EXPECT_EQ(failed.load(), 0);
}

TEST(StageLoop, AnAbortIsForwardedAndANonTerminalStageDoesNotFinishTheScan) {
  std::atomic<int> finished{0};
  ici::StageRuntime rt(false, nullptr, [&](ici::ScanContext &) { finished.fetch_add(1); });
  SpscRing<Msg> in(8), out1(8), out2(8);
  ici::StageStats stats("test");
  Recorder h;
  ici::ScanContext scan;
  scan.terminalStagesLeft.store(1);
  ici::StageWiring w{{&in}, {&out1, &out2}, &stats, false};
  ASSERT_TRUE(in.tryPush({MsgKind::Begin, 0, &scan}) && in.tryPush({MsgKind::Abort, 0, &scan}));
  rt.setRunning(true);
  std::thread t([&] { ici::runStage(rt, w, h); });
  ASSERT_TRUE(waitFor([&] { return out1.size() == 2 && out2.size() == 2; }));
  rt.setRunning(false);
  t.join();
  EXPECT_EQ(h.snapshot().back(), "abort");
  EXPECT_EQ(finished.load(), 0);
  EXPECT_EQ(scan.terminalStagesLeft.load(), 1);
}

TEST(StageRuntime, AFullRingDropsAndCountsUnderDropAndFailsTheScanUnderFault) {
  std::atomic<int> failed{0};
  ici::StageRuntime rt(
      false, [&](ici::ScanContext &) { failed.fetch_add(1); }, nullptr);
  rt.setRunning(true);
  SpscRing<Msg> ring(1);
  ici::StageStats stats("test");
  ici::ScanContext scan;
  const Msg m{MsgKind::Frame, 1, &scan};
  ASSERT_TRUE(rt.pushPolicy(ring, m, ici::RingPolicy::Drop, &scan, stats, "test"));
  const size_t room = ring.capacity() - ring.size();
  for (size_t i = 0; i < room; ++i) ASSERT_TRUE(ring.tryPush(m));
  EXPECT_FALSE(rt.pushPolicy(ring, m, ici::RingPolicy::Drop, &scan, stats, "test"));
  EXPECT_EQ(stats.drops.load(), 1u);
  EXPECT_FALSE(scan.failed());
  EXPECT_FALSE(rt.pushPolicy(ring, m, ici::RingPolicy::Fault, &scan, stats, "test"));
  EXPECT_TRUE(scan.failed());
  EXPECT_NE(scan.failure().find("test ring full"), std::string::npos) << scan.failure();
  EXPECT_EQ(failed.load(), 1);
}

} // namespace
