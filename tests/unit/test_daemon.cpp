// The daemon in one process, threads and all: a recorded scan replayed through the pipeline gives the
// same result as ici-recon's offline reconstruction of it; commands in the wrong state are rejected and
// change nothing; a scan that cannot complete is written as failed and latches the fault until reset;
// recording writes an ici-scan/1 directory that reads back frame for frame.

#include <gtest/gtest.h>

#include <chrono>
#include <cmath>
#include <filesystem>
#include <fstream>
#include <sstream>
#include <thread>

#include "core/io/result_io.h"
#include "core/io/scan_io.h"
#include "core/reconstructor.h"
#include "daemon/daemon.h"
#include "daemon/daemon_config.h"
#include "drivers/camera/camera_config.h"
#include "sim/sim_spec.h"
#include "sim/simulate.h"
#include "tests/unit/scan_wait.h"
#include "tests/unit/temp_dir.h"

namespace fs = std::filesystem;
using namespace std::chrono_literals;

namespace {

void simulate(const std::string &preset, const std::vector<std::string> &overrides, const fs::path &dir) {
  ici::sim::simulateScan(ici::sim::buildSpec(preset, {}, overrides), dir);
}

ici::DaemonConfig replayConfig(const fs::path &scan, const fs::path &out, std::vector<std::string> extra = {}) {
  std::vector<std::string> sets{"camera.driver=replay",
                                "camera.replay.path=" + scan.string(),
                                "camera.replay.realtime=false",
                                "output.dir=" + out.string(),
                                "recon.tgv.iterations=60",
                                "pipeline.matchers=2"};
  sets.insert(sets.end(), extra.begin(), extra.end());
  return ici::loadDaemonConfig(std::nullopt, sets);
}

std::string slurp(const fs::path &p) {
  std::ifstream in(p);
  std::stringstream s;
  s << in.rdbuf();
  return s.str();
}

// Largest difference between two float rasters; NaN must match NaN (counted in `nanMismatch`).
double maxDiff(const cv::Mat &a, const cv::Mat &b, int &nanMismatch) {
  EXPECT_EQ(a.size(), b.size());
  EXPECT_EQ(a.type(), b.type());
  double worst = 0;
  const int ch = a.channels();
  for (int r = 0; r < a.rows; ++r) {
    const float *pa = a.ptr<float>(r);
    const float *pb = b.ptr<float>(r);
    for (int c = 0; c < a.cols * ch; ++c) {
      if (std::isnan(pa[c]) || std::isnan(pb[c])) {
        nanMismatch += std::isnan(pa[c]) != std::isnan(pb[c]);
        continue;
      }
      worst = std::max(worst, static_cast<double>(std::abs(pa[c] - pb[c])));
    }
  }
  return worst;
}

} // namespace

