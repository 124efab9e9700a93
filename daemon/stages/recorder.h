#pragma once
// The recorder stage (record.dir set): every frame of a recorded scan written as an ici-scan/1 directory
// (core/io/scan_io.h), off the measuring path (its ring has its own policy). Terminal. Thread: ici-record.

#include <memory>

#include "core/io/scan_io.h"
#include "core/slot_pool.h"
#include "daemon/stage.h"
#include "daemon/stages/slots.h"

namespace ici {

class RecorderStage final : public StageHandler {
public:
  RecorderStage(const StageRuntime &rt, const DaemonConfig &config, SlotPool<FrameSlot> &frames, StageStats &stats);

  void onStart() override;
  void onBegin(ScanContext &scan) override;
  void onItem(const Msg &m, size_t from) override;
  void onEnd(ScanContext &scan, bool aborted) override;

private:
  const StageRuntime &rt_;
  const DaemonConfig &config_;
  SlotPool<FrameSlot> &frames_;
  StageStats &stats_;
  std::unique_ptr<ScanWriter> writer_;
};

} // namespace ici
