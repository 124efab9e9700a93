#pragma once
// The fuse + integrate stage (DESIGN §4.3–4.4): every matcher's band estimates into the streaming grid;
// each grid row that no later frame can reach is closed and handed to TGV, never dropped (a hole would be
// silent). It also keeps which frame first reached which rows, for the tiles' provenance. Thread:
// ici-integrate.

#include <memory>
#include <vector>

#include "core/frame_integrator.h"
#include "core/slot_pool.h"
#include "daemon/stage.h"
#include "daemon/stages/slots.h"

namespace ici {

class IntegrateStage final : public StageHandler {
public:
  // pools: each matcher's estimate pool, in the order of the stage's input rings.
  IntegrateStage(const StageRuntime &rt, const DaemonConfig &config,
                 const std::vector<std::unique_ptr<SlotPool<EstimateSlot>>> &pools, SlotPool<RowSlot> &rows,
                 SpscRing<Msg> &out, StageStats &stats);

  void onStart() override;
  void onBegin(ScanContext &scan) override;
  void onItem(const Msg &m, size_t from) override;
  void onEnd(ScanContext &scan, bool aborted) override;

private:
  void emitRow(const GridRow &row);

  const StageRuntime &rt_;
  const DaemonConfig &config_;
  const std::vector<std::unique_ptr<SlotPool<EstimateSlot>>> &pools_;
  SlotPool<RowSlot> &rows_;
  SpscRing<Msg> &out_;
  StageStats &stats_;
  std::unique_ptr<FrameIntegrator> integrator_;
  ScanContext *scan_ = nullptr;
  bool discard_ = false;
  int64_t newestHostNs_ = 0;
  // Which frame first reached which rows: entry k covers rows [rowEnd of k-1, rowEnd of k). A fixed ring;
  // when it is full the oldest entries are overwritten and rows fall back to the newest frame.
  struct Reach {
    int64_t rowEnd = 0;
    FrameStamp frame;
  };
  std::vector<Reach> reach_ = std::vector<Reach>(4096);
  size_t reachHead_ = 0, reachCount_ = 0;
  FrameStamp newest_;
  int64_t realOffsetNs_ = 0; // CLOCK_REALTIME − CLOCK_MONOTONIC of this scan
};

} // namespace ici