namespace {

// Replays `scan` through the daemon (two matchers) and checks its result against ici-recon's path.
void expectReplayEqualsOffline(const fs::path &scan, const fs::path &out, size_t frames) {
  const ici::DaemonConfig cfg = replayConfig(scan, out);
  ici::Daemon daemon(cfg, ici::makeCamera(cfg.camera));
  daemon.startPipeline();
  ASSERT_TRUE(ici::test::waitCameraConnected(daemon)) << daemon.statusJson();
  ASSERT_TRUE(daemon.start(42).ok);
  ASSERT_TRUE(daemon.waitIdle(180s));
  const auto last = daemon.lastScan();
  ASSERT_TRUE(last);
  EXPECT_EQ(last->status, "ok") << daemon.statusJson();
  EXPECT_EQ(last->partId, 42u);
  EXPECT_EQ(last->frames, frames);
  EXPECT_EQ(last->dropped, 0u);
  EXPECT_GT(last->tiles, 0u);

  const fs::path dir = out / last->id;
  const ici::Result streamed = ici::readResult(dir);
  const std::string json = slurp(dir / "scan.json");
  EXPECT_NE(json.find("\"status\":\"ok\""), std::string::npos) << json;
  EXPECT_NE(json.find("\"part_id\":42"), std::string::npos) << json;
  // What a Python reader gets from the summary: numbers as numbers, lists as lists (issue 23).
  const std::string py =
      "/usr/bin/python3 -c \"import json, sys; s = json.load(open(sys.argv[1]))['summary']; "
      "print(type(s['height_unit_mm']).__name__, type(s['frames']).__name__, type(s['baselines_frames']).__name__, "
      "s['baselines_frames'], "
      "type(s['search_height_range_mm']).__name__, type(s['recipe']).__name__)\" " +
      (dir / "scan.json").string();
  FILE *pipe = popen(py.c_str(), "r");
  ASSERT_NE(pipe, nullptr);
  char buf[256] = {};
  const size_t got = fread(buf, 1, sizeof buf - 1, pipe);
  ASSERT_EQ(pclose(pipe), 0) << std::string(buf, got);
  EXPECT_EQ(std::string(buf, got), "float int list " + streamed.summary.at("baselines_frames") + " list str\n") << json;
  size_t tiles = 0;
  for (const auto &e : fs::directory_iterator(dir / "tiles")) tiles += fs::exists(e.path() / "result.yaml");
  EXPECT_EQ(tiles, last->tiles);

  // ici-recon's path: the same frames, one thread.
  ici::ScanReader reader(scan);
  ici::Reconstructor recon(reader.info(), ici::planFromFrames(reader.info(), reader.frames()), cfg.recon);
  for (const auto &rec : reader.frames()) recon.addFrame(rec, reader.readFrame(rec));
  const ici::Result offline = recon.finish();

  ASSERT_EQ(streamed.grid.width, offline.grid.width);
  ASSERT_EQ(streamed.grid.height, offline.grid.height);
  EXPECT_DOUBLE_EQ(streamed.grid.x0Mm, offline.grid.x0Mm);
  EXPECT_DOUBLE_EQ(streamed.grid.y0Mm, offline.grid.y0Mm);
  int nan = 0;
  EXPECT_LE(maxDiff(streamed.height, offline.height, nan), 1e-6);
  EXPECT_LE(maxDiff(streamed.confidence, offline.confidence, nan), 1e-6);
  EXPECT_LE(maxDiff(streamed.normals, offline.normals, nan), 1e-6);
  ASSERT_EQ(streamed.lights.size(), offline.lights.size());
  for (size_t l = 0; l < offline.lights.size(); ++l) {
    EXPECT_LE(maxDiff(streamed.lights[l].height, offline.lights[l].height, nan), 1e-6);
    EXPECT_LE(maxDiff(streamed.lights[l].confidence, offline.lights[l].confidence, nan), 1e-6);
  }
  EXPECT_EQ(nan, 0);
  EXPECT_EQ(cv::norm(streamed.texture, offline.texture, cv::NORM_INF), 0.0);
  // The summary's cell counts, the finisher's included, are ici-recon's.
  for (const char *key : {"cells_measured", "cells_filled", "cells_unknown", "cells_unanchored", "cells_normals_only",
                          "normal_outliers", "height_min_mm", "height_max_mm"}) {
    ASSERT_EQ(streamed.summary.count(key), offline.summary.count(key)) << key << "\n" << json;
    if (offline.summary.count(key)) {
      EXPECT_EQ(streamed.summary.at(key), offline.summary.at(key)) << key;
    }
  }
  EXPECT_TRUE(offline.summary.count("cells_unanchored")) << "the anchor limit is on by default";
  daemon.shutdown();
}

} // namespace

TEST(Daemon, ReplayedScanEqualsOfflineReconstruction) {
  ici::test::TempDir tmp("icid_daemon");
  const fs::path scan = tmp.path() / "scan";
  simulate("ei-pyramid", {"transport.frames=48"}, scan);
  expectReplayEqualsOffline(scan, tmp.path() / "out", 48);
}

