// ici-optics: the Sensors 2022 numbers, the EI 2021 preset, the command line.

#include "tools/optics/optics_calc.h"

#include <gtest/gtest.h>

#include <array>
#include <cmath>
#include <cstdio>
#include <memory>
#include <stdexcept>
#include <string>

namespace ici {
namespace {

TEST(Optics, ReproducesSensors2022Numbers) {
  const OpticalPerformance p = computeOptics(sensors2022Setup());
  EXPECT_NEAR(p.naEff, 0.085, 0.001);
  EXPECT_NEAR(p.objectPixelUm, 0.70, 0.005);
  EXPECT_NEAR(p.resXyUm, 3.9, 0.1);
  EXPECT_NEAR(p.dofUm, 150.0, 10.0);
  EXPECT_NEAR(p.tanAlphaT, 0.125, 0.002);
  ASSERT_TRUE(p.resZUm.has_value());
  EXPECT_NEAR(*p.resZUm, 2.8, 0.05);
  ASSERT_TRUE(p.depthLevels.has_value());
  EXPECT_NEAR(*p.depthLevels, p.dofUm / *p.resZUm, 1e-9);
}

TEST(Optics, ObjectiveNaCapsTheAperture) {
  OpticalSetup s = sensors2022Setup();
  s.objectiveNa = 0.05; // a stop wider than the objective cannot raise the NA
  EXPECT_DOUBLE_EQ(computeOptics(s).naEff, 0.05);
  s.objectiveNa = 0.1;
  s.apertureMm *= 0.5; // halving the pupil about halves the (small) NA; DOF goes with 1/NA²
  const OpticalPerformance half = computeOptics(s);
  const OpticalPerformance full = computeOptics(sensors2022Setup());
  EXPECT_NEAR(half.naEff / full.naEff, 0.5, 2e-3);
  EXPECT_NEAR(half.dofUm / full.dofUm, std::pow(full.naEff / half.naEff, 2.0), 1e-9);
  EXPECT_NEAR(half.resXyUm / full.resXyUm, full.naEff / half.naEff, 1e-9);
}

TEST(Optics, Ei2021PresetIsConsistent) {
  const OpticalSetup s = ei2021Setup();
  const OpticalPerformance p = computeOptics(s);
  EXPECT_NEAR(p.objectPixelUm, 22.0, 1e-9);
  EXPECT_NEAR(p.tanAlphaT, 0.5 * 1728 * 0.022 / 300.0, 1e-12);
  ASSERT_TRUE(p.resZUm.has_value());
  EXPECT_NEAR(*p.resZUm, 22.0 / (2.0 * p.tanAlphaT), 1e-9);
  EXPECT_GT(p.dofUm, 1000.0); // an ordinary lens: millimetres of depth of field
}

TEST(Optics, TelecentricHasNoDepthResolution) {
  OpticalSetup s = sensors2022Setup();
  s.zcMm.reset();
  const OpticalPerformance p = computeOptics(s);
  EXPECT_DOUBLE_EQ(p.naEff, s.objectiveNa);
  EXPECT_FALSE(p.resZUm.has_value());
  EXPECT_EQ(p.tanAlphaT, 0.0);
}

TEST(Optics, RejectsUnphysicalSetups) {
  OpticalSetup s = sensors2022Setup();
  s.magnification = 0.0;
  EXPECT_THROW(computeOptics(s), std::invalid_argument);
  s = sensors2022Setup();
  s.objectiveNa = 1.5;
  EXPECT_THROW(computeOptics(s), std::invalid_argument);
  s = sensors2022Setup();
  s.zcMm = 0.0;
  EXPECT_THROW(computeOptics(s), std::invalid_argument);
}

TEST(Optics, ParsesTheCommandLine) {
  EXPECT_DOUBLE_EQ(parseOpticsArgs({}).setup.apertureMm, sensors2022Setup().apertureMm);
  // The preset applies first, wherever it is written; the other options override it.
  const OpticsCommand c = parseOpticsArgs({"--zc-mm", "250", "--preset", "ei2021", "--json"});
  EXPECT_DOUBLE_EQ(*c.setup.zcMm, 250.0);
  EXPECT_DOUBLE_EQ(c.setup.pixelUm, ei2021Setup().pixelUm);
  EXPECT_TRUE(c.json);
  EXPECT_FALSE(parseOpticsArgs({"--telecentric"}).setup.zcMm.has_value());
  EXPECT_TRUE(parseOpticsArgs({"--help"}).help);
  EXPECT_THROW(parseOpticsArgs({"--na"}), std::invalid_argument);
  EXPECT_THROW(parseOpticsArgs({"--na", "0.1x"}), std::invalid_argument);
  EXPECT_THROW(parseOpticsArgs({"--preset", "nope"}), std::invalid_argument);
  EXPECT_THROW(parseOpticsArgs({"--frobnicate"}), std::invalid_argument);
}

std::string run(const std::string &args, int &status) {
  const std::string cmd = std::string(ICI_BIN_DIR) + "/ici-optics " + args + " 2>&1";
  std::unique_ptr<FILE, int (*)(FILE *)> pipe(popen(cmd.c_str(), "r"), pclose);
  std::string out;
  std::array<char, 256> buf{};
  while (pipe && fgets(buf.data(), buf.size(), pipe.get()))
    out += buf.data();
  status = pclose(pipe.release());
  return out;
}

TEST(Optics, ExecutablePrintsThePaperNumbers) {
  int status = -1;
  const std::string out = run("", status);
  EXPECT_EQ(status, 0) << out;
  EXPECT_NE(out.find("NA_eff         0.0851"), std::string::npos) << out;
  EXPECT_NE(out.find("res_z          2.80 um"), std::string::npos) << out;
  const std::string json = run("--preset ei2021 --json", status);
  EXPECT_EQ(status, 0);
  EXPECT_NE(json.find("\"setup\": \"ei2021\""), std::string::npos) << json;
  run("--bogus", status);
  EXPECT_NE(status, 0);
}

} // namespace
} // namespace ici
