// The camera keys: declared with their types and ranges, loaded from YAML, checked across fields,
// documented in docs/cameras.md, and turned into the right backend by makeCamera().

#include <gtest/gtest.h>

#include <fstream>
#include <sstream>

#include "drivers/camera/camera_config.h"

namespace {

ici::CameraConfig load(const std::string &yaml) {
  ici::CameraConfig cfg;
  ici::config::Schema schema;
  ici::declareCameraConfig(schema, &cfg);
  schema.load(ici::config::parseYaml(yaml, "test.yaml"), "test.yaml");
  return cfg;
}

std::string loadError(const std::string &yaml) {
  try {
    load(yaml);
  } catch (const ici::config::ConfigError &e) {
    return e.what();
  }
  return "";
}

} // namespace

TEST(CameraConfig, DefaultsAreTheSimulatedCamera) {
  const ici::CameraConfig cfg = load("");
  EXPECT_EQ(cfg.driver, "sim");
  EXPECT_EQ(cfg.sim.scene, "ei-pyramid");
  EXPECT_EQ(cfg.aravis.bufferCount, 16);
  EXPECT_FALSE(cfg.aravis.packetSocket);
  EXPECT_NO_THROW(ici::validateCameraConfig(cfg));
  EXPECT_NE(dynamic_cast<ici::SimCamera *>(ici::makeCamera(cfg).get()), nullptr);
}

TEST(CameraConfig, LoadsEveryBackendsKeys) {
  const ici::CameraConfig cfg = load(R"(
camera:
  driver: aravis
  aravis:
    address: 192.168.10.2
    pixel_format: Mono16
    roi: {x: 8, y: 16, width: 640, height: 480}
    exposure_us: 250
    gain_db: 3.5
    frame_rate_hz: 400
    trigger: hardware
    trigger_source: Line1
    buffer_count: 32
    packet_resend: false
    socket_buffer_bytes: 33554432
    packet_socket: false
    packet_size: 8192
    packet_timeout_ms: 20
    frame_retention_ms: 200
    no_frame_timeout_ms: 0
  sim:
    scene: ei-flat
    overrides: [transport.frames=64, "sensor.bits=16"]
    frame_rate_hz: 200
    render_threads: 3
  replay:
    path: /data/scan
    realtime: true
)");
  EXPECT_EQ(cfg.driver, "aravis");
  EXPECT_EQ(cfg.aravis.address, "192.168.10.2");
  EXPECT_EQ(cfg.aravis.pixelFormat, "Mono16");
  EXPECT_EQ(cfg.aravis.roiX, 8);
  EXPECT_EQ(cfg.aravis.roiY, 16);
  EXPECT_EQ(cfg.aravis.roiWidth, 640);
  EXPECT_EQ(cfg.aravis.roiHeight, 480);
  ASSERT_TRUE(cfg.aravis.exposureUs && cfg.aravis.gainDb);
  EXPECT_EQ(*cfg.aravis.exposureUs, 250);
  EXPECT_EQ(*cfg.aravis.gainDb, 3.5);
  EXPECT_EQ(cfg.aravis.frameRateHz, 400);
  EXPECT_EQ(cfg.aravis.trigger, "hardware");
  EXPECT_EQ(cfg.aravis.triggerSource, "Line1");
  EXPECT_EQ(cfg.aravis.bufferCount, 32);
  EXPECT_FALSE(cfg.aravis.packetResend);
  EXPECT_EQ(cfg.aravis.socketBufferBytes, 32 << 20);
  EXPECT_EQ(cfg.aravis.packetSize, 8192);
  EXPECT_EQ(cfg.aravis.packetTimeoutMs, 20);
  EXPECT_EQ(cfg.aravis.frameRetentionMs, 200);
  EXPECT_EQ(cfg.aravis.noFrameTimeoutMs, 0);
  EXPECT_EQ(cfg.sim.scene, "ei-flat");
  EXPECT_EQ(cfg.sim.overrides, (std::vector<std::string>{"transport.frames=64", "sensor.bits=16"}));
  EXPECT_EQ(cfg.sim.frameRateHz, 200);
  EXPECT_EQ(cfg.sim.renderThreads, 3);
  EXPECT_EQ(cfg.replay.path, "/data/scan");
  EXPECT_TRUE(cfg.replay.realtime);
  EXPECT_NO_THROW(ici::validateCameraConfig(cfg));
  EXPECT_NE(dynamic_cast<ici::AravisCamera *>(ici::makeCamera(cfg).get()), nullptr);
}

TEST(CameraConfig, RejectsBadValuesWithTheKey) {
  EXPECT_NE(loadError("camera: {driver: gige}").find("camera.driver"), std::string::npos);
  EXPECT_NE(loadError("camera: {aravis: {pixel_format: Mono12}}").find("camera.aravis.pixel_format"),
            std::string::npos);
  EXPECT_NE(loadError("camera: {aravis: {buffer_count: 1}}").find("out of range"), std::string::npos);
  EXPECT_NE(loadError("camera: {aravis: {adress: 1.2.3.4}}").find("unknown key"), std::string::npos);
  EXPECT_NE(loadError("camera: {sim: {overrides: a=1}}").find("list of strings"), std::string::npos);
  EXPECT_NE(loadError("camera: {sim: {overrides: [[1]]}}").find("list of strings"), std::string::npos);
}

TEST(CameraConfig, CrossFieldChecksNameTheKey) {
  try {
    ici::validateCameraConfig(load("camera: {driver: aravis}"));
    FAIL() << "aravis without an address accepted";
  } catch (const ici::config::ConfigError &e) {
    EXPECT_NE(std::string(e.what()).find("camera.aravis.address"), std::string::npos) << e.what();
  }
  EXPECT_THROW(ici::validateCameraConfig(load("camera: {driver: replay}")), ici::config::ConfigError);
  const auto replay = load("camera: {driver: replay, replay: {path: /x}}");
  EXPECT_NE(dynamic_cast<ici::ReplayCamera *>(ici::makeCamera(replay).get()), nullptr);
}

TEST(CameraConfig, ReferenceDocumentMatchesSchema) {
  ici::CameraConfig cfg;
  ici::config::Schema s;
  ici::declareCameraConfig(s, &cfg);
  std::ifstream in(std::string(ICI_SOURCE_DIR) + "/docs/cameras.md");
  ASSERT_TRUE(in) << "docs/cameras.md missing";
  std::stringstream doc;
  doc << in.rdbuf();
  EXPECT_NE(doc.str().find(s.reference()), std::string::npos)
      << "docs/cameras.md is out of date; its key table must read:\n"
      << s.reference();
}