// One light on two matchers: the second matcher has no light of its own and matches the reverse
// direction of the first one's pairs (docs/daemon.md); the result must not change by a bit.
TEST(Daemon, AOneLightScanOnTwoMatchersEqualsOfflineReconstruction) {
  ici::test::TempDir tmp("icid_daemon");
  const fs::path scan = tmp.path() / "scan";
  simulate("ei-pyramid", {"transport.frames=40", "lights.count=1"}, scan);
  expectReplayEqualsOffline(scan, tmp.path() / "out", 40);
}

TEST(Daemon, CommandsInTheWrongStateAreRejectedAndChangeNothing) {
  ici::test::TempDir tmp("icid_daemon");
  const fs::path scan = tmp.path() / "scan";
  simulate("ei-flat", {"transport.frames=400"}, scan);
  // Paced replay, so the scan is still running when the commands arrive.
  const ici::DaemonConfig cfg = replayConfig(scan, tmp.path() / "out", {"camera.replay.realtime=true"});
  ici::Daemon daemon(cfg, ici::makeCamera(cfg.camera));
  daemon.startPipeline();
  ASSERT_TRUE(ici::test::waitCameraConnected(daemon)) << daemon.statusJson();
  EXPECT_FALSE(daemon.stop().ok);
  EXPECT_FALSE(daemon.reset().ok);
  EXPECT_FALSE(daemon.abort().ok);
  EXPECT_EQ(daemon.state(), ici::DaemonState::Idle);
  ASSERT_TRUE(daemon.start(1).ok);
  const ici::CommandOutcome again = daemon.start(2);
  EXPECT_FALSE(again.ok);
  EXPECT_NE(again.error.find("not idle"), std::string::npos) << again.error;
  EXPECT_FALSE(daemon.reset().ok);
  EXPECT_EQ(daemon.rejectedCommands(), 5u);
  EXPECT_EQ(daemon.acceptedCommands(), 1u);
  std::this_thread::sleep_for(300ms);
  ASSERT_TRUE(daemon.abort().ok);
  ASSERT_TRUE(daemon.waitIdle(60s));
  EXPECT_EQ(daemon.state(), ici::DaemonState::Idle); // an abort is not a fault
  const auto last = daemon.lastScan();
  ASSERT_TRUE(last);
  EXPECT_EQ(last->status, "aborted");
  EXPECT_EQ(last->partId, 1u);
  const fs::path dir = tmp.path() / "out" / last->id;
  EXPECT_EQ(ici::readResult(dir).status, "failed"); // never published as good
  EXPECT_NE(slurp(dir / "scan.json").find("\"status\":\"aborted\""), std::string::npos);
  // An aborted part was not measured: it fails, whatever its recipe (here the implicit one, no tolerances).
  EXPECT_EQ(last->verdict.result, ici::VerdictResult::Fail);
  ASSERT_EQ(last->verdict.reasons.size(), 1u);
  EXPECT_EQ(last->verdict.reasons[0].rfind("scan aborted: ", 0), 0u) << last->verdict.reasons[0];
  EXPECT_EQ(daemon.counters().verdict, ici::VerdictResult::Fail);
  EXPECT_NE(slurp(dir / "scan.json").find("\"verdict\":{\"result\":\"fail\""), std::string::npos);
  // Without recipes only recipe 0 exists: another is refused and nothing changes.
  const ici::CommandOutcome unknown = daemon.start(3, 1);
  EXPECT_FALSE(unknown.ok);
  EXPECT_EQ(unknown.refusal, ici::Refusal::UnknownRecipe);
  EXPECT_EQ(daemon.state(), ici::DaemonState::Idle);
  EXPECT_EQ(daemon.lastScan()->id, last->id);
  daemon.shutdown();
}

