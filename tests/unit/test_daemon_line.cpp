// The daemon with its line devices, in one process: the sim strobe (strobe.mode select) records exactly
// one pulse per camera frame counter, on the light the demux assigns, over a 1000-frame scan with
// dropped frames; a stage encoder that stops answering mid-scan fails the scan (fallback fault) or is
// bridged at the nominal speed (fallback nominal), counted; one that freezes or runs backwards under a
// moving part fails the scan (encoder_lost, transport.encoder.stall_frames).

#include <gtest/gtest.h>

#include <atomic>
#include <chrono>
#include <filesystem>
#include <fstream>
#include <iterator>
#include <map>
#include <memory>
#include <thread>

#include "core/clock.h"
#include "core/io/scan_io.h"
#include "daemon/daemon.h"
#include "daemon/daemon_config.h"
#include "drivers/camera/camera_config.h"
#include "drivers/encoder/sim_encoder.h"
#include "drivers/strobe/sim_strobe.h"
#include "sim/schedule.h"
#include "sim/sim_spec.h"
#include "tests/unit/scan_wait.h"
#include "tests/unit/temp_dir.h"

namespace fs = std::filesystem;
using namespace std::chrono_literals;

TEST(DaemonLine, SimStrobePulsesOncePerFrameCounterInSequenceOver1000FramesWithDrops) {
  ici::test::TempDir tmp("icid_line");
  const std::vector<std::string> scene{"transport.frames=1000", "transport.drop=0.03"};
  const ici::sim::Schedule schedule = ici::sim::makeSchedule(ici::sim::buildSpec("ei-flat", {}, scene));
  ASSERT_GT(schedule.dropped.size(), 10u);
  std::vector<std::string> sets{"camera.sim.scene=ei-flat",
                                "camera.sim.overrides=[\"transport.frames=1000\", \"transport.drop=0.03\"]",
                                "camera.sim.frame_rate_hz=25", // a free-running camera: the strobe follows its clock
                                "strobe.mode=select",
                                "strobe.lines=[0, 1, 2, 3]",
                                "output.dir=" + (tmp.path() / "out").string(),
                                "record.dir=" + (tmp.path() / "rec").string(),
                                "recon.tgv.iterations=20"};
  const ici::DaemonConfig cfg = ici::loadDaemonConfig(std::nullopt, sets);
  auto strobe = std::make_unique<ici::SimStrobe>(4);
  const ici::SimStrobe *sim = strobe.get();
  ici::PipelineDevices devices;
  devices.strobe = std::move(strobe);
  ici::Daemon daemon(cfg, ici::makeCamera(cfg.camera), std::move(devices));
  daemon.startPipeline();
  ASSERT_TRUE(ici::test::waitCameraConnected(daemon)) << daemon.statusJson();
  ASSERT_TRUE(daemon.start(3).ok);
  ASSERT_TRUE(daemon.waitIdle(600s));
  const auto last = daemon.lastScan();
  ASSERT_TRUE(last);
  daemon.shutdown(); // the strobe thread stops: its pulses can be read

  // The frames the daemon received and the light it assigned to each (recorded).
  ici::ScanReader recorded(tmp.path() / "rec" / last->id);
  std::map<int64_t, int> lightOf;
  for (const auto &f : recorded.frames()) lightOf[f.index] = f.light;
  const int64_t first = schedule.frames.front().index, lastCounter = schedule.frames.back().index;
  EXPECT_EQ(last->frames, schedule.frames.size());
  // The camera's gaps, plus whatever the pipeline shed to keep up (ring policy drop).
  EXPECT_GE(last->dropped, static_cast<uint64_t>(lastCounter - first + 1) - schedule.frames.size());

  const std::vector<ici::StrobePulse> pulses = sim->pulses();
  ASSERT_EQ(sim->droppedPulses(), 0u);
  std::map<int64_t, int> pulsed; // counter -> pulses
  int64_t previous = first - 1;
  size_t beyond = 0;
  for (const auto &p : pulses) {
    EXPECT_EQ(p.frameCounter, previous + 1) << "pulses out of counter order";
    previous = p.frameCounter;
    EXPECT_EQ(p.light, static_cast<int>(p.frameCounter % 4)) << "counter " << p.frameCounter;
    EXPECT_GE(p.fallNs, p.riseNs);
    ++pulsed[p.frameCounter];
    if (p.frameCounter > lastCounter) ++beyond;
    const auto it = lightOf.find(p.frameCounter);
    if (it != lightOf.end()) {
      EXPECT_EQ(it->second, p.light) << "demux and strobe disagree at " << p.frameCounter;
    }
  }
  // Every counter of the scan, dropped frames included, exactly once.
  for (int64_t n = first; n <= lastCounter; ++n) EXPECT_EQ(pulsed[n], 1) << "counter " << n;
  // After the last frame the strobe goes on selecting the next exposures' lights on the camera's clock
  // (it cannot know that the camera stops) until the scan's end stops it: one or two periods on a quiet
  // machine, 3 seen under ctest's load (CI). A strobe that never stopped would pulse on to shutdown;
  // 12 periods (0.5 s at 25 frames/s) tells the two apart.
  EXPECT_LE(beyond, 12u);
  std::cout << pulses.size() << " pulses for counters " << first << ".." << lastCounter << " ("
            << schedule.dropped.size() << " dropped frames), " << beyond << " after the last frame, "
            << daemon.pipeline().strobeLate() << " late\n";
}

