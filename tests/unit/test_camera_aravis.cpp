// AravisCamera against an in-process GigE Vision camera (tests/support/gv_fake_camera.h) on 127.0.0.1:
// the frames served are the frames grabbed, bit for bit, in Mono8 and Mono16, with increasing ids.
// The fake's GVCP port is fixed: these tests hold the ctest RESOURCE_LOCK gvcamera.

#include <gtest/gtest.h>

#include <arv.h>

#include <thread>

#include "drivers/camera/aravis_camera.h"
#include "tests/support/gv_fake_camera.h"

namespace {

using namespace std::chrono_literals;
using ici::GrabStatus;

std::vector<cv::Mat> randomFrames(int count, int width, int height, int type) {
  cv::RNG rng(12345);
  std::vector<cv::Mat> frames;
  for (int i = 0; i < count; ++i) {
    cv::Mat f(height, width, type);
    rng.fill(f, cv::RNG::UNIFORM, 0, type == CV_16UC1 ? 65536 : 256);
    frames.push_back(f);
  }
  return frames;
}

ici::AravisConfig localConfig(const std::string &format) {
  ici::AravisConfig c;
  c.address = "127.0.0.1";
  c.pixelFormat = format;
  c.frameRateHz = 200;
  c.bufferCount = 8;
  c.noFrameTimeoutMs = 1000;
  return c;
}

bool sameImage(const cv::Mat &a, const cv::Mat &b) {
  return a.size() == b.size() && a.type() == b.type() && cv::countNonZero(a != b) == 0;
}

// Grabs n frames and checks each against the one the fake served under that id.
void expectServedFrames(ici::AravisCamera &cam, const ici::test::GvFakeCamera &fake, int n, const cv::Rect &roi) {
  cv::Mat frame;
  ici::FrameMeta meta;
  int64_t lastId = -1;
  for (int i = 0; i < n; ++i) {
    ASSERT_EQ(cam.grab(frame, meta, 2s), GrabStatus::Frame) << cam.lastError();
    EXPECT_GT(meta.frameId, lastId);
    lastId = meta.frameId;
    EXPECT_GT(meta.hostTimestampNs, 0);
    EXPECT_FALSE(meta.transportMm.has_value()); // a live camera does not know the stage
    const int64_t k = fake.servedIndexOf(meta.frameId);
    ASSERT_GE(k, 0);
    EXPECT_TRUE(sameImage(frame, fake.frame(k)(roi))) << "frame " << meta.frameId << " (served #" << k << ")";
  }
}

void expectStreams(int type, const std::string &format) {
  const auto frames = randomFrames(5, 96, 64, type);
  ici::test::GvFakeCamera fake(frames, {.frameRateHz = 200.0});
  ici::AravisCamera cam(localConfig(format));
  cam.open();
  EXPECT_EQ(cam.model(), "Aravis Fake");
  const ici::Sensor s = cam.sensor();
  EXPECT_EQ(s.width, 96);
  EXPECT_EQ(s.height, 64);
  EXPECT_EQ(s.bitDepth, type == CV_16UC1 ? 16 : 8);
  cam.start();
  expectServedFrames(cam, fake, 24, cv::Rect(0, 0, 96, 64));
  cam.stop();
  const ici::CameraHealth h = cam.health();
  EXPECT_TRUE(h.connected);
  EXPECT_EQ(h.framesCompleted, 24u);
  EXPECT_EQ(h.reconnects, 0u);
  EXPECT_TRUE(h.lastError.empty()) << h.lastError;
  EXPECT_EQ(fake.mismatches(), 0);
  cam.close();
  EXPECT_FALSE(cam.health().connected);
}

} // namespace

TEST(AravisCamera, StreamsMono8FramesAsServed) { expectStreams(CV_8UC1, "Mono8"); }

TEST(AravisCamera, StreamsMono16FramesAsServed) { expectStreams(CV_16UC1, "Mono16"); }

