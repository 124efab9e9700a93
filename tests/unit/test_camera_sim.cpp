// SimCamera: the frames, ids, meta and end of the simulated scan equal what ici-sim writes for the
// same scene (an ici-sim scan is rendered into a temp dir and read back).

#include <gtest/gtest.h>

#include "core/io/scan_io.h"
#include "core/recon_setup.h"
#include "drivers/camera/sim_camera.h"
#include "sim/simulate.h"
#include "tests/unit/temp_dir.h"

namespace {

using namespace std::chrono_literals;
using ici::GrabStatus;

const std::vector<std::string> kTiny = {"sensor.width=64", "sensor.height=48", "transport.frames=12"};

std::vector<std::string> with(std::vector<std::string> a, const std::vector<std::string> &b) {
  a.insert(a.end(), b.begin(), b.end());
  return a;
}

// ici-sim's scan of the same scene, the reference the camera must reproduce.
void writeReference(const std::vector<std::string> &overrides, const std::filesystem::path &dir) {
  ici::sim::simulateScan(ici::sim::buildSpec("ei-pyramid", {}, overrides), dir);
}

bool sameImage(const cv::Mat &a, const cv::Mat &b) {
  return a.size() == b.size() && a.type() == b.type() && cv::countNonZero(a != b) == 0;
}

void expectPlaysReference(const std::vector<std::string> &overrides, int renderThreads) {
  ici::test::TempDir tmp("ici_camera_sim");
  writeReference(overrides, tmp.path() / "scan");
  const ici::ScanReader ref(tmp.path() / "scan");

  ici::SimCamera cam({"ei-pyramid", overrides, 0.0, renderThreads});
  cam.open();
  EXPECT_EQ(cam.sensor().width, ref.info().sensor.width);
  EXPECT_EQ(cam.sensor().height, ref.info().sensor.height);
  EXPECT_EQ(cam.sensor().bitDepth, ref.info().sensor.bitDepth);
  cam.start();
  cv::Mat frame;
  ici::FrameMeta meta;
  for (const ici::FrameRecord &rec : ref.frames()) {
    ASSERT_EQ(cam.grab(frame, meta, 1s), GrabStatus::Frame) << cam.lastError();
    EXPECT_EQ(meta.frameId, rec.index);
    EXPECT_EQ(meta.timestampNs, rec.timestampNs);
    ASSERT_TRUE(meta.transportMm && meta.light);
    EXPECT_DOUBLE_EQ(*meta.transportMm, rec.transportMm);
    EXPECT_EQ(*meta.light, rec.light);
    EXPECT_GT(meta.hostTimestampNs, 0);
    EXPECT_TRUE(sameImage(frame, ref.readFrame(rec))) << "frame " << rec.index << " differs from ici-sim's";
  }
  EXPECT_EQ(cam.grab(frame, meta, 1s), GrabStatus::EndOfStream);
  EXPECT_EQ(cam.grab(frame, meta, 1s), GrabStatus::EndOfStream);
  EXPECT_EQ(cam.health().framesCompleted, ref.frames().size());
}

} // namespace

TEST(SimCamera, FramesEqualIciSim) { expectPlaysReference(kTiny, 0); }

TEST(SimCamera, FramesEqualIciSimAt16BitsAndOtherThreadCounts) {
  expectPlaysReference(with(kTiny, {"sensor.bits=16"}), 3);
  expectPlaysReference(kTiny, 1);
}

