#include "daemon/stages/output.h"

#include <fmt/format.h>
#include <spdlog/spdlog.h>

#include "core/clock.h"
#include "daemon/thread_plan.h"

namespace ici {

OutputStage::OutputStage(const StageRuntime &rt, const DaemonConfig &config, SlotPool<TileSlot> &tiles,
                         SpscRing<Msg> *publishRing, size_t publishQueue, PublishTally &tally, StageStats &publishStats,
                         StageStats &stats, std::function<std::vector<StageSnapshot>()> stages)
    : rt_(rt), config_(config), tiles_(tiles), publishRing_(publishRing), publishQueue_(publishQueue), tally_(tally),
      publishStats_(publishStats), stats_(stats), stages_(std::move(stages)),
      output_(config.output.dir, config.output.keepTiles) {}

void OutputStage::onStart() {
  spdlog::debug("stage output: {}", applyThreadPlan("ici-output", config_.pipeline.output));
}

void OutputStage::onBegin(ScanContext &scan) {
  tileLatency_.reset(); // per scan (this thread is its only writer)
  try {
    output_.begin(scan);
  } catch (const std::exception &e) {
    rt_.fail(scan, FaultCode::Output, e.what());
  }
}

void OutputStage::onEnd(ScanContext &scan, bool aborted) {
  const uint64_t acquired = scan.framesAcquired.load(), dropped = scan.framesDropped.load();
  if (!aborted && !scan.failed() && acquired + dropped > 0 &&
      static_cast<double>(dropped) > config_.scan.maxDroppedFraction * static_cast<double>(acquired + dropped)) {
    rt_.fail(scan, FaultCode::FramesLost,
             fmt::format("{} of {} frames were lost (more than scan.max_dropped_fraction {:g}): a result made "
                         "of the rest is not published as good",
                         dropped, acquired + dropped, config_.scan.maxDroppedFraction));
  }
  if (!aborted && !scan.failed() && scan.rows.load() == 0) {
    // More frames than a period of the light sequence per frame of the smallest baseline, so that pairs
    // were matched, and still no height: the scene or the transport, not the scan's length.
    const uint64_t frames = scan.framesAcquired.load();
    const int baseline = scan.setup.geometry.baselines.front();
    const auto pairFrames = static_cast<uint64_t>(baseline) * static_cast<uint64_t>(scan.setup.plan.sequence.period());
    rt_.fail(scan, FaultCode::Reconstruction,
             frames > pairFrames
                 ? fmt::format("no height was measured in {} frames: no match passed its checks (is there texture "
                               "under the camera, and does the transport agree with the images? the transport "
                               "check logs what it measured)",
                               frames)
                 : fmt::format("no height was measured: {} frames are too few for the smallest baseline ({} "
                               "frames of one light apart)",
                               frames, baseline));
  }
  try {
    output_.finish(scan, aborted, stages_(), tileLatency_);
  } catch (const std::exception &e) {
    rt_.fail(scan, FaultCode::Output, e.what());
    spdlog::error("scan {}: results not written: {}", scan.id, e.what());
  }
  // The runner forwards the end to the publish stage after this: after scan.outcome is written.
}

void OutputStage::onItem(const Msg &m, size_t) {
  ScanContext &scan = *m.scan;
  TileSlot &slot = tiles_.at(m.handle);
  if (publishRing_ && !scan.failed()) {
    // Hand the tile to the publish stage before writing it: the bus gets it without waiting for the
    // disk. Never wait for the publisher: a full queue costs the bus this tile, counted.
    tiles_.retain(m.handle);
    if (publishRing_->size() >= publishQueue_ || !publishRing_->tryPush({MsgKind::Frame, m.handle, &scan})) {
      tiles_.release(m.handle);
      scan.tilesUnpublished.fetch_add(1, std::memory_order_relaxed);
      tally_.dropped.fetch_add(1, std::memory_order_relaxed);
      publishStats_.bump(publishStats_.drops);
    } else {
      rt_.wakeItems();
    }
  }
  if (!scan.failed()) {
    try {
      output_.addTile(slot.tile);
      scan.tilesWritten.fetch_add(1, std::memory_order_relaxed);
      stats_.bump(stats_.out);
      if (slot.lastFrameHostNs > 0) tileLatency_.record(monotonicNs() - slot.lastFrameHostNs);
    } catch (const std::exception &e) {
      rt_.fail(scan, FaultCode::Output, e.what());
    }
  }
  tiles_.release(m.handle);
}

} // namespace ici