namespace {

// A 48-frame paced sim scan placed by a SimEncoder that stops answering after `answerFrames` frames.
struct EncoderRun {
  ici::ScanReport report;
  uint64_t fallbackFrames = 0;
  ici::FaultCode fault = ici::FaultCode::None;
};

// void, with the result in *out, so that its ASSERTs stop it (callers wrap it in ASSERT_NO_FATAL_FAILURE).
void runWithEncoder(const fs::path &tmp, const std::string &fallback, uint64_t answerFrames, EncoderRun *out) {
  // 20 frames/s and the scene's 0.0507 mm step: 1.014 mm/s.
  std::vector<std::string> sets{"camera.sim.scene=ei-flat", "camera.sim.overrides=[\"transport.frames=48\"]",
                                "camera.sim.frame_rate_hz=20", "transport.source=encoder", "transport.speed_mm_s=1.014",
                                "transport.encoder.stale_ms=50", "transport.encoder.fallback=" + fallback,
                                // The sim camera renders by frame index, the SimEncoder by the clock: on a
                                // slow machine (TSan) they part, which the transport check would rightly
                                // refuse first; this test is about the encoder's faults.
                                "recon.match.transport_check=warn", "output.dir=" + (tmp / "out").string(),
                                "recon.tgv.iterations=20"};
  const ici::DaemonConfig cfg = ici::loadDaemonConfig(std::nullopt, sets);
  auto encoder = std::make_unique<ici::SimEncoder>(ici::SimEncoder::constantSpeed(1.014, 500.0), 1000.0, 50);
  ici::SimEncoder *enc = encoder.get();
  ici::PipelineDevices devices;
  devices.encoder = std::move(encoder);
  ici::Daemon daemon(cfg, ici::makeCamera(cfg.camera), std::move(devices));
  daemon.startPipeline();
  ASSERT_TRUE(ici::test::waitCameraConnected(daemon)) << daemon.statusJson();
  for (int i = 0; i < 3000 && !enc->fresh(); ++i) std::this_thread::sleep_for(10ms);
  EncoderRun &run = *out;
  ASSERT_TRUE(daemon.start(1).ok);
  for (int i = 0; i < 3000 && daemon.counters().framesAcquired < answerFrames; ++i) std::this_thread::sleep_for(5ms);
  enc->setAnswering(false);
  ASSERT_TRUE(daemon.waitIdle(ici::test::kScanHangGuard));
  ASSERT_TRUE(daemon.lastScan());
  run.report = *daemon.lastScan();
  run.fault = daemon.counters().faultCode;
  daemon.shutdown();
  // Frames placed at the nominal speed, as scan.json counts them.
  std::ifstream in(tmp / "out" / run.report.id / "scan.json");
  const std::string doc((std::istreambuf_iterator<char>(in)), std::istreambuf_iterator<char>());
  const std::string key = "\"encoder_fallback_frames\":";
  const size_t at = doc.find(key);
  EXPECT_NE(at, std::string::npos) << "scan.json without encoder_fallback_frames";
  if (at != std::string::npos) run.fallbackFrames = std::stoull(doc.substr(at + key.size()));
}

} // namespace

