// AravisCamera against Aravis' stand-alone GigE Vision simulator, arv-fake-gv-camera-0.8, on 127.0.0.1
// (a real process with its own sockets): streaming, the camera killed mid-stream (SIGKILL) and
// restarted, and a lossy stream. The simulator's test pattern is pixel (x, y) = (x + y + frame id) mod
// 255, which tells a complete frame from a patched one. Tests hold the ctest RESOURCE_LOCK gvcamera.

#include <gtest/gtest.h>

#include <signal.h>

#include "drivers/camera/aravis_camera.h"
#include "tests/support/child_process.h"

namespace {

using namespace std::chrono_literals;
using ici::GrabStatus;

constexpr int kGvcpPort = 3956;

class AravisCameraProcess : public ::testing::Test {
protected:
  void SetUp() override {
    exe_ = ici::test::findOnPath("arv-fake-gv-camera-0.8");
    if (exe_.empty()) GTEST_SKIP() << "arv-fake-gv-camera-0.8 not installed (package aravis-tools-cli)";
  }

  // Starts the simulator and waits until it listens. extra: e.g. {"-r", "5"}.
  std::unique_ptr<ici::test::ChildProcess> startFake(const std::vector<std::string> &extra = {}) {
    std::vector<std::string> argv = {exe_, "-i", "127.0.0.1"};
    argv.insert(argv.end(), extra.begin(), extra.end());
    auto p = std::make_unique<ici::test::ChildProcess>(argv);
    EXPECT_TRUE(ici::test::waitForUdpPort(kGvcpPort, 10s)) << "the simulator does not listen on " << kGvcpPort;
    return p;
  }

  static ici::AravisConfig config() {
    ici::AravisConfig c;
    c.address = "127.0.0.1";
    c.roiWidth = 320;
    c.roiHeight = 240;
    c.frameRateHz = 100;
    c.bufferCount = 8;
    c.noFrameTimeoutMs = 1000;
    return c;
  }

  // The simulator's diagonal ramp at the default exposure and gain.
  static int64_t wrongPixels(const cv::Mat &f, int64_t frameId) {
    int64_t wrong = 0;
    for (int y = 0; y < f.rows; ++y)
      for (int x = 0; x < f.cols; ++x) wrong += f.at<uint8_t>(y, x) != (x + y + frameId) % 255;
    return wrong;
  }

  std::string exe_;
};

} // namespace

TEST_F(AravisCameraProcess, StreamsThenReportsTheKilledCameraAndReconnects) {
  auto fake = startFake();
  ici::AravisCamera cam(config());
  cam.open();
  cam.start();
  cv::Mat frame;
  ici::FrameMeta meta;
  int64_t lastId = -1;
  for (int i = 0; i < 30; ++i) {
    ASSERT_EQ(cam.grab(frame, meta, 2s), GrabStatus::Frame) << cam.lastError();
    EXPECT_GT(meta.frameId, lastId);
    lastId = meta.frameId;
    EXPECT_EQ(wrongPixels(frame, meta.frameId), 0) << "frame " << meta.frameId;
  }
  EXPECT_EQ(cam.health().framesCompleted, 30u);

  fake->kill(SIGKILL);
  GrabStatus st = GrabStatus::Frame;
  int grabs = 0;
  uint64_t late = 0; // frames the fake sent before it died, still queued: delivered and counted
  // Frames already queued may still come; then the silence is noticed (no_frame_timeout_ms = 1 s).
  while (st != GrabStatus::Error && grabs++ < 40) {
    st = cam.grab(frame, meta, 250ms);
    late += st == GrabStatus::Frame ? 1 : 0;
  }
  ASSERT_EQ(st, GrabStatus::Error);
  EXPECT_NE(cam.lastError().find("127.0.0.1: "), std::string::npos) << cam.lastError();
  EXPECT_FALSE(cam.health().connected);

  fake = startFake();
  cam.close();
  cam.open();
  cam.start();
  for (int i = 0; i < 10; ++i) {
    ASSERT_EQ(cam.grab(frame, meta, 2s), GrabStatus::Frame) << cam.lastError();
    EXPECT_EQ(wrongPixels(frame, meta.frameId), 0);
  }
  const ici::CameraHealth h = cam.health();
  EXPECT_EQ(h.reconnects, 1u);
  EXPECT_TRUE(h.connected);
  EXPECT_EQ(h.framesCompleted, 30u + late + 10u); // every frame grab() delivered, no other
  EXPECT_TRUE(h.lastError.empty()) << h.lastError;
}

TEST_F(AravisCameraProcess, LossyStreamDeliversOnlyCompleteFramesAndCountsTheRest) {
  // -r is in packets per thousand: 5 = 0.5 % of the ~58 packets of a 320x240 frame at 1400 bytes, so
  // about a quarter of the frames lose a packet. This simulator ignores resend requests (Aravis 0.8),
  // so those frames are dropped and counted.
  auto fake = startFake({"-r", "5"});
  ici::AravisConfig c = config();
  c.packetSize = 1400;
  c.frameRetentionMs = 50;
  ici::AravisCamera cam(c);
  cam.open();
  cam.start();
  cv::Mat frame;
  ici::FrameMeta meta;
  int64_t firstId = -1, lastId = -1;
  constexpr int kFrames = 120;
  for (int i = 0; i < kFrames; ++i) {
    ASSERT_EQ(cam.grab(frame, meta, 2s), GrabStatus::Frame) << cam.lastError();
    if (firstId < 0) firstId = meta.frameId;
    EXPECT_GT(meta.frameId, lastId);
    lastId = meta.frameId;
    EXPECT_EQ(wrongPixels(frame, meta.frameId), 0) << "incomplete frame " << meta.frameId << " delivered";
  }
  cam.stop();
  const ici::CameraHealth h = cam.health();
  EXPECT_EQ(h.framesCompleted, static_cast<uint64_t>(kFrames));
  EXPECT_GT(h.missingPackets, 0u);
  EXPECT_GT(h.framesIncomplete, 0u);
  // Every id skipped between the first and the last delivered frame is an incomplete frame counted.
  const auto skipped = static_cast<uint64_t>(lastId - firstId + 1 - kFrames);
  EXPECT_GT(skipped, 0u);
  EXPECT_LE(skipped, h.framesIncomplete);
  std::printf("lossy stream: %llu complete, %llu incomplete, %llu missing packets, %llu resent\n",
              static_cast<unsigned long long>(h.framesCompleted), static_cast<unsigned long long>(h.framesIncomplete),
              static_cast<unsigned long long>(h.missingPackets), static_cast<unsigned long long>(h.resentPackets));
}
