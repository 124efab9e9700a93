#include "daemon/stages/integrate.h"

#include <spdlog/spdlog.h>

#include "daemon/thread_plan.h"

namespace ici {

IntegrateStage::IntegrateStage(const StageRuntime &rt, const DaemonConfig &config,
                               const std::vector<std::unique_ptr<SlotPool<EstimateSlot>>> &pools,
                               SlotPool<RowSlot> &rows, SpscRing<Msg> &out, StageStats &stats)
    : rt_(rt), config_(config), pools_(pools), rows_(rows), out_(out), stats_(stats) {}

void IntegrateStage::onStart() {
  spdlog::debug("stage integrate: {}", applyThreadPlan("ici-integrate", config_.pipeline.integrate));
}

void IntegrateStage::emitRow(const GridRow &row) {
  const std::optional<PoolHandle> h = rt_.acquireBlocking(rows_);
  if (!h) return;
  RowSlot &slot = rows_.at(*h);
  if (slot.row.lightHeight.size() != row.lightHeight.size() || slot.row.height.cols != row.height.cols)
    slot.row.allocate(static_cast<int>(row.lightHeight.size()), row.height.cols);
  row.copyTo(slot.row);
  slot.lastFrameHostNs = newestHostNs_;
  while (reachCount_ > 0 && reach_[reachHead_].rowEnd <= row.j) {
    reachHead_ = (reachHead_ + 1) % reach_.size();
    --reachCount_;
  }
  slot.firstFrame = reachCount_ > 0 ? reach_[reachHead_].frame : newest_;
  slot.lastFrame = newest_;
  scan_->rowsClosed.fetch_add(1, std::memory_order_relaxed);
  rt_.handOn(out_, rows_, *h, scan_, stats_);
}

void IntegrateStage::onBegin(ScanContext &scan) {
  scan_ = &scan;
  discard_ = false;
  newestHostNs_ = 0;
  reachHead_ = reachCount_ = 0;
  newest_ = FrameStamp{};
  realOffsetNs_ = scan.startRealNs - scan.startMonoNs;
  try {
    integrator_ = std::make_unique<FrameIntegrator>(scan.setup);
  } catch (const std::exception &e) {
    discard_ = true;
    rt_.fail(scan, FaultCode::Reconstruction, e.what());
  }
}

void IntegrateStage::onEnd(ScanContext &scan, bool aborted) {
  if (!aborted && integrator_ && !discard_ && !scan.failed())
    integrator_->finish([this](const GridRow &row) { emitRow(row); });
  integrator_.reset();
  scan_ = nullptr;
}

void IntegrateStage::onItem(const Msg &m, size_t from) {
  // The handle belongs to the pool of the worker whose ring it came from.
  SlotPool<EstimateSlot> &pool = *pools_[from];
  EstimateSlot &slot = pool.at(m.handle);
  if (integrator_ && !discard_ && !scan_->failed()) {
    // The newest frame by its index: estimates of two matchers arrive in either order, and the flushed
    // ones at scan end carry the flush's time, so the host time does not order them (a tile's last frame
    // came out older than its first).
    if (slot.record.index >= newest_.index)
      newest_ = {slot.record.index, slot.record.timestampNs, slot.hostNs + realOffsetNs_, slot.record.transportMm,
                 slot.exposureNs + realOffsetNs_};
    newestHostNs_ = std::max(newestHostNs_, slot.hostNs);
    const FrameEstimate e{slot.record, slot.image, slot.height, slot.confidence, slot.weight, slot.firstRow};
    const int64_t reachedBefore = integrator_->rowsReached();
    integrator_->add(slot.light, e, [this](const GridRow &row) { emitRow(row); });
    if (integrator_->rowsReached() > reachedBefore) {
      const FrameStamp self{slot.record.index, slot.record.timestampNs, slot.hostNs + realOffsetNs_,
                            slot.record.transportMm, slot.exposureNs + realOffsetNs_};
      if (reachCount_ == reach_.size()) { // full: drop the oldest
        reachHead_ = (reachHead_ + 1) % reach_.size();
        --reachCount_;
      }
      reach_[(reachHead_ + reachCount_) % reach_.size()] = {integrator_->rowsReached(), self};
      ++reachCount_;
    }
    scan_->estimatesIntegrated.fetch_add(1, std::memory_order_relaxed);
  }
  pool.release(m.handle);
}

} // namespace ici
