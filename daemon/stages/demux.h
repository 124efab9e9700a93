#pragma once
// The demux stage: hands each frame to the ring of its light (DESIGN §5). Thread: ici-demux.

#include <memory>
#include <vector>

#include "core/slot_pool.h"
#include "daemon/stage.h"
#include "daemon/stages/slots.h"

namespace ici {

class DemuxStage final : public StageHandler {
public:
  DemuxStage(const StageRuntime &rt, const DaemonConfig &config, SlotPool<FrameSlot> &frames,
             const std::vector<std::unique_ptr<SpscRing<Msg>>> &lightRings, StageStats &stats);

  void onStart() override;
  void onBegin(ScanContext &) override {}
  void onItem(const Msg &m, size_t from) override;
  void onEnd(ScanContext &, bool) override {}

private:
  const StageRuntime &rt_;
  const DaemonConfig &config_;
  SlotPool<FrameSlot> &frames_;
  const std::vector<std::unique_ptr<SpscRing<Msg>>> &lightRings_;
  StageStats &stats_;
  RingPolicy policy_;
};

} // namespace ici
