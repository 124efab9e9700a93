// ReplayCamera: plays an ici-scan/1 directory written by the simulator, frame for frame, and turns a
// missing or corrupt frame file into an Error naming the file.

#include <gtest/gtest.h>

#include <fstream>

#include "core/io/scan_io.h"
#include "core/recon_setup.h"
#include "drivers/camera/replay_camera.h"
#include "sim/simulate.h"
#include "tests/unit/temp_dir.h"

namespace {

using namespace std::chrono_literals;
using ici::GrabStatus;

class ReplayCameraTest : public ::testing::Test {
protected:
  void SetUp() override {
    tmp_ = std::make_unique<ici::test::TempDir>("ici_camera_replay");
    scan_ = tmp_->path() / "scan";
    ici::sim::simulateScan(ici::sim::buildSpec("ei-pyramid", {},
                                               {"sensor.width=64", "sensor.height=48", "transport.frames=16",
                                                "transport.drop=0.2", "sensor.bits=16"}),
                           scan_);
  }

  std::unique_ptr<ici::test::TempDir> tmp_;
  std::filesystem::path scan_;
};

bool sameImage(const cv::Mat &a, const cv::Mat &b) {
  return a.size() == b.size() && a.type() == b.type() && cv::countNonZero(a != b) == 0;
}

} // namespace

TEST_F(ReplayCameraTest, DeliversEveryRecordedFrameWithItsMeta) {
  const ici::ScanReader ref(scan_);
  ici::ReplayCamera cam({scan_.string(), false});
  cam.open();
  EXPECT_EQ(cam.sensor().width, 64);
  EXPECT_EQ(cam.sensor().bitDepth, 16);
  const auto source = cam.sourceScan();
  ASSERT_TRUE(source);
  EXPECT_EQ(source->frameCount, static_cast<int64_t>(ref.frames().size()));
  EXPECT_EQ(source->info.lights.size(), ref.info().lights.size());
  const ici::ScanPlan plan = ici::planFromFrames(ref.info(), ref.frames());
  EXPECT_DOUBLE_EQ(source->plan.frameStepMm, plan.frameStepMm);
  EXPECT_EQ(source->plan.sequence.pattern(), plan.sequence.pattern());

  cam.start();
  cv::Mat frame;
  ici::FrameMeta meta;
  for (const ici::FrameRecord &rec : ref.frames()) {
    ASSERT_EQ(cam.grab(frame, meta, 1s), GrabStatus::Frame) << cam.lastError();
    EXPECT_EQ(meta.frameId, rec.index);
    EXPECT_EQ(meta.timestampNs, rec.timestampNs);
    ASSERT_TRUE(meta.transportMm && meta.light);
    EXPECT_EQ(*meta.transportMm, rec.transportMm);
    EXPECT_EQ(*meta.light, rec.light);
    EXPECT_TRUE(sameImage(frame, ref.readFrame(rec))) << "frame " << rec.index;
  }
  EXPECT_EQ(cam.grab(frame, meta, 1s), GrabStatus::EndOfStream);
  EXPECT_EQ(cam.health().framesCompleted, ref.frames().size());

  // start() rewinds: a second scan plays the recording again, into the same buffer.
  const uchar *data = frame.data;
  cam.start();
  ASSERT_EQ(cam.grab(frame, meta, 1s), GrabStatus::Frame);
  EXPECT_EQ(meta.frameId, ref.frames().front().index);
  EXPECT_EQ(frame.data, data);
}

TEST_F(ReplayCameraTest, MissingFrameFileIsAnErrorNamingIt) {
  const ici::ScanReader ref(scan_);
  const ici::FrameRecord victim = ref.frames()[3];
  const std::filesystem::path file = ref.framePath(victim.index);
  std::filesystem::remove(file);

  ici::ReplayCamera cam({scan_.string(), false});
  cam.open();
  cam.start();
  cv::Mat frame;
  ici::FrameMeta meta;
  for (int i = 0; i < 3; ++i) ASSERT_EQ(cam.grab(frame, meta, 1s), GrabStatus::Frame);
  EXPECT_EQ(cam.grab(frame, meta, 1s), GrabStatus::Error);
  EXPECT_NE(cam.lastError().find(file.string()), std::string::npos) << cam.lastError();
  EXPECT_EQ(cam.grab(frame, meta, 1s), GrabStatus::Error) << "an error lasts until close()";
  EXPECT_FALSE(cam.health().connected);
  EXPECT_EQ(cam.health().lastError, cam.lastError());

  cam.close();
  cam.open();
  EXPECT_EQ(cam.health().reconnects, 1u);
}

TEST_F(ReplayCameraTest, CorruptFrameFileIsAnErrorNamingIt) {
  const ici::ScanReader ref(scan_);
  const std::filesystem::path file = ref.framePath(ref.frames()[0].index);
  std::ofstream(file, std::ios::trunc) << "not a png";
  ici::ReplayCamera cam({scan_.string(), false});
  cam.open();
  cam.start();
  cv::Mat frame;
  ici::FrameMeta meta;
  EXPECT_EQ(cam.grab(frame, meta, 1s), GrabStatus::Error);
  EXPECT_NE(cam.lastError().find(file.string()), std::string::npos) << cam.lastError();
}

TEST_F(ReplayCameraTest, FrameOfTheWrongDepthIsAnError) {
  const ici::ScanReader ref(scan_);
  const ici::FrameRecord rec = ref.frames()[1];
  ici::writeImageAtomic(ref.framePath(rec.index), cv::Mat(48, 64, CV_8UC1, cv::Scalar(7)));
  ici::ReplayCamera cam({scan_.string(), false});
  cam.open();
  cam.start();
  cv::Mat frame;
  ici::FrameMeta meta;
  EXPECT_EQ(cam.grab(frame, meta, 1s), GrabStatus::Frame);
  EXPECT_EQ(cam.grab(frame, meta, 1s), GrabStatus::Error);
  EXPECT_NE(cam.lastError().find("16-bit"), std::string::npos) << cam.lastError();
}

TEST_F(ReplayCameraTest, MissingScanIsACameraError) {
  ici::ReplayCamera cam({(tmp_->path() / "nothing").string(), false});
  try {
    cam.open();
    FAIL() << "opened a missing scan";
  } catch (const ici::CameraError &e) {
    EXPECT_NE(std::string(e.what()).find("nothing"), std::string::npos) << e.what();
  }
}

TEST(ReplayCamera, RealtimeWaitsForTheRecordedTimeStamp) {
  // Frames recorded 10 s apart: the second is not due within a short timeout.
  ici::test::TempDir tmp("ici_camera_replay");
  const auto spec = ici::sim::buildSpec("ei-flat", {}, {"sensor.width=32", "sensor.height=24"});
  {
    ici::ScanWriter writer(tmp.path(), spec.scanInfo());
    for (int i = 0; i < 8; ++i)
      writer.writeFrame({i, i * 10'000'000'000LL, i % static_cast<int>(spec.lights.size()), 0.05 * i},
                        cv::Mat(24, 32, CV_8UC1, cv::Scalar(i)));
  }
  ici::ReplayCamera cam({tmp.path().string(), true});
  cam.open();
  cam.start();
  cv::Mat frame;
  ici::FrameMeta meta;
  EXPECT_EQ(cam.grab(frame, meta, 1s), GrabStatus::Frame);
  EXPECT_EQ(cam.grab(frame, meta, 10ms), GrabStatus::Timeout);
}
