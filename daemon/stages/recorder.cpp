#include "daemon/stages/recorder.h"

#include <filesystem>

#include <spdlog/spdlog.h>

#include "daemon/thread_plan.h"

namespace ici {

RecorderStage::RecorderStage(const StageRuntime &rt, const DaemonConfig &config, SlotPool<FrameSlot> &frames,
                             StageStats &stats)
    : rt_(rt), config_(config), frames_(frames), stats_(stats) {}

void RecorderStage::onStart() {
  spdlog::debug("stage recorder: {}", applyThreadPlan("ici-record", config_.pipeline.recorder));
}

void RecorderStage::onBegin(ScanContext &scan) {
  try {
    writer_ = std::make_unique<ScanWriter>(std::filesystem::path(config_.record.dir) / scan.id, scan.setup.info);
  } catch (const std::exception &e) {
    rt_.fail(scan, FaultCode::Record, std::string("recording: ") + e.what());
  }
}

void RecorderStage::onEnd(ScanContext &scan, bool) {
  if (!writer_) return;
  try {
    writer_->close();
  } catch (const std::exception &e) {
    rt_.fail(scan, FaultCode::Record, e.what());
  }
  writer_.reset();
}

void RecorderStage::onItem(const Msg &m, size_t) {
  if (writer_) {
    FrameSlot &slot = frames_.at(m.handle);
    try {
      writer_->writeFrame(slot.record, slot.image);
      m.scan->framesRecorded.fetch_add(1, std::memory_order_relaxed);
      stats_.bump(stats_.out);
    } catch (const std::exception &e) {
      writer_.reset();
      rt_.fail(*m.scan, FaultCode::Record, std::string("recording: ") + e.what());
    }
  }
  frames_.release(m.handle);
}

} // namespace ici
