#pragma once
// The publish stage (dds.enabled; drivers/dds): tiles handed over by the output stage, the scan's
// started/ended events and the periodic health sample, on the bus. Off the frame path: not pinned, normal
// scheduling, so a slow bus never takes a pipeline CPU; a tile it cannot write in time is counted, not
// waited for. Terminal. Thread: ici-publish.

#include <atomic>
#include <cstdint>
#include <functional>

#include "core/slot_pool.h"
#include "daemon/stage.h"
#include "daemon/stages/slots.h"
#include "drivers/dds/publisher.h"

namespace ici {

// The publish counters (cumulative since start). dropped is also counted by the output stage (a full
// queue); the rest by the publish stage.
struct PublishTally {
  std::atomic<uint64_t> tiles{0}, dropped{0}, timeouts{0}, bytes{0};
};

class PublishStage final : public StageHandler {
public:
  PublishStage(const StageRuntime &rt, const DaemonConfig &config, Publisher &publisher, SlotPool<TileSlot> &tiles,
               PublishTally &tally, StageStats &stats, std::function<HealthInfo()> health);

  // A health sample soon (from any thread).
  void requestHealth() {
    healthRequested_.store(true, std::memory_order_release);
    rt_.wakeItems();
  }

  void onStart() override;
  void onTick() override;
  [[nodiscard]] bool idleWorkPending() const override { return healthRequested_.load(std::memory_order_relaxed); }
  [[nodiscard]] int64_t nextTickNs() const override { return nextHealthNs_; }
  void onBegin(ScanContext &scan) override;
  void onItem(const Msg &m, size_t from) override;
  void onEnd(ScanContext &scan, bool aborted) override;

private:
  void publishHealth();
  [[nodiscard]] ScanEventInfo eventOf(const ScanContext &scan, ScanEventKind kind) const;

  const StageRuntime &rt_;
  const DaemonConfig &config_;
  Publisher &publisher_;
  SlotPool<TileSlot> &tiles_;
  PublishTally &tally_;
  StageStats &stats_;
  std::function<HealthInfo()> health_;
  std::atomic<bool> healthRequested_{false};
  int64_t periodNs_ = 0, nextHealthNs_ = 0;
};

} // namespace ici
