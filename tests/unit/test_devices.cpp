// The composition root (daemon/devices.h) and the one device lifecycle (drivers/device.h): what the config
// asks for is what is built, each device goes open → start → stop → close with a health line, and the
// pipeline refuses a config that needs a device it was not given.

#include <gtest/gtest.h>

#include <optional>
#include <stdexcept>
#include <string>
#include <vector>

#include "daemon/daemon_config.h"
#include "daemon/devices.h"
#include "daemon/pipeline.h"
#include "drivers/camera/camera_config.h"
#include "drivers/camera/sim_camera.h"

namespace {

ici::DaemonConfig config(std::vector<std::string> sets) {
  sets.push_back("camera.sim.overrides=[\"transport.frames=8\"]");
  return ici::loadDaemonConfig(std::nullopt, sets);
}

TEST(Devices, TheEmbeddedDefaultBuildsTheSimCameraAndNothingElse) {
  ici::LineDevices d = ici::buildLineDevices(config({"dds.enabled=false"}));
  ASSERT_NE(d.camera, nullptr);
  EXPECT_NE(dynamic_cast<ici::SimCamera *>(d.camera.get()), nullptr);
  EXPECT_EQ(d.pipeline.encoder, nullptr);
  EXPECT_EQ(d.pipeline.strobe, nullptr);
  EXPECT_EQ(d.pipeline.publisher, nullptr);
}

TEST(Devices, EachDeviceTheConfigAsksForIsBuiltAndFollowsTheLifecycle) {
  const ici::DaemonConfig cfg = config({"dds.enabled=false", "transport.source=encoder", "strobe.mode=select",
                                        "strobe.backend=sim", "strobe.lines=[0, 1, 2, 3]"});
  ici::LineDevices d = ici::buildLineDevices(cfg);
  ASSERT_NE(d.pipeline.encoder, nullptr);
  ASSERT_NE(d.pipeline.strobe, nullptr);

  ici::Device &camera = *d.camera;
  EXPECT_FALSE(camera.deviceHealth().ok);
  camera.open();
  EXPECT_TRUE(camera.deviceHealth().ok) << camera.deviceHealth().summary;
  camera.start();
  camera.stop();
  camera.close();

  ici::Device &strobe = *d.pipeline.strobe;
  EXPECT_FALSE(strobe.deviceHealth().ok);
  strobe.open();
  EXPECT_TRUE(strobe.deviceHealth().ok) << strobe.deviceHealth().summary;
  EXPECT_NE(strobe.deviceHealth().summary.find("open"), std::string::npos) << strobe.deviceHealth().summary;
  strobe.close();
  EXPECT_FALSE(strobe.deviceHealth().ok);

  // The Modbus encoder with no stage controller listening: it starts (its thread connects on its own) and
  // says what is wrong.
  ici::Device &encoder = *d.pipeline.encoder;
  encoder.open();
  encoder.start();
  const ici::DeviceHealth h = encoder.deviceHealth();
  encoder.stop();
  encoder.close();
  EXPECT_FALSE(h.ok);
  EXPECT_NE(h.summary.find("encoder"), std::string::npos) << h.summary;
}

TEST(Devices, ThePlcServerIsBuiltOnlyWhenEnabled) {
  struct NoPlc final : ici::PlcHandler {
    ici::PlcCommandResult start(uint32_t, uint16_t) override { return {}; }
    ici::PlcCommandResult stop() override { return {}; }
    ici::PlcCommandResult abort() override { return {}; }
    ici::PlcCommandResult reset() override { return {}; }
    ici::PlcSnapshot snapshot() override { return {}; }
    bool recipeExists(uint16_t) override { return false; }
  } handler;
  EXPECT_EQ(ici::buildPlcServer(config({"modbus.enabled=false"}), handler), nullptr);
  auto server = ici::buildPlcServer(config({"modbus.enabled=true", "modbus.port=0"}), handler);
  ASSERT_NE(server, nullptr);
  EXPECT_FALSE(server->deviceHealth().ok);
}

TEST(Devices, ThePipelineRefusesAConfigThatNeedsADeviceItWasNotGiven) {
  const ici::DaemonConfig cfg = config({"dds.enabled=false", "transport.source=encoder"});
  try {
    ici::Pipeline p(cfg, ici::makeCamera(cfg.camera), {});
    FAIL() << "accepted";
  } catch (const std::invalid_argument &e) {
    EXPECT_NE(std::string(e.what()).find("transport.source is encoder but no encoder was built"), std::string::npos)
        << e.what();
  }
}

} // namespace
