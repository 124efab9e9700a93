// LightStack with and without a ForkJoin helper (the daemon lends an idle matcher to a scan with fewer
// lights than matchers): the same estimates bit for bit, and ForkJoin's own contract.

#include <gtest/gtest.h>

#include <atomic>
#include <cstring>
#include <stdexcept>
#include <thread>
#include <vector>

#include "core/fork_join.h"
#include "core/reconstructor.h"
#include "tools/sim/renderer.h"
#include "tools/sim/schedule.h"
#include "tools/sim/sim_spec.h"

namespace {

struct Kept {
  int64_t index = 0;
  cv::Mat height, confidence, weight;
};

bool sameBits(const cv::Mat &a, const cv::Mat &b) {
  if (a.size() != b.size() || a.type() != b.type()) return false;
  for (int r = 0; r < a.rows; ++r) {
    if (std::memcmp(a.ptr(r), b.ptr(r), a.cols * a.elemSize()) != 0) return false;
  }
  return true;
}

// A helper thread polling a ForkJoin, as a lent matcher does between its own (empty) rings.
class Helper {
public:
  explicit Helper(ici::ForkJoin &fork)
      : thread_([this, &fork] {
          while (!stop_.load()) {
            if (!fork.serve()) std::this_thread::yield();
          }
        }) {}
  ~Helper() {
    stop_.store(true);
    thread_.join();
  }

private:
  std::atomic<bool> stop_{false};
  std::thread thread_;
};

} // namespace

TEST(LightStack, AHelperThreadGivesTheSameBits) {
  // One light (the case the daemon lends a matcher to), jitter so that pair shifts vary.
  const ici::sim::SimSpec spec = ici::sim::buildSpec(
      "ei-pyramid", {}, {"sensor.width=160", "sensor.height=120", "transport.frames=40", "lights.count=1",
                         "transport.jitter=0.2"});
  const ici::sim::Schedule schedule = ici::sim::makeSchedule(spec);
  const ici::sim::Renderer renderer(spec, schedule.transportMinMm, schedule.transportMaxMm);
  const ici::ScanInfo info = spec.scanInfo();
  const ici::ReconSetup setup = ici::makeReconSetup(info, ici::planFromFrames(info, schedule.frames), ici::ReconParams{});
  ASSERT_GE(setup.geometry.baselines.size(), 2u) << "the cascade (predicted pairs) must be exercised";

  auto run = [&](ici::ForkJoin *fork, uint64_t &pairs) {
    ici::LightStack stack(setup.geometry, setup.params);
    stack.setForkJoin(fork);
    std::vector<Kept> kept;
    auto sink = [&](ici::FrameEstimate &e) {
      Kept k;
      k.index = e.record.index;
      e.height.copyTo(k.height);
      e.confidence.copyTo(k.confidence);
      e.weight.copyTo(k.weight);
      kept.push_back(std::move(k));
    };
    for (const auto &rec : schedule.frames) {
      const cv::Mat raw = renderer.renderFrame(rec.transportMm, rec.light, rec.index);
      stack.push(setup.plan.sequence.ordinalOf(rec.index), rec, raw, sink);
    }
    stack.flush(sink);
    pairs = stack.pairsMatched();
    return kept;
  };

  uint64_t plainPairs = 0, forkedPairs = 0;
  const std::vector<Kept> plain = run(nullptr, plainPairs);
  ici::ForkJoin fork;
  std::vector<Kept> forked;
  {
    Helper helper(fork);
    forked = run(&fork, forkedPairs);
  }
  EXPECT_GT(fork.served(), 0u) << "the helper never ran a job: the test did not exercise two threads";
  EXPECT_EQ(plainPairs, forkedPairs);
  ASSERT_EQ(plain.size(), schedule.frames.size());
  ASSERT_EQ(forked.size(), plain.size());
  int finite = 0;
  for (size_t i = 0; i < plain.size(); ++i) {
    EXPECT_EQ(plain[i].index, forked[i].index);
    EXPECT_TRUE(sameBits(plain[i].height, forked[i].height)) << "frame " << plain[i].index << ": height";
    EXPECT_TRUE(sameBits(plain[i].confidence, forked[i].confidence)) << "frame " << plain[i].index;
    EXPECT_TRUE(sameBits(plain[i].weight, forked[i].weight)) << "frame " << plain[i].index;
    finite += cv::countNonZero(plain[i].confidence > 0);
  }
  EXPECT_GT(finite, 0) << "no estimates at all: the comparison would be empty";
}

TEST(ForkJoin, RunsBothJobsWithoutAHelper) {
  ici::ForkJoin fork;
  int here = 0, there = 0;
  fork.run([&] { ++here; }, [&] { ++there; });
  EXPECT_EQ(here, 1);
  EXPECT_EQ(there, 1);
  EXPECT_EQ(fork.served(), 0u);
  EXPECT_FALSE(fork.serve()) << "nothing is posted between runs";
}

TEST(ForkJoin, RethrowsEitherJobsException) {
  ici::ForkJoin fork;
  EXPECT_THROW(fork.run([] {}, [] { throw std::runtime_error("there"); }), std::runtime_error);
  EXPECT_THROW(fork.run([] { throw std::logic_error("here"); }, [] {}), std::logic_error);
  {
    Helper helper(fork);
    for (int i = 0; i < 200; ++i) {
      int there = 0;
      EXPECT_THROW(fork.run(
                       [] {
                         std::this_thread::sleep_for(std::chrono::microseconds(50));
                         throw std::logic_error("here");
                       },
                       [&] { ++there; }),
                   std::logic_error);
      EXPECT_EQ(there, 1) << "the other job still ran to its end";
    }
    EXPECT_GT(fork.served(), 0u);
  }
  // Usable again after exceptions.
  int n = 0;
  fork.run([&] { ++n; }, [&] { ++n; });
  EXPECT_EQ(n, 2);
}
