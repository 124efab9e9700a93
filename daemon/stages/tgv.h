#pragma once
// The TGV + tile stage (DESIGN §4.5–4.6): closed grid rows into the tile finisher, which regularises and
// assembles each tile once every row it reaches is in; finished tiles are copied into pooled slots and go
// to the output stage, never dropped. Thread: ici-tgv.

#include <memory>
#include <vector>

#include "core/fork_join.h"
#include "core/slot_pool.h"
#include "core/tile_finisher.h"
#include "daemon/stage.h"
#include "daemon/stages/slots.h"

namespace ici {

class TgvStage final : public StageHandler {
public:
  TgvStage(const StageRuntime &rt, const DaemonConfig &config, SlotPool<RowSlot> &rows, SlotPool<TileSlot> &tiles,
           SpscRing<Msg> &out, ForkJoin &fork, StageStats &stats);

  void onStart() override;
  void onBegin(ScanContext &scan) override;
  void onItem(const Msg &m, size_t from) override;
  void onEnd(ScanContext &scan, bool aborted) override;

private:
  void emitTile(const Tile &t);

  const StageRuntime &rt_;
  const DaemonConfig &config_;
  SlotPool<RowSlot> &rows_;
  SlotPool<TileSlot> &tiles_;
  SpscRing<Msg> &out_;
  ForkJoin &fork_; // tiles for an idle matcher to solve (daemon/stages/matcher.h)
  StageStats &stats_;
  std::unique_ptr<TileFinisher> finisher_;
  ScanContext *scan_ = nullptr;
  bool discard_ = false;
  int64_t lastFrameHostNs_ = 0;
  // First frame of each row still within a tile's reach (row j at j mod size), newest frame so far.
  std::vector<FrameStamp> rowFirst_;
  FrameStamp lastFrame_;
};

} // namespace ici
