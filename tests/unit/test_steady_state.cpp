// Zero heap allocations per frame in steady state (DESIGN §5). The daemon's per-frame path, on one
// thread in the order its stages run it: a camera frame copied into a pool slot, its handle through a
// ring, the light stack matching it, the finished estimate copied into a pooled estimate slot, the
// integrator placing it and closing final rows into pooled row slots. Once the stacks are full the
// loop must allocate nothing at all. (Tiles are regularised per tile, not per frame: docs/daemon.md.)

#include <gtest/gtest.h>

#include <memory>
#include <vector>

#include "core/reconstructor.h"
#include "core/slot_pool.h"
#include "core/spsc_ring.h"
#include "sim/renderer.h"
#include "sim/schedule.h"
#include "sim/sim_spec.h"
#include "tests/support/alloc_counter.h"

namespace {

struct Estimate {
  int light = 0;
  ici::FrameRecord record;
  cv::Mat image, height, confidence, weight;
};

} // namespace

TEST(SteadyState, PerFramePathAllocatesNothing) {
  // Half the preset's resolution: the same per-frame path, a quarter of the matching time.
  const ici::sim::SimSpec spec =
      ici::sim::buildSpec("ei-pyramid", {}, {"sensor.width=160", "sensor.height=120", "transport.frames=120"});
  const ici::sim::Schedule schedule = ici::sim::makeSchedule(spec);
  const ici::sim::Renderer renderer(spec, schedule.transportMinMm, schedule.transportMaxMm);
  const ici::ScanInfo info = spec.scanInfo();
  std::vector<cv::Mat> rendered;
  for (const auto &rec : schedule.frames) rendered.push_back(renderer.renderFrame(rec.transportMm, rec.light, rec.index));

  const ici::ReconSetup setup = ici::makeReconSetup(info, ici::planFromFrames(info, schedule.frames), ici::ReconParams{});
  std::vector<std::unique_ptr<ici::LightStack>> stacks;
  for (size_t l = 0; l < info.lights.size(); ++l)
    stacks.push_back(std::make_unique<ici::LightStack>(setup.geometry, setup.params));
  ici::FrameIntegrator integrator(setup);
  ici::SlotPool<cv::Mat> frames(8, [](ici::PoolHandle) { return cv::Mat(); });
  ici::SlotPool<Estimate> estimates(4, [](ici::PoolHandle) { return Estimate{}; });
  ici::SpscRing<ici::PoolHandle> ring(8);
  ici::GridRow rowSlot;
  rowSlot.allocate(static_cast<int>(info.lights.size()), setup.grid.width);

  const size_t warm = 3 * schedule.frames.size() / 4; // the largest baseline is well inside this
  uint64_t rowsInWindow = 0, estimatesInWindow = 0;
  std::unique_ptr<ici::test::AllocationCounter> counter;
  const auto rowSink = [&](const ici::GridRow &row) {
    row.copyTo(rowSlot);
    if (counter) ++rowsInWindow;
  };
  for (size_t k = 0; k < schedule.frames.size(); ++k) {
    if (k == warm) counter = std::make_unique<ici::test::AllocationCounter>();
    const ici::FrameRecord &rec = schedule.frames[k];
    const auto h = frames.tryAcquire();
    ASSERT_TRUE(h);
    rendered[k].copyTo(frames.at(*h));
    ASSERT_TRUE(ring.tryPush(*h));
    ici::PoolHandle got = 0;
    ASSERT_TRUE(ring.tryPop(got));
    stacks[static_cast<size_t>(rec.light)]->push(
        setup.plan.sequence.ordinalOf(rec.index), rec, frames.at(got), [&](ici::FrameEstimate &e) {
          const auto eh = estimates.tryAcquire();
          ASSERT_TRUE(eh);
          Estimate &s = estimates.at(*eh);
          s.light = rec.light;
          s.record = e.record;
          e.image.copyTo(s.image);
          e.height.copyTo(s.height);
          e.confidence.copyTo(s.confidence);
          e.weight.copyTo(s.weight);
          const ici::FrameEstimate view{s.record, s.image, s.height, s.confidence, s.weight, e.firstRow};
          integrator.add(s.light, view, rowSink);
          estimates.release(*eh);
          if (counter) ++estimatesInWindow;
        });
    frames.release(got);
  }
  ASSERT_TRUE(counter);
  const uint64_t allocations = counter->allocations();
  EXPECT_GT(estimatesInWindow, 20u);
  EXPECT_GT(rowsInWindow, 0u); // the window exercises row closing, not only matching
  EXPECT_EQ(allocations, 0u) << "over " << schedule.frames.size() - warm << " frames, " << estimatesInWindow
                             << " estimates and " << rowsInWindow << " closed rows";
}