TEST(AravisCamera, RegionOfInterestAndRestart) {
  const auto frames = randomFrames(4, 128, 96, CV_8UC1);
  ici::test::GvFakeCamera fake(frames, {.frameRateHz = 200.0});
  ici::AravisConfig c = localConfig("Mono8");
  c.roiX = 16;
  c.roiY = 8;
  c.roiWidth = 64;
  c.roiHeight = 40;
  c.packetSize = 1400; // several packets per frame
  ici::AravisCamera cam(c);
  cam.open();
  EXPECT_EQ(cam.sensor().width, 64);
  EXPECT_EQ(cam.sensor().height, 40);
  cam.start();
  expectServedFrames(cam, fake, 8, cv::Rect(16, 8, 64, 40));
  cam.stop();
  cam.start(); // a second scan on the same connection
  expectServedFrames(cam, fake, 8, cv::Rect(16, 8, 64, 40));
  EXPECT_EQ(cam.health().framesCompleted, 16u);
}

TEST(AravisCamera, VanishedCameraIsAnErrorAndReopenReconnects) {
  const auto frames = randomFrames(3, 64, 48, CV_8UC1);
  ici::AravisCamera cam(localConfig("Mono8"));
  {
    ici::test::GvFakeCamera fake(frames, {.frameRateHz = 200.0});
    cam.open();
    cam.start();
    expectServedFrames(cam, fake, 5, cv::Rect(0, 0, 64, 48));
  } // the camera disappears
  cv::Mat frame;
  ici::FrameMeta meta;
  GrabStatus st = GrabStatus::Timeout;
  for (int i = 0; i < 20 && st != GrabStatus::Error; ++i) st = cam.grab(frame, meta, 500ms);
  ASSERT_EQ(st, GrabStatus::Error);
  EXPECT_NE(cam.lastError().find("127.0.0.1"), std::string::npos) << cam.lastError();
  EXPECT_FALSE(cam.health().connected);
  EXPECT_EQ(cam.grab(frame, meta, 10ms), GrabStatus::Error) << "an error lasts until close()";

  ici::test::GvFakeCamera back(frames, {.frameRateHz = 200.0});
  cam.close();
  cam.open();
  cam.start();
  expectServedFrames(cam, back, 5, cv::Rect(0, 0, 64, 48));
  EXPECT_EQ(cam.health().reconnects, 1u);
  EXPECT_TRUE(cam.health().connected);
  cam.close(); // while the camera is there: closing a vanished one waits out Aravis' GVCP retries
}

TEST(AravisCamera, OpensACameraThatAControllerWhichWentAwayLeftStreaming) {
  // Another controller (a daemon that crashed, or this one before a reconnect) started the acquisition
  // and went without stopping it. Aravis' fake then keeps sending to that controller's stream port, the
  // one it latched, until it sees the acquisition stopped: open() stops it first, so the frames come here.
  const auto frames = randomFrames(3, 64, 48, CV_8UC1);
  ici::test::GvFakeCamera fake(frames, {.frameRateHz = 200.0});
  {
    GError *err = nullptr;
    ArvCamera *other = arv_camera_new("127.0.0.1", &err);
    ASSERT_NE(other, nullptr) << (err ? err->message : "");
    arv_camera_gv_set_stream_options(other, ARV_GV_STREAM_OPTION_PACKET_SOCKET_DISABLED);
    ArvStream *stream = arv_camera_create_stream(other, nullptr, nullptr, &err);
    ASSERT_NE(stream, nullptr) << (err ? err->message : "");
    arv_camera_start_acquisition(other, &err);
    ASSERT_EQ(err, nullptr) << err->message;
    std::this_thread::sleep_for(100ms); // it streams
    g_object_unref(stream);
    g_object_unref(other); // gives up control; the acquisition runs on
  }
  ici::AravisCamera cam(localConfig("Mono8"));
  cam.open();
  cam.start();
  expectServedFrames(cam, fake, 5, cv::Rect(0, 0, 64, 48));
  cam.close();
}

