#include "daemon/stages/tgv.h"

#include <spdlog/spdlog.h>

#include "daemon/thread_plan.h"

namespace ici {

namespace {

FinisherSetup finisherSetupOf(const ReconSetup &s) {
  return {s.info, s.grid, s.params, s.heightUnitMm, s.geometry.sigmaRefMm};
}

} // namespace

TgvStage::TgvStage(const StageRuntime &rt, const DaemonConfig &config, SlotPool<RowSlot> &rows,
                   SlotPool<TileSlot> &tiles, SpscRing<Msg> &out, ForkJoin &fork, StageStats &stats)
    : rt_(rt), config_(config), rows_(rows), tiles_(tiles), out_(out), fork_(fork), stats_(stats) {}

void TgvStage::onStart() { spdlog::debug("stage tgv: {}", applyThreadPlan("ici-tgv", config_.pipeline.tgv)); }

void TgvStage::emitTile(const Tile &t) {
  const std::optional<PoolHandle> h = rt_.acquireBlocking(tiles_);
  if (!h) return;
  TileSlot &slot = tiles_.at(*h);
  const int side = finisher_->tileSide();
  const size_t lights = t.lightHeight.size();
  // Buffers at the full tile size, allocated on first use; edge tiles are views into them.
  const size_t planes = 3 + 2 * lights + 1;
  if (slot.full.size() != planes) slot.full.assign(planes, cv::Mat());
  auto into = [&](size_t i, const cv::Mat &src, cv::Mat &view) {
    if (src.empty()) {
      view.release();
      return;
    }
    slot.full[i].create(side, side, src.type());
    // A continuous plane over the front of the buffer (not an ROI of it), so an edge tile too can be
    // handed to the DDS serialiser as one array.
    view = cv::Mat(src.rows, src.cols, src.type(), slot.full[i].data);
    src.copyTo(view);
  };
  Tile &d = slot.tile;
  d.tileRow = t.tileRow;
  d.tileCol = t.tileCol;
  d.grid = t.grid;
  into(0, t.height, d.height);
  into(1, t.confidence, d.confidence);
  into(2, t.texture, d.texture);
  into(3, t.normals, d.normals);
  d.lightHeight.resize(lights);
  d.lightConf.resize(lights);
  for (size_t l = 0; l < lights; ++l) {
    into(4 + 2 * l, t.lightHeight[l], d.lightHeight[l]);
    into(5 + 2 * l, t.lightConf[l], d.lightConf[l]);
  }
  slot.lastFrameHostNs = lastFrameHostNs_;
  slot.firstFrame =
      rowFirst_.empty() ? lastFrame_ : rowFirst_[static_cast<size_t>(t.tileRow * side) % rowFirst_.size()];
  slot.lastFrame = lastFrame_;
  rt_.handOn(out_, tiles_, *h, scan_, stats_);
}

void TgvStage::onBegin(ScanContext &scan) {
  scan_ = &scan;
  discard_ = false;
  try {
    finisher_ = std::make_unique<TileFinisher>(finisherSetupOf(scan.setup));
    finisher_->setForkJoin(&fork_);
    rowFirst_.assign(static_cast<size_t>(2 * (finisher_->tileSide() + finisher_->lookaheadRows()) + 8), FrameStamp{});
    lastFrame_ = FrameStamp{};
  } catch (const std::exception &e) {
    discard_ = true;
    rt_.fail(scan, FaultCode::Reconstruction, e.what());
  }
}

void TgvStage::onEnd(ScanContext &scan, bool aborted) {
  if (!aborted && finisher_ && !discard_ && !scan.failed()) {
    try {
      finisher_->finish([this](const Tile &t) { emitTile(t); });
    } catch (const std::exception &e) {
      rt_.fail(scan, FaultCode::Reconstruction, e.what());
    }
  }
  if (finisher_) {
    scan.rows.store(finisher_->rowsReceived());
    scan.tgvSolves.store(static_cast<uint64_t>(finisher_->tgvSolves()));
    scan.tgvIterations.store(static_cast<uint64_t>(finisher_->tgvIterations()));
    scan.tgvTilesHelped.store(static_cast<uint64_t>(finisher_->tilesSolvedByHelper()));
    scan.normalsOnlyCells.store(finisher_->normalsOnlyCells());
    scan.normalOutliers.store(finisher_->normalOutliers());
    scan.unanchoredCells.store(finisher_->unanchoredCells());
    scan.tgvGapMedian.store(finisher_->tgvGapMedian());
  }
  finisher_.reset();
  scan_ = nullptr;
}

void TgvStage::onItem(const Msg &m, size_t) {
  RowSlot &slot = rows_.at(m.handle);
  if (finisher_ && !discard_ && !scan_->failed()) {
    lastFrameHostNs_ = slot.lastFrameHostNs;
    lastFrame_ = slot.lastFrame;
    if (!rowFirst_.empty()) rowFirst_[static_cast<size_t>(slot.row.j) % rowFirst_.size()] = slot.firstFrame;
    try {
      finisher_->addRow(slot.row, [this](const Tile &t) { emitTile(t); });
    } catch (const std::exception &e) {
      discard_ = true;
      rt_.fail(*scan_, FaultCode::Reconstruction, e.what());
    }
  }
  rows_.release(m.handle);
}

} // namespace ici
