#pragma once
// The output stage (DESIGN §3, §5): each finished tile goes to the publish stage first (never waiting
// for the bus: a full queue costs the bus that tile, counted) and is then written to the scan's directory
// (daemon/scan_output.h); at the scan's end the result is assembled, judged and closed. Terminal: the scan
// is finished once this stage, the recorder and the publisher are done with it. Thread: ici-output.

#include <functional>
#include <vector>

#include "core/slot_pool.h"
#include "daemon/scan_output.h"
#include "daemon/stage.h"
#include "daemon/stages/publish.h"
#include "daemon/stages/slots.h"

namespace ici {

class OutputStage final : public StageHandler {
public:
  // publishRing: the publish stage's input, or null when nothing is published; publishQueue: the tiles
  // that may wait in it (dds.queue; the rest of its room is for control messages). stages: the pipeline's
  // counters, written into scan.json.
  OutputStage(const StageRuntime &rt, const DaemonConfig &config, SlotPool<TileSlot> &tiles, SpscRing<Msg> *publishRing,
              size_t publishQueue, PublishTally &tally, StageStats &publishStats, StageStats &stats,
              std::function<std::vector<StageSnapshot>()> stages);

  // Tile latency: from the newest frame integrated when the tile's last row closed to the tile written.
  [[nodiscard]] const LatencyHistogram &tileLatency() const { return tileLatency_; }

  void onStart() override;
  void onBegin(ScanContext &scan) override;
  void onItem(const Msg &m, size_t from) override;
  void onEnd(ScanContext &scan, bool aborted) override;

private:
  const StageRuntime &rt_;
  const DaemonConfig &config_;
  SlotPool<TileSlot> &tiles_;
  SpscRing<Msg> *publishRing_;
  size_t publishQueue_;
  PublishTally &tally_;
  StageStats &publishStats_;
  StageStats &stats_;
  std::function<std::vector<StageSnapshot>()> stages_;
  ScanOutput output_;
  LatencyHistogram tileLatency_;
};

} // namespace ici
