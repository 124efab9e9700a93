// The daemon config: the embedded default is config/icid.yaml and loads; docs/config.md carries the
// schema's reference; bad input is refused naming file, line and key; --set overrides apply last.

#include <gtest/gtest.h>

#include <fstream>
#include <sstream>

#include "daemon/daemon_config.h"
#include "tests/unit/temp_dir.h"

namespace {

std::string slurp(const std::string &path) {
  std::ifstream in(path);
  std::stringstream s;
  s << in.rdbuf();
  return s.str();
}

std::string refusal(const std::optional<std::string> &path, const std::vector<std::string> &sets) {
  try {
    (void)ici::loadDaemonConfig(path, sets);
  } catch (const ici::config::ConfigError &e) {
    return e.what();
  }
  return "";
}

} // namespace

TEST(DaemonConfig, EmbeddedDefaultIsTheShippedFile) {
  EXPECT_EQ(ici::embeddedConfig(), slurp(std::string(ICI_SOURCE_DIR) + "/config/icid.yaml"));
  const ici::DaemonConfig c = ici::loadDaemonConfig(std::nullopt, {});
  EXPECT_EQ(c.camera.driver, "sim");
  EXPECT_EQ(c.output.dir, "results");
  EXPECT_EQ(c.control.socket, "icid.sock");
  EXPECT_TRUE(ici::cameraPacedByConsumer(c.camera)); // the demo drops nothing
}

TEST(DaemonConfig, ReferenceDocMatchesTheSchema) {
  const std::string doc = slurp(std::string(ICI_SOURCE_DIR) + "/docs/config.md");
  EXPECT_NE(doc.find(ici::daemonConfigReference()), std::string::npos)
      << "docs/config.md is out of date: regenerate the table with build/bin/icid --print-config-reference";
}

TEST(DaemonConfig, BadInputIsRefusedWithFileLineAndKey) {
  ici::test::TempDir tmp("icid_config");
  const std::string path = (tmp.path() / "bad.yaml").string();
  std::ofstream(path) << "output:\n  dir: out\npipeline:\n  matchers: 12\n";
  const std::string e = refusal(path, {});
  EXPECT_NE(e.find("bad.yaml:4: pipeline.matchers"), std::string::npos) << e;
  EXPECT_NE(refusal(std::nullopt, {"camera.driver=usb"}).find("camera.driver"), std::string::npos);
  EXPECT_NE(refusal(std::nullopt, {"geometry.light_names=\"A,B\""}).find("geometry.light_names"), std::string::npos);
  EXPECT_NE(refusal(std::nullopt, {"geometry.sequence=[0,5]"}).find("light 5 does not exist"), std::string::npos);
  EXPECT_NE(refusal(std::nullopt, {"pipeline.frames.policy=block"}).find("pipeline.frames.policy"), std::string::npos);
  EXPECT_NE(refusal(std::nullopt, {"transport.source=encoder", "transport.encoder.counts_per_mm=0"})
                .find("transport.encoder.counts_per_mm"),
            std::string::npos);
  EXPECT_NE(refusal(std::nullopt, {"strobe.mode=select", "strobe.lines=[0,1,2]"}).find("strobe.lines: 3 lines for 4"),
            std::string::npos);
  EXPECT_NE(refusal(std::nullopt, {"strobe.mode=camera", "strobe.lines=[1]"}).find("strobe.mode: camera"),
            std::string::npos);
  EXPECT_NE(refusal(std::nullopt, {"camera.sim.stage=encoder"}).find("camera.sim.frame_rate_hz"), std::string::npos);
}

TEST(DaemonConfig, OverridesApplyAfterTheFile) {
  const ici::DaemonConfig c =
      ici::loadDaemonConfig(std::nullopt, {"pipeline.matchers=1", "recon.tgv.iterations=40", "record.dir=rec"});
  EXPECT_EQ(c.pipeline.matchers, 1);
  EXPECT_EQ(c.recon.tgv.iterations, 40);
  EXPECT_EQ(c.record.dir, "rec");
  const ici::ScanInfo info = ici::liveScanInfo(c, ici::Sensor{640, 480, 8});
  EXPECT_EQ(info.lights.size(), 4u);
  EXPECT_DOUBLE_EQ(info.optics.u0, 319.5);
}