TEST(Daemon, AScanThatCannotCompleteIsFailedAndTheFaultLatchesUntilReset) {
  ici::test::TempDir tmp("icid_daemon");
  const fs::path scan = tmp.path() / "scan";
  simulate("ei-flat", {"transport.frames=40"}, scan);
  ici::ScanReader reader(scan);
  const fs::path victim = reader.framePath(reader.frames()[20].index);
  const fs::path kept = tmp.path() / "kept.png";
  fs::rename(victim, kept);
  const ici::DaemonConfig cfg = replayConfig(scan, tmp.path() / "out");
  ici::Daemon daemon(cfg, ici::makeCamera(cfg.camera));
  daemon.startPipeline();
  ASSERT_TRUE(ici::test::waitCameraConnected(daemon)) << daemon.statusJson();
  ASSERT_TRUE(daemon.start(5).ok);
  ASSERT_TRUE(daemon.waitIdle(ici::test::kScanHangGuard));
  EXPECT_EQ(daemon.state(), ici::DaemonState::Fault);
  const std::string status = daemon.statusJson();
  EXPECT_NE(status.find(victim.filename().string()), std::string::npos) << status;
  const auto failed = daemon.lastScan();
  ASSERT_TRUE(failed);
  EXPECT_EQ(failed->status, "failed");
  EXPECT_EQ(failed->verdict.result, ici::VerdictResult::Fail); // a scan that failed never passes
  EXPECT_EQ(ici::readResult(tmp.path() / "out" / failed->id).status, "failed");
  EXPECT_FALSE(daemon.start(6).ok); // fault latched

  fs::rename(kept, victim);
  ASSERT_TRUE(daemon.reset().ok);
  ASSERT_TRUE(ici::test::waitCameraConnected(daemon)) << daemon.statusJson(); // the camera is reopened after its failure
  ASSERT_TRUE(daemon.start(6).ok);
  ASSERT_TRUE(daemon.waitIdle(ici::test::kScanHangGuard));
  EXPECT_EQ(daemon.state(), ici::DaemonState::Idle);
  EXPECT_EQ(daemon.lastScan()->status, "ok");
  EXPECT_EQ(daemon.lastScan()->verdict.result, ici::VerdictResult::None); // no tolerances: not judged
  EXPECT_EQ(daemon.counters().verdict, ici::VerdictResult::None);
  daemon.shutdown();
}

// A plate without texture, with sensor noise: the noise gives matches, but no two lights agree anywhere, so the
// anchor limit leaves every cell unknown (docs/reconstruction.md). The scan is ok, has no height, and its
// summary says how many heights the limit took, as ici-recon's does.
TEST(Daemon, APlateNothingAnchorsHasNoHeightAndCountsWhatTheLimitTook) {
  ici::test::TempDir tmp("icid_daemon");
  const fs::path scan = tmp.path() / "scan";
  simulate("ei-flat", {"transport.frames=40", "texture.contrast=0"}, scan);
  expectReplayEqualsOffline(scan, tmp.path() / "out", 40);
  const auto id = [&] {
    for (const auto &e : fs::directory_iterator(tmp.path() / "out"))
      if (fs::exists(e.path() / "scan.json")) return e.path();
    return fs::path();
  }();
  ASSERT_FALSE(id.empty());
  const ici::Result r = ici::readResult(id);
  EXPECT_GT(std::stoll(r.summary.at("cells_unanchored")), 0);
  EXPECT_EQ(r.summary.at("cells_measured"), "0");
  EXPECT_EQ(r.summary.at("height_min_mm"), "nan"); // null in result.yaml and scan.json
  const std::string json = slurp(id / "scan.json");
  EXPECT_NE(json.find("\"height_min_mm\":null"), std::string::npos) << json;
}

