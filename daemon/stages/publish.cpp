#include "daemon/stages/publish.h"

#include <spdlog/spdlog.h>

#include "core/clock.h"
#include "daemon/thread_plan.h"

namespace ici {

PublishStage::PublishStage(const StageRuntime &rt, const DaemonConfig &config, Publisher &publisher,
                           SlotPool<TileSlot> &tiles, PublishTally &tally, StageStats &stats,
                           std::function<HealthInfo()> health)
    : rt_(rt), config_(config), publisher_(publisher), tiles_(tiles), tally_(tally), stats_(stats),
      health_(std::move(health)), periodNs_(static_cast<int64_t>(config.dds.healthPeriodS * 1e9)) {}

void PublishStage::onStart() {
  // Off the frame path: not pinned, normal scheduling (a slow bus must not take a pipeline CPU).
  spdlog::debug("stage publish: {}", applyThreadPlan("ici-publish", StageThreadConfig{}));
}

void PublishStage::publishHealth() {
  if (!health_) return;
  try {
    if (publisher_.publishHealth(health_()) == WriteResult::Ok) return;
  } catch (const std::exception &e) {
    spdlog::warn("health: {}", e.what());
  }
}

void PublishStage::onTick() {
  const int64_t now = monotonicNs();
  if (now >= nextHealthNs_ || (healthRequested_.load(std::memory_order_relaxed) && healthRequested_.exchange(false))) {
    publishHealth();
    nextHealthNs_ = now + periodNs_;
  }
}

ScanEventInfo PublishStage::eventOf(const ScanContext &scan, ScanEventKind kind) const {
  ScanEventInfo e;
  e.kind = kind;
  e.scanId = scan.id;
  e.partId = scan.partId;
  e.timeNs = realtimeNs();
  e.startedAtNs = scan.startRealNs;
  e.tileSide = scan.setup.params.tgv.tileSize;
  for (const auto &l : scan.setup.info.lights) e.lights.push_back(l.name);
  return e;
}

void PublishStage::onBegin(ScanContext &scan) {
  ScanEventInfo e = eventOf(scan, ScanEventKind::Started);
  e.status = "scanning";
  publisher_.publishScanEvent(e);
}

void PublishStage::onEnd(ScanContext &scan, bool) {
  const ScanOutcome &o = scan.outcome;
  ScanEventInfo e = eventOf(scan, o.status == "ok" ? ScanEventKind::Ended : ScanEventKind::Failed);
  e.status = o.status.empty() ? "failed" : o.status; // empty: the results could not be written
  e.faultCode = static_cast<uint16_t>(scan.code());
  e.faultName = faultName(scan.code());
  e.faultMessage = o.failure.empty() ? scan.failure() : o.failure; // result.yaml's failure text
  // The verdict as the daemon reports it (Daemon::onScanFinished): a scan that failed fails.
  const Verdict v = scan.failed() ? failedScanVerdict(e.status, scan.failure()) : scan.verdict;
  e.verdict = v.result;
  for (const auto &why : v.reasons) e.verdictReason += (e.verdictReason.empty() ? "" : "; ") + why;
  e.grid = o.grid;
  e.framesAcquired = scan.framesAcquired.load();
  e.framesDropped = scan.framesDropped.load();
  e.tilesWritten = scan.tilesWritten.load();
  e.tilesPublished = scan.tilesPublished.load();
  e.tilesDropped = scan.tilesUnpublished.load();
  e.lights = o.lights;
  e.normals = o.normals;
  e.summary = o.summary;
  e.scanJson = o.scanJson;
  if (publisher_.publishScanEvent(e) != WriteResult::Ok)
    spdlog::warn("scan {}: the scan event was not published", scan.id);
  requestHealth(); // the runner then tells the daemon this terminal stage is done
}

void PublishStage::onItem(const Msg &m, size_t) {
  TileSlot &slot = tiles_.at(m.handle);
  TileMeta meta;
  meta.scanId = m.scan->id;
  meta.partId = m.scan->partId;
  meta.tileSide = m.scan->setup.params.tgv.tileSize;
  meta.first = slot.firstFrame;
  meta.last = slot.lastFrame;
  meta.lights = &m.scan->setup.info.lights;
  WriteResult r = WriteResult::Error;
  try {
    r = publisher_.publishTile(meta, slot.tile);
  } catch (const std::exception &e) {
    spdlog::warn("scan {}: tile {},{} not published: {}", m.scan->id, slot.tile.tileRow, slot.tile.tileCol, e.what());
  }
  if (r == WriteResult::Ok) {
    m.scan->tilesPublished.fetch_add(1, std::memory_order_relaxed);
    tally_.tiles.fetch_add(1, std::memory_order_relaxed);
    tally_.bytes.fetch_add(Publisher::tileBytes(slot.tile), std::memory_order_relaxed);
    stats_.bump(stats_.out);
  } else {
    if (r == WriteResult::Timeout) tally_.timeouts.fetch_add(1, std::memory_order_relaxed);
    m.scan->tilesUnpublished.fetch_add(1, std::memory_order_relaxed);
    tally_.dropped.fetch_add(1, std::memory_order_relaxed);
    stats_.bump(stats_.drops);
  }
  tiles_.release(m.handle);
}

} // namespace ici