TEST(AravisCamera, ConfigurationErrorsNameTheCameraAndTheCause) {
  const auto frames = randomFrames(1, 64, 48, CV_8UC1);
  ici::test::GvFakeCamera fake(frames);
  auto openError = [](const ici::AravisConfig &c) -> std::string {
    ici::AravisCamera cam(c);
    try {
      cam.open();
    } catch (const ici::CameraError &e) {
      EXPECT_FALSE(cam.health().connected);
      return e.what();
    }
    return "";
  };
  ici::AravisConfig c = localConfig("Mono8");
  c.roiWidth = 65;
  EXPECT_NE(openError(c).find("127.0.0.1: ROI 0,0 65x48 does not fit the 64x48 sensor of Aravis Fake"),
            std::string::npos)
      << openError(c);
  c = localConfig("Mono8");
  c.trigger = "hardware";
  c.triggerSource = "Line7";
  EXPECT_NE(openError(c).find("trigger source Line7 not offered by Aravis Fake; it offers:"), std::string::npos)
      << openError(c);
  c = localConfig("Mono8");
  c.address = "camera-1";
  EXPECT_NE(openError(c).find("camera-1: camera.aravis.address is not an IPv4 address"), std::string::npos)
      << openError(c);
}

TEST(AravisCamera, NoCameraAnswers) {
  ici::AravisCamera cam(localConfig("Mono8"));
  try {
    cam.open();
    FAIL() << "opened a camera that is not there";
  } catch (const ici::CameraError &e) {
    EXPECT_NE(std::string(e.what()).find("127.0.0.1: no GigE Vision camera answers"), std::string::npos) << e.what();
  }
  cv::Mat frame;
  ici::FrameMeta meta;
  EXPECT_EQ(cam.grab(frame, meta, 10ms), GrabStatus::Error);
}

TEST(AravisCamera, UnofferedPixelFormatListsWhatTheCameraOffers) {
  ici::test::GvFakeCamera fake(randomFrames(1, 64, 48, CV_8UC1), {.hiddenPixelFormats = {"Mono16"}});
  ici::AravisCamera cam(localConfig("Mono16"));
  try {
    cam.open();
    FAIL() << "Mono16 accepted by a camera that does not offer it";
  } catch (const ici::CameraError &e) {
    const std::string what = e.what();
    EXPECT_NE(what.find("127.0.0.1: pixel format Mono16 not supported by Aravis Fake; it offers: "), std::string::npos)
        << what;
    EXPECT_NE(what.find("Mono8"), std::string::npos) << what;
    EXPECT_EQ(what.find("Mono16,"), std::string::npos) << what;
  }
  ici::AravisCamera mono8(localConfig("Mono8"));
  EXPECT_NO_THROW(mono8.open());
}

// camera.aravis.features (and strobe.mode camera's line settings) are applied in order at open; one the
// camera does not have fails the open, naming it.
TEST(AravisCamera, GenicamFeaturesAreAppliedInOrderAndAnUnknownOneIsNamed) {
  const auto frames = randomFrames(1, 64, 48, CV_8UC1);
  ici::test::GvFakeCamera fake(frames);
  ici::AravisConfig c = localConfig("Mono8");
  c.features = {"TriggerSelector=FrameStart", "TriggerActivation=RisingEdge"};
  {
    ici::AravisCamera cam(c);
    ASSERT_NO_THROW(cam.open());
    cam.close();
  }
  c.features = {"LineSelector=Line1", "LineMode=Output"}; // the fake camera has no output lines
  ici::AravisCamera cam(c);
  try {
    cam.open();
    FAIL() << "an unknown feature was accepted";
  } catch (const ici::CameraError &e) {
    EXPECT_NE(std::string(e.what()).find("feature LineSelector=Line1 rejected by Aravis Fake"), std::string::npos)
        << e.what();
  }
}
