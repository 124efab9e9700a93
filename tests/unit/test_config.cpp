#include <gtest/gtest.h>

#include <filesystem>
#include <fstream>

#include <unistd.h>

#include "config/recon_config.h"

using ici::config::ConfigError;

namespace {

// Per process: ctest runs the cases of this binary as parallel processes.
std::string writeTemp(const std::string &name, const std::string &text) {
  const auto dir = std::filesystem::temp_directory_path() / ("ici_config_" + std::to_string(::getpid()));
  std::filesystem::create_directories(dir);
  const auto p = dir / name;
  std::ofstream(p) << text;
  return p.string();
}

std::string errorOf(const std::string &text, const std::vector<std::string> &sets = {}) {
  try {
    ici::config::loadReconConfig(writeTemp("recon_test.yaml", text), sets);
  } catch (const ConfigError &e) {
    return e.what();
  }
  return "";
}

} // namespace

TEST(ReconConfig, DefaultsLoad) {
  const ici::ReconParams p = ici::config::loadReconConfig(std::nullopt, {});
  EXPECT_EQ(p.match.windows, ici::ReconParams{}.match.windows);
  EXPECT_EQ(p.tgv.lambda, ici::ReconParams{}.tgv.lambda);
  EXPECT_TRUE(p.tgvEnabled);
}

TEST(ReconConfig, UnknownKeyNamesFileLineAndKey) {
  const std::string e = errorOf("match:\n  windows: [5, 9]\n  widnows: 3\n");
  EXPECT_NE(e.find("recon_test.yaml:3: match.widnows: unknown key"), std::string::npos) << e;
}

TEST(ReconConfig, WrongTypeAndRange) {
  EXPECT_NE(errorOf("tgv:\n  iterations: many\n").find(":2: tgv.iterations: expected an integer"), std::string::npos);
  EXPECT_NE(errorOf("match:\n  search_px: 100\n").find("out of range"), std::string::npos);
  EXPECT_NE(errorOf("match:\n  windows: [4]\n").find("must be odd"), std::string::npos);
  EXPECT_NE(errorOf("match:\n  height_range_mm: [1, 0]\n").find("min < max"), std::string::npos);
}

TEST(ReconConfig, SetOverridesFileValues) {
  const auto path = writeTemp("recon_set.yaml", "tgv:\n  iterations: 50\n");
  const ici::ReconParams p = ici::config::loadReconConfig(path, {"tgv.iterations=7", "match.windows=[3, 7]"});
  EXPECT_EQ(p.tgv.iterations, 7);
  EXPECT_EQ(p.match.windows, (std::vector<int>{3, 7}));
  EXPECT_NE(errorOf("", {"tgv.nope=1"}).find("tgv.nope: unknown key"), std::string::npos);
  EXPECT_NE(errorOf("", {"garbage"}).find("expected key=value"), std::string::npos);
}

TEST(ReconConfig, ReferenceDocumentMatchesSchema) {
  // docs/recon-config.md embeds the generated reference; regenerate with
  // `build/bin/ici-recon --print-config-reference`.
  ici::ReconParams p;
  ici::config::Schema s;
  ici::config::declareRecon(s, &p);
  std::ifstream in(std::string(ICI_SOURCE_DIR) + "/docs/recon-config.md");
  ASSERT_TRUE(in) << "docs/recon-config.md missing";
  std::stringstream doc;
  doc << in.rdbuf();
  EXPECT_NE(doc.str().find(s.reference()), std::string::npos)
      << "docs/recon-config.md is out of date; paste the output of ici-recon --print-config-reference";
}

TEST(ReconConfig, OversamplingIsACountOrFull) {
  EXPECT_EQ(ici::config::loadReconConfig(std::nullopt, {"match.oversampling=full"}).match.oversampling, 0);
  EXPECT_EQ(ici::config::loadReconConfig(std::nullopt, {"match.oversampling=2"}).match.oversampling, 2);
  EXPECT_NE(errorOf("match:\n  oversampling: 0\n").find(":2: match.oversampling: value 0 out of range"),
            std::string::npos)
      << errorOf("match:\n  oversampling: 0\n");
  EXPECT_NE(errorOf("match:\n  oversampling: most\n").find("expected an integer or 'full'"), std::string::npos);
  // A pair matched once: with the band (the newer frame's band) and with full frames (mirrored).
  EXPECT_EQ(errorOf("match:\n  match_both_directions: false\n"), "");
  EXPECT_EQ(errorOf("match:\n  match_both_directions: false\n  oversampling: full\n"), "");
}

TEST(ReconConfig, CalibrationKnotsAreChecked) {
  EXPECT_NE(errorOf("fusion:\n  calibration_raw: [0.1, 0.2]\n  calibration_probability: [0.5]\n").find("as many"),
            std::string::npos);
  EXPECT_NE(errorOf("fusion:\n  calibration_raw: [0.2, 0.1]\n  calibration_probability: [0.5, 0.6]\n")
                .find("strictly ascending"),
            std::string::npos);
  EXPECT_NE(errorOf("fusion:\n  calibration_raw: [0.1, 0.2]\n  calibration_probability: [0.6, 0.5]\n")
                .find("must not decrease"),
            std::string::npos);
  EXPECT_NE(errorOf("fusion:\n  calibration_raw: [0, 0.2]\n  calibration_probability: [0.5, 0.6]\n").find("> 0"),
            std::string::npos);
  EXPECT_EQ(errorOf("fusion:\n  calibration_raw: []\n  calibration_probability: []\n"), "");
}
