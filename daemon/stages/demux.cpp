#include "daemon/stages/demux.h"

#include <spdlog/spdlog.h>

#include "daemon/thread_plan.h"

namespace ici {

DemuxStage::DemuxStage(const StageRuntime &rt, const DaemonConfig &config, SlotPool<FrameSlot> &frames,
                       const std::vector<std::unique_ptr<SpscRing<Msg>>> &lightRings, StageStats &stats)
    : rt_(rt), config_(config), frames_(frames), lightRings_(lightRings), stats_(stats),
      policy_(ringPolicy(config.pipeline.lights)) {}

void DemuxStage::onStart() { spdlog::debug("stage demux: {}", applyThreadPlan("ici-demux", config_.pipeline.demux)); }

void DemuxStage::onItem(const Msg &m, size_t) {
  const int light = frames_.at(m.handle).record.light;
  if (rt_.pushPolicy(*lightRings_[static_cast<size_t>(light)], m, policy_, m.scan, stats_, "light")) {
    stats_.bump(stats_.out);
  } else {
    frames_.release(m.handle);
    m.scan->framesDropped.fetch_add(1, std::memory_order_relaxed);
  }
}

} // namespace ici