TEST(DaemonLine, AnEncoderThatStopsAnsweringFailsTheScan) {
  ici::test::TempDir tmp("icid_line");
  EncoderRun run;
  ASSERT_NO_FATAL_FAILURE(runWithEncoder(tmp.path(), "fault", 10, &run));
  EXPECT_EQ(run.report.status, "failed");
  EXPECT_EQ(run.fault, ici::FaultCode::EncoderLost);
  EXPECT_GE(run.report.frames, 10u);
  EXPECT_LT(run.report.frames, 48u);
  EXPECT_EQ(run.fallbackFrames, 0u);
}

TEST(DaemonLine, AnEncoderThatStopsAnsweringIsBridgedAtNominalSpeedWhenConfigured) {
  ici::test::TempDir tmp("icid_line");
  EncoderRun run;
  ASSERT_NO_FATAL_FAILURE(runWithEncoder(tmp.path(), "nominal", 10, &run));
  EXPECT_EQ(run.report.status, "ok");
  EXPECT_EQ(run.fault, ici::FaultCode::None);
  EXPECT_EQ(run.report.frames, 48u);
  EXPECT_GT(run.fallbackFrames, 0u); // the encoder really went silent, and the frames after were bridged
  EXPECT_LE(run.fallbackFrames, 48u - 10u);
}

TEST(DaemonLine, AStartWithAStaleEncoderIsRefusedWithTheReason) {
  ici::test::TempDir tmp("icid_line");
  const ici::DaemonConfig cfg = ici::loadDaemonConfig(
      std::nullopt, {"camera.sim.scene=ei-flat", "camera.sim.overrides=[\"transport.frames=8\"]",
                     "transport.source=encoder", "transport.encoder.stale_ms=50",
                     "output.dir=" + (tmp.path() / "out").string()});
  auto encoder = std::make_unique<ici::SimEncoder>(ici::SimEncoder::constantSpeed(1.0), 1000.0, 50);
  encoder->setAnswering(false);
  ici::PipelineDevices devices;
  devices.encoder = std::move(encoder);
  ici::Daemon daemon(cfg, ici::makeCamera(cfg.camera), std::move(devices));
  daemon.startPipeline();
  ASSERT_TRUE(ici::test::waitCameraConnected(daemon)) << daemon.statusJson();
  const ici::CommandOutcome o = daemon.start(1);
  EXPECT_FALSE(o.ok);
  EXPECT_EQ(o.refusal, ici::Refusal::Unavailable);
  EXPECT_NE(o.error.find("encoder"), std::string::npos) << o.error;
  EXPECT_EQ(daemon.state(), ici::DaemonState::Idle);
  EXPECT_NE(daemon.healthJson().find("\"encoder\":{"), std::string::npos);
  daemon.shutdown();
}