// A scan long enough for its pairs that measures no height (a plate without texture, a noiseless sensor)
// fails with a message that points at the scene and the transport, not at the scan's length
// (docs/daemon.md).
TEST(Daemon, AScanThatMeasuresNothingSaysWhy) {
  ici::test::TempDir tmp("icid_daemon");
  const fs::path scan = tmp.path() / "scan";
  simulate("ei-flat", {"transport.frames=40", "texture.contrast=0", "sensor.noise=false"}, scan);
  const ici::DaemonConfig cfg = replayConfig(scan, tmp.path() / "out");
  ici::Daemon daemon(cfg, ici::makeCamera(cfg.camera));
  daemon.startPipeline();
  ASSERT_TRUE(ici::test::waitCameraConnected(daemon)) << daemon.statusJson();
  ASSERT_TRUE(daemon.start(7).ok);
  ASSERT_TRUE(daemon.waitIdle(ici::test::kScanHangGuard));
  const auto failed = daemon.lastScan();
  ASSERT_TRUE(failed);
  EXPECT_EQ(failed->status, "failed");
  const std::string status = daemon.statusJson();
  EXPECT_NE(status.find("no height was measured in 40 frames: no match passed its checks"), std::string::npos)
      << status;
  EXPECT_EQ(status.find("too few"), std::string::npos) << status;
  daemon.shutdown();
}

TEST(Daemon, DroppedFramesAreCountedAndTheRecordingReadsBack) {
  ici::test::TempDir tmp("icid_daemon");
  const fs::path scan = tmp.path() / "scan";
  simulate("ei-flat", {"transport.frames=48", "transport.drop=0.1"}, scan);
  ici::ScanReader reader(scan);
  const auto &frames = reader.frames();
  const auto gaps = static_cast<uint64_t>(frames.back().index - frames.front().index + 1) - frames.size();
  ASSERT_GT(gaps, 0u);
  const ici::DaemonConfig cfg =
      replayConfig(scan, tmp.path() / "out", {"record.dir=" + (tmp.path() / "rec").string()});
  ici::Daemon daemon(cfg, ici::makeCamera(cfg.camera));
  daemon.startPipeline();
  ASSERT_TRUE(ici::test::waitCameraConnected(daemon)) << daemon.statusJson();
  ASSERT_TRUE(daemon.start(9).ok);
  ASSERT_TRUE(daemon.waitIdle(ici::test::kScanHangGuard));
  const auto last = daemon.lastScan();
  ASSERT_TRUE(last);
  EXPECT_EQ(last->status, "ok");
  EXPECT_EQ(last->frames, frames.size());
  EXPECT_EQ(last->dropped, gaps);

  ici::ScanReader recorded(tmp.path() / "rec" / last->id);
  ASSERT_EQ(recorded.frames().size(), frames.size());
  for (size_t i = 0; i < frames.size(); ++i) {
    EXPECT_EQ(recorded.frames()[i].index, frames[i].index);
    EXPECT_EQ(recorded.frames()[i].light, frames[i].light);
    EXPECT_DOUBLE_EQ(recorded.frames()[i].transportMm, frames[i].transportMm);
  }
  EXPECT_EQ(cv::norm(recorded.readFrame(recorded.frames()[7]), reader.readFrame(frames[7]), cv::NORM_INF), 0.0);
  daemon.shutdown();

  // The same scan where fewer losses are tolerated than it has: failed with frames_lost, never ok.
  const double share = static_cast<double>(gaps) / static_cast<double>(gaps + frames.size());
  const ici::DaemonConfig strict =
      replayConfig(scan, tmp.path() / "out2", {"scan.max_dropped_fraction=" + std::to_string(share / 2)});
  ici::Daemon daemon2(strict, ici::makeCamera(strict.camera));
  daemon2.startPipeline();
  ASSERT_TRUE(ici::test::waitCameraConnected(daemon2)) << daemon2.statusJson();
  ASSERT_TRUE(daemon2.start(10).ok);
  ASSERT_TRUE(daemon2.waitIdle(ici::test::kScanHangGuard));
  const auto lost = daemon2.lastScan();
  ASSERT_TRUE(lost);
  EXPECT_EQ(lost->status, "failed");
  EXPECT_EQ(lost->dropped, gaps);
  EXPECT_EQ(daemon2.counters().faultCode, ici::FaultCode::FramesLost);
  EXPECT_EQ(lost->verdict.result, ici::VerdictResult::Fail);
  daemon2.shutdown();
}
