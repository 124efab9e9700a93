// The daemon streaming from a GigE Vision camera: an in-process GV fake camera (Aravis' GVCP/GVSP on
// 127.0.0.1) serves frames rendered by ici-sim; icid opens it by address like a real camera, takes the
// geometry, lights and strobe sequence from its config and the transport from the frame counter, and
// must reconstruct the scene to the accuracy of the measurement core.

#include <gtest/gtest.h>

#include <chrono>
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <thread>

#include <fmt/format.h>

#include "core/io/result_io.h"
#include "daemon/daemon.h"
#include "daemon/daemon_config.h"
#include "drivers/camera/camera_config.h"
#include "sim/renderer.h"
#include "sim/schedule.h"
#include "sim/sim_spec.h"
#include "tests/support/gv_fake_camera.h"
#include "tests/unit/scan_wait.h"
#include "tests/unit/temp_dir.h"

namespace fs = std::filesystem;
using namespace std::chrono_literals;

TEST(DaemonGigE, ReconstructsSimulatedFramesServedOverGigEVision) {
  ici::test::TempDir tmp("icid_gv");
  const ici::sim::SimSpec spec = ici::sim::buildSpec("ei-pyramid", {}, {"transport.frames=64"});
  const ici::sim::Schedule schedule = ici::sim::makeSchedule(spec);
  const ici::sim::Renderer renderer(spec, schedule.transportMinMm, schedule.transportMaxMm);
  std::vector<cv::Mat> frames;
  for (const auto &rec : schedule.frames) frames.push_back(renderer.renderFrame(rec.transportMm, rec.light, rec.index));
  ASSERT_EQ(schedule.frames.size(), 64u); // no drops: served frame k is schedule frame k
  const ici::ScanInfo info = spec.scanInfo();
  const double stepMm = schedule.frames[1].transportMm - schedule.frames[0].transportMm;

  ici::test::GvFakeOptions opt;
  opt.frameRateHz = 25;
  ici::test::GvFakeCamera fake(frames, opt);

  // The fake's strobe sequence starts with the acquisition (the served frame k had light pattern[k mod 4]),
  // whatever frame id the camera's counter stands at: sequence_origin acquisition.
  const std::vector<int> pattern = ici::planFromFrames(info, schedule.frames).sequence.pattern();
  std::string sequence, dirs, names;
  for (size_t n = 0; n < pattern.size(); ++n) sequence += fmt::format("{}{}", n ? "," : "", pattern[n]);
  for (size_t l = 0; l < info.lights.size(); ++l) {
    const auto &d = info.lights[l].direction;
    dirs += fmt::format("{}{},{},{}", l ? "," : "", d[0], d[1], d[2]);
    names += (l ? "," : "") + info.lights[l].name;
  }
  const ici::DaemonConfig cfg = ici::loadDaemonConfig(
      std::nullopt,
      {"camera.driver=aravis", "camera.aravis.address=127.0.0.1", "camera.aravis.pixel_format=Mono8",
       fmt::format("geometry.pixel_pitch_mm={}", info.optics.pixelPitchMm),
       fmt::format("geometry.projection_center_mm={}", *info.optics.projectionCenterMm),
       fmt::format("geometry.principal_point_px=[{},{}]", info.optics.u0, info.optics.v0),
       "geometry.light_directions=[" + dirs + "]", "geometry.light_names=\"" + names + "\"",
       "geometry.sequence=[" + sequence + "]", "geometry.sequence_origin=acquisition", "transport.source=camera",
       fmt::format("transport.frame_step_mm={}", stepMm), "scan.max_frames=64", "recon.tgv.iterations=60",
       "pipeline.frame_pool=96", "pipeline.frames.capacity=96", // the whole scan fits: a busy machine drops nothing
       "output.dir=" + (tmp.path() / "out").string()});
  ici::Daemon daemon(cfg, ici::makeCamera(cfg.camera));
  daemon.startPipeline();
  ASSERT_TRUE(ici::test::waitCameraConnected(daemon)) << daemon.statusJson();
  ASSERT_TRUE(daemon.start(3).ok);
  ASSERT_TRUE(daemon.waitIdle(ici::test::kScanHangGuard));
  const auto last = daemon.lastScan();
  ASSERT_TRUE(last);
  ASSERT_EQ(last->status, "ok") << daemon.statusJson();
  EXPECT_EQ(last->frames, 64u);
  // Loopback UDP on a machine busy with ctest's other jobs lost 13 of 64 frames once (a fresh-clone run,
  // RMSE still 2.76 um): each lost frame is counted, by its counter, and the rest keep their lights. A
  // quarter lost is still a working link; more is a broken one.
  EXPECT_LE(last->dropped, 16u);
  EXPECT_EQ(fake.mismatches(), 0);

  // Transport runs from 0 at the scan's first frame, the scene's from t0: object Y here is Y + t0 there.
  const double offsetMm = schedule.frames[0].transportMm;
  const ici::Result r = ici::readResult(tmp.path() / "out" / last->id);
  const ici::Grid &g = r.grid;
  double se = 0;
  size_t n = 0, region = 0;
  for (int row = g.height / 3; row < 2 * g.height / 3; ++row) {
    for (int c = g.width / 3; c < 2 * g.width / 3; ++c) {
      ++region;
      const double h = r.height.at<float>(row, c);
      if (!std::isfinite(h)) continue; // unknown: beyond recon.tgv.fill_limit_px of every measured cell
      const double t = renderer.rasterHeightAt(g.xOf(c), g.yOf(row) - offsetMm);
      se += (h - t) * (h - t);
      ++n;
    }
  }
  const double rmse = std::sqrt(se / static_cast<double>(std::max<size_t>(n, 1)));
  std::printf("ei-pyramid, 64 frames over GigE Vision: RMSE %.2f um over %zu of %zu central cells (limit 10 um)\n",
              rmse * 1e3, n, region);
  EXPECT_GT(n, region / 2) << "most central cells have a height";
  EXPECT_LT(rmse, 0.010) << "over " << n << " cells";
  daemon.shutdown();
}