TEST(SimCamera, DroppedFramesLeaveGapsInTheIds) {
  const auto overrides = with(kTiny, {"transport.frames=30", "transport.drop=0.3"});
  ici::test::TempDir tmp("ici_camera_sim");
  writeReference(overrides, tmp.path() / "scan");
  const ici::ScanReader ref(tmp.path() / "scan");
  ASSERT_LT(ref.frames().size(), 30u) << "the scene should drop frames";

  ici::SimCamera cam({"ei-pyramid", overrides, 0.0, 2});
  cam.open();
  cam.start();
  cv::Mat frame;
  ici::FrameMeta meta;
  std::vector<int64_t> ids;
  while (cam.grab(frame, meta, 1s) == GrabStatus::Frame) ids.push_back(meta.frameId);
  std::vector<int64_t> expected;
  for (const auto &rec : ref.frames()) expected.push_back(rec.index);
  EXPECT_EQ(ids, expected);
  EXPECT_EQ(cam.grab(frame, meta, 1s), GrabStatus::EndOfStream);
  bool gap = false;
  for (size_t i = 1; i < ids.size(); ++i) gap = gap || ids[i] - ids[i - 1] > 1;
  EXPECT_TRUE(gap);

  // The source description is what ici-recon would derive from the written scan.
  const auto source = cam.sourceScan();
  ASSERT_TRUE(source);
  EXPECT_EQ(source->frameCount, static_cast<int64_t>(ref.frames().size()));
  EXPECT_EQ(source->info.sensor.width, ref.info().sensor.width);
  ASSERT_EQ(source->info.lights.size(), ref.info().lights.size());
  EXPECT_NEAR(source->info.optics.pixelPitchMm, ref.info().optics.pixelPitchMm, 1e-12);
  ASSERT_TRUE(source->info.optics.projectionCenterMm && ref.info().optics.projectionCenterMm);
  EXPECT_NEAR(*source->info.optics.projectionCenterMm, *ref.info().optics.projectionCenterMm, 1e-9);
  const ici::ScanPlan plan = ici::planFromFrames(ref.info(), ref.frames());
  EXPECT_NEAR(source->plan.frameStepMm, plan.frameStepMm, 1e-12);
  EXPECT_NEAR(source->plan.transportStartMm, plan.transportStartMm, 1e-12);
  EXPECT_EQ(source->plan.sequence.pattern(), plan.sequence.pattern());
}

TEST(SimCamera, ReusesTheCallersBufferAndRewindsOnStart) {
  ici::SimCamera cam({"ei-pyramid", kTiny, 0.0, 2});
  cam.open();
  cam.start();
  cv::Mat frame(cam.sensor().height, cam.sensor().width, CV_8UC1);
  const uchar *data = frame.data;
  ici::FrameMeta meta;
  cv::Mat first;
  for (int i = 0; i < 5; ++i) {
    ASSERT_EQ(cam.grab(frame, meta, 1s), GrabStatus::Frame);
    if (i == 0) first = frame.clone();
    EXPECT_EQ(frame.data, data) << "grab() reallocated the caller's frame";
  }
  cam.stop();
  cam.start(); // a new scan plays the schedule from its first frame
  ASSERT_EQ(cam.grab(frame, meta, 1s), GrabStatus::Frame);
  EXPECT_EQ(meta.frameId, 0);
  EXPECT_TRUE(sameImage(frame, first));
}

TEST(SimCamera, PacedFramesTimeOutBeforeTheyAreDue) {
  ici::SimCamera cam({"ei-pyramid", kTiny, 0.5, 1}); // one frame every 2 s
  cam.open();
  cam.start();
  cv::Mat frame;
  ici::FrameMeta meta;
  EXPECT_EQ(cam.grab(frame, meta, 1s), GrabStatus::Frame); // the first is due at start()
  EXPECT_EQ(cam.grab(frame, meta, 10ms), GrabStatus::Timeout);
}

TEST(SimCamera, BadSceneKeysAreCameraErrors) {
  ici::SimCamera cam({"ei-pyramid", {"sensor.no_such_key=3"}, 0.0, 0});
  try {
    cam.open();
    FAIL() << "accepted an unknown scene key";
  } catch (const ici::CameraError &e) {
    EXPECT_NE(std::string(e.what()).find("no_such_key"), std::string::npos) << e.what();
    EXPECT_NE(std::string(e.what()).find("ei-pyramid"), std::string::npos) << e.what();
  }
  ici::SimCamera unknown({"no-such-preset", {}, 0.0, 0});
  EXPECT_THROW(unknown.open(), ici::CameraError);
}