namespace {

// A paced 48-frame sim scan (the part moves at 1.014 mm/s, 20 frames/s) placed by a SimEncoder that
// follows the part until the scan has 10 frames, then stands still (frozen counter) or runs back.
// void, with the results in the out-parameters, so that its ASSERTs stop it. The encoder keeps sending
// samples in both faults, so staleness is not what these tests are about: stale_ms is 500, not the 50 of
// the other tests here, because under ThreadSanitizer on a loaded machine the sim encoder's thread
// sometimes went 50 ms without a sample, and the scan failed as "encoder lost" before the fault began.
void runWithMotionFault(const fs::path &tmp, bool backwards, ici::ScanReport *report, ici::FaultCode *fault,
                        std::string *status) {
  std::vector<std::string> sets{"camera.sim.scene=ei-flat",
                                "camera.sim.overrides=[\"transport.frames=48\"]",
                                "camera.sim.frame_rate_hz=20",
                                "transport.source=encoder",
                                "transport.speed_mm_s=1.014",
                                "transport.encoder.stale_ms=500",
                                "recon.match.transport_check=warn", // as in runWithEncoder
                                "output.dir=" + (tmp / "out").string(),
                                "recon.tgv.iterations=20"};
  const ici::DaemonConfig cfg = ici::loadDaemonConfig(std::nullopt, sets);
  auto switchAt = std::make_shared<std::atomic<double>>(1e9); // seconds since the encoder's start
  auto encoder = std::make_unique<ici::SimEncoder>(
      [switchAt, backwards](double t) {
        const double s = switchAt->load();
        return 1.014 * (t <= s ? t : backwards ? 2.0 * s - t : s);
      },
      1000.0, 50);
  ici::SimEncoder *enc = encoder.get();
  ici::PipelineDevices devices;
  devices.encoder = std::move(encoder);
  ici::Daemon daemon(cfg, ici::makeCamera(cfg.camera), std::move(devices));
  daemon.startPipeline();
  ASSERT_TRUE(ici::test::waitCameraConnected(daemon)) << daemon.statusJson();
  for (int i = 0; i < 3000 && !enc->fresh(); ++i) std::this_thread::sleep_for(10ms);
  ASSERT_TRUE(daemon.start(1).ok);
  for (int i = 0; i < 3000 && daemon.counters().framesAcquired < 10; ++i) std::this_thread::sleep_for(5ms);
  switchAt->store(static_cast<double>(ici::monotonicNs() - enc->startNs()) * 1e-9);
  ASSERT_TRUE(daemon.waitIdle(ici::test::kScanHangGuard));
  ASSERT_TRUE(daemon.lastScan());
  *report = *daemon.lastScan();
  *fault = daemon.counters().faultCode;
  *status = daemon.statusJson();
  daemon.shutdown();
}

} // namespace

TEST(DaemonLine, AFrozenEncoderUnderAMovingPartFailsTheScan) {
  ici::test::TempDir tmp("icid_line");
  ici::ScanReport report;
  ici::FaultCode fault = ici::FaultCode::None;
  std::string status;
  ASSERT_NO_FATAL_FAILURE(runWithMotionFault(tmp.path(), false, &report, &fault, &status));
  EXPECT_EQ(report.status, "failed");
  EXPECT_EQ(fault, ici::FaultCode::EncoderLost);
  EXPECT_LT(report.frames, 48u);
  EXPECT_NE(status.find("encoder frozen or stage stopped"), std::string::npos) << status;
}

TEST(DaemonLine, AnEncoderRunningBackwardsFailsTheScan) {
  ici::test::TempDir tmp("icid_line");
  ici::ScanReport report;
  ici::FaultCode fault = ici::FaultCode::None;
  std::string status;
  ASSERT_NO_FATAL_FAILURE(runWithMotionFault(tmp.path(), true, &report, &fault, &status));
  EXPECT_EQ(report.status, "failed");
  EXPECT_EQ(fault, ici::FaultCode::EncoderLost);
  EXPECT_LT(report.frames, 48u);
  EXPECT_NE(status.find("encoder ran backwards"), std::string::npos) << status;
}
