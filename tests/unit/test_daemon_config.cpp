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

TEST(DaemonConfig, RecipesLoadInOrderWithTheirTolerances) {
  EXPECT_EQ(ici::recipeCount(ici::loadDaemonConfig(std::nullopt, {})), 1u); // the implicit recipe 0
  EXPECT_FALSE(ici::recipeAt(ici::loadDaemonConfig(std::nullopt, {}), 0).tolerances().any());
  ici::test::TempDir tmp("icid_recipes");
  const std::string path = (tmp.path() / "recipes.yaml").string();
  std::ofstream(path) << "recipes:\n"
                         "  - name: coarse\n"
                         "    height_range_mm: [-0.5, 1.0]\n"
                         "    region_mm: [-2, -1, 2, 1]\n"
                         "    height_min_mm: -0.1\n"
                         "    height_max_mm: 0.5\n"
                         "    coverage_min: 0.6\n"
                         "  - name: fine\n"
                         "    robust_fraction: 0.01\n"
                         "    mean_confidence_min: 0.3\n";
  const ici::DaemonConfig c = ici::loadDaemonConfig(path, {});
  ASSERT_EQ(ici::recipeCount(c), 2u);
  EXPECT_EQ(c.recipes[0].name, "coarse");
  ASSERT_TRUE(c.recipes[0].heightRangeMm);
  EXPECT_EQ(c.recipes[0].heightRangeMm->second, 1.0);
  const ici::Tolerances t = c.recipes[0].tolerances();
  ASSERT_TRUE(t.regionMm);
  EXPECT_EQ((*t.regionMm)[2], 2.0);
  EXPECT_EQ(t.heightMaxMm, 0.5);
  EXPECT_EQ(t.coverageMin, 0.6);
  EXPECT_FALSE(t.meanConfidenceMin);
  EXPECT_EQ(t.robustFraction, 0.005); // the default
  EXPECT_EQ(c.recipes[1].tolerances().robustFraction, 0.01);
  EXPECT_FALSE(c.recipes[1].tolerances().regionMm);
  EXPECT_FALSE(c.recipes[1].heightRangeMm);
  // --set replaces the whole list.
  const auto one = ici::loadDaemonConfig(path, {"recipes=[{name: only}]"});
  ASSERT_EQ(one.recipes.size(), 1u);
  EXPECT_FALSE(one.recipes[0].tolerances().any());
  EXPECT_NE(ici::daemonConfigReference().find("`recipes[].height_max_mm`"), std::string::npos);
}

TEST(DaemonConfig, BadRecipesAreRefusedNamingTheEntryAndKey) {
  ici::test::TempDir tmp("icid_recipes_bad");
  const std::string path = (tmp.path() / "bad.yaml").string();
  std::ofstream(path) << "recipes:\n  - name: a\n  - name: b\n    height_mx_mm: 0.4\n";
  const std::string e = refusal(path, {});
  EXPECT_NE(e.find("bad.yaml:4: recipes[1].height_mx_mm: unknown key"), std::string::npos) << e;
  auto refused = [](const std::string &recipes) { return refusal(std::nullopt, {"recipes=" + recipes}); };
  EXPECT_NE(refused("[{name: a}, {name: b}, {name: c, height_min_mm: 0.5, height_max_mm: 0.1}]")
                .find("recipes[2].height_min_mm: greater than height_max_mm"),
            std::string::npos);
  EXPECT_NE(refused("[{name: a, region_mm: [1, 0, 1, 2]}]").find("recipes[0].region_mm: x1 must be greater than x0"),
            std::string::npos);
  EXPECT_NE(refused("[{name: a, region_mm: [0, 2, 1, 2]}]").find("recipes[0].region_mm: y1"), std::string::npos);
  EXPECT_NE(refused("[{name: a, region_mm: [0, 1]}]").find("recipes[0].region_mm: expected [x0, y0, x1, y1]"),
            std::string::npos);
  EXPECT_NE(refused("[{name: a}, {name: a}]").find("recipes[1].name: 'a' is already the name of recipes[0]"),
            std::string::npos);
  EXPECT_NE(refused("[{height_max_mm: 1}]").find("recipes[0].name: must not be empty"), std::string::npos);
  EXPECT_NE(refused("[{name: a, coverage_min: 1.5}]").find("recipes[0].coverage_min"), std::string::npos);
  EXPECT_NE(refused("[{name: a, height_range_mm: [1, 0]}]").find("recipes[0].height_range_mm: expected min < max"),
            std::string::npos);
  EXPECT_NE(refused("{name: a}").find("recipes: expected a list of mappings"), std::string::npos);
  EXPECT_NE(refused("[a, b]").find("recipes[0]: expected a mapping of keys"), std::string::npos);
}
