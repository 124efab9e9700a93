// The daemon's publish stage with the Publisher twin (drivers/dds/memory_publisher.h): the events of a
// scan in order and with what result.yaml says; every tile published with its provenance; and a bus so
// slow that it cannot keep up costs published tiles (counted), never the scan, its frames or its result.

#include <gtest/gtest.h>

#include <chrono>
#include <cstring>
#include <filesystem>
#include <thread>

#include "core/io/result_io.h"
#include "core/io/tile_dirs.h"
#include "daemon/daemon.h"
#include "daemon/daemon_config.h"
#include "drivers/camera/camera_config.h"
#include "drivers/dds/memory_publisher.h"
#include "sim/sim_spec.h"
#include "sim/simulate.h"
#include "tests/unit/scan_wait.h"
#include "tests/unit/temp_dir.h"

namespace fs = std::filesystem;
using namespace std::chrono_literals;

namespace {

ici::DaemonConfig replayConfig(const fs::path &scan, const fs::path &out, std::vector<std::string> extra = {}) {
  std::vector<std::string> sets{"camera.driver=replay", "camera.replay.path=" + scan.string(),
                                "camera.replay.realtime=false", "output.dir=" + out.string(),
                                "recon.tgv.iterations=60", "pipeline.matchers=2"};
  sets.insert(sets.end(), extra.begin(), extra.end());
  return ici::loadDaemonConfig(std::nullopt, sets);
}

// Runs one scan; returns its id.
std::string runScan(ici::Daemon &daemon) {
  daemon.startPipeline();
  EXPECT_TRUE(ici::test::waitCameraConnected(daemon)) << daemon.statusJson();
  EXPECT_TRUE(daemon.start(5).ok);
  EXPECT_TRUE(daemon.waitIdle(ici::test::kScanHangGuard));
  const auto last = daemon.lastScan();
  EXPECT_TRUE(last);
  return last ? last->id : "";
}

// A TempDir with a simulated 48-frame scan in scan/.
class DaemonPublish : public ::testing::Test {
protected:
  void SetUp() override {
    tmp_ = std::make_unique<ici::test::TempDir>("icid_publish");
    ici::sim::simulateScan(ici::sim::buildSpec("ei-flat", {}, {"transport.frames=48"}), tmp_->path() / "scan");
  }
  std::unique_ptr<ici::test::TempDir> tmp_;
};

TEST_F(DaemonPublish, EventsTilesAndHealthFollowTheScan) {
  const fs::path out = tmp_->path() / "out1";
  auto pub = std::make_unique<ici::MemoryPublisher>();
  ici::MemoryPublisher *p = pub.get();
  const ici::DaemonConfig cfg = replayConfig(tmp_->path() / "scan", out);
  ici::PipelineDevices devices;
  devices.publisher = std::move(pub);
  ici::Daemon daemon(cfg, ici::makeCamera(cfg.camera), std::move(devices));
  const std::string id = runScan(daemon);
  const auto events = p->events();
  ASSERT_EQ(events.size(), 2u);
  EXPECT_EQ(events[0].kind, ici::ScanEventKind::Started);
  EXPECT_EQ(events[0].scanId, id);
  EXPECT_EQ(events[0].partId, 5u);
  const ici::ScanEventInfo &end = events[1];
  EXPECT_EQ(end.kind, ici::ScanEventKind::Ended);
  EXPECT_EQ(end.status, "ok");
  EXPECT_EQ(end.verdict, ici::VerdictResult::None);
  const ici::Result r = ici::readResult(out / id);
  EXPECT_EQ(end.summary, r.summary);
  EXPECT_EQ(end.grid.width, r.grid.width);
  EXPECT_EQ(end.grid.y0Mm, r.grid.y0Mm);
  EXPECT_EQ(end.tilesPublished, end.tilesWritten);
  EXPECT_EQ(end.tilesDropped, 0u);
  EXPECT_FALSE(end.scanJson.empty());
  const auto tiles = p->tiles();
  ASSERT_EQ(tiles.size(), end.tilesWritten);
  for (const auto &t : tiles) {
    EXPECT_EQ(t.scanId, id);
    EXPECT_GE(t.first.index, 0);
    EXPECT_LE(t.first.index, t.last.index) << "tile " << t.tileRow << "," << t.tileCol;
    EXPECT_GT(t.first.hostRealNs, 1'600'000'000'000'000'000LL) << "host time is CLOCK_REALTIME";
    // The published planes are the tile the daemon wrote.
    const ici::Result tr = ici::readResult(ici::tileDirOf(out / id / "tiles", t.tileRow, t.tileCol));
    ASSERT_EQ(tr.height.size(), t.height.size());
    EXPECT_EQ(std::memcmp(tr.height.data, t.height.data, t.height.total() * 4), 0); // bit for bit, NaN too
  }
  const auto health = p->health();
  ASSERT_FALSE(health.empty());
  EXPECT_EQ(health.back().state, "idle");
  EXPECT_EQ(health.back().tilesPublished, end.tilesPublished);
  daemon.shutdown();
}

TEST_F(DaemonPublish, ABusThatCannotKeepUpCostsTilesNotTheScan) {
  const fs::path outA = tmp_->path() / "outA", outB = tmp_->path() / "outB";
  std::string a, b;
  {
    const ici::DaemonConfig cfg = replayConfig(tmp_->path() / "scan", outA);
    ici::Daemon daemon(cfg, ici::makeCamera(cfg.camera)); // no publisher at all
    a = runScan(daemon);
    daemon.shutdown();
  }
  auto pub = std::make_unique<ici::MemoryPublisher>(1500ms); // every write takes 1.5 s
  ici::MemoryPublisher *p = pub.get();
  const ici::DaemonConfig cfg = replayConfig(tmp_->path() / "scan", outB, {"dds.queue=1"});
  ici::PipelineDevices devices;
  devices.publisher = std::move(pub);
  ici::Daemon daemon(cfg, ici::makeCamera(cfg.camera), std::move(devices));
  b = runScan(daemon);
  const auto events = p->events();
  ASSERT_EQ(events.size(), 2u);
  const ici::ScanEventInfo &end = events[1];
  EXPECT_EQ(end.status, "ok");
  EXPECT_GT(end.tilesDropped, 0u) << "a 1.5 s write per tile with a one-deep queue must drop";
  EXPECT_EQ(end.tilesPublished + end.tilesDropped, end.tilesWritten);
  EXPECT_EQ(p->tiles().size(), end.tilesPublished);
  EXPECT_EQ(end.framesDropped, 0u);
  const ici::Result ra = ici::readResult(outA / a), rb = ici::readResult(outB / b);
  ASSERT_EQ(ra.height.size(), rb.height.size());
  EXPECT_EQ(std::memcmp(ra.height.data, rb.height.data, ra.height.total() * 4), 0) << "the result changed";
  EXPECT_EQ(ra.summary, rb.summary);
  const std::string health = daemon.healthJson();
  EXPECT_NE(health.find("\"tiles_dropped\":" + std::to_string(end.tilesDropped)), std::string::npos) << health;
  daemon.shutdown();
}

} // namespace
