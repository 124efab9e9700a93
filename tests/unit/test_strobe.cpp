// drivers/strobe: the sim strobe's pulses over a scan with dropped and late frames, the gpiod backend
// on a machine without GPIO, config validation and the camera-line settings.

#include <algorithm>
#include <random>
#include <set>

#include <gtest/gtest.h>

#include "drivers/strobe/gpiod_strobe.h"
#include "drivers/strobe/sim_strobe.h"
#include "drivers/strobe/strobe_config.h"
#include "drivers/strobe/strobe_sequence.h"

namespace ici {
namespace {

TEST(StrobeSequence, FollowsTheCounterFromItsOrigin) {
  const StrobeSequence s({0, 1, 2, 1}, 10);
  EXPECT_EQ(s.lightFor(10), 0);
  EXPECT_EQ(s.lightFor(11), 1);
  EXPECT_EQ(s.lightFor(13), 1);
  EXPECT_EQ(s.lightFor(14), 0);
  EXPECT_EQ(s.lightFor(9), 1); // before the origin: the pattern continues backwards
  EXPECT_EQ(s.ordinalFor(10), 0);
  EXPECT_EQ(s.ordinalFor(13), 1); // light 1's second frame of the period
}

// 1000 delivered frames out of 1250 counters, some late (out of order): one pulse per delivered
// counter, on the light the counter names, nothing for the missing ones.
TEST(SimStrobe, OnePulsePerFrameInSequenceWithDroppedFrames) {
  const StrobeSequence seq({0, 1, 2, 3}, 2);
  SimStrobe strobe(4);
  strobe.open();
  strobe.arm(seq);
  std::mt19937 rng(7);
  std::vector<int64_t> counters;
  for (int64_t n = 0; counters.size() < 1000; ++n)
    if (rng() % 5 != 0) counters.push_back(n); // ~20 % dropped
  for (size_t i = 10; i + 1 < counters.size(); i += 37) std::swap(counters[i], counters[i + 1]); // late frames
  for (int64_t n : counters) ASSERT_TRUE(strobe.select(n));
  strobe.disarm();

  const auto pulses = strobe.pulses();
  ASSERT_EQ(pulses.size(), counters.size());
  std::set<int64_t> seen;
  for (size_t i = 0; i < pulses.size(); ++i) {
    const StrobePulse &p = pulses[i];
    EXPECT_EQ(p.frameCounter, counters[i]);
    EXPECT_EQ(p.light, seq.lightFor(p.frameCounter)) << "counter " << p.frameCounter;
    EXPECT_LE(p.riseNs, p.fallNs);
    if (i > 0) {
      EXPECT_GE(p.riseNs, pulses[i - 1].fallNs); // one line at a time
    }
    EXPECT_TRUE(seen.insert(p.frameCounter).second);
  }
  EXPECT_EQ(strobe.levels(), 0u); // disarm leaves every line off
  const StrobeHealth h = strobe.health();
  EXPECT_EQ(h.pulses, 1000u);
  EXPECT_EQ(h.errors, 0u);
  EXPECT_FALSE(h.armed);
}

TEST(SimStrobe, FirePulsesAndRefusesWhenNotArmed) {
  SimStrobe strobe(2);
  strobe.open();
  EXPECT_FALSE(strobe.select(0)); // not armed: counted, no pulse
  EXPECT_EQ(strobe.health().errors, 1u);
  EXPECT_THROW(strobe.arm(StrobeSequence({0, 2})), StrobeError); // light 2 has no line
  strobe.arm(StrobeSequence({1, 0}));
  ASSERT_TRUE(strobe.fire(5, 50));
  ASSERT_EQ(strobe.pulses().size(), 1u);
  EXPECT_EQ(strobe.pulses()[0].light, 0);
  EXPECT_GE(strobe.pulses()[0].fallNs - strobe.pulses()[0].riseNs, 50'000);
  strobe.failNextWrites(1);
  EXPECT_FALSE(strobe.select(6));
  EXPECT_EQ(strobe.health().lastError, "sim strobe: simulated line write failure");
}

TEST(GpiodStrobe, RefusesCleanlyWithoutAChip) {
  GpiodStrobe strobe("gpiochip0", {4, 5, 6, 7}, false, 0);
  try {
    strobe.open();
    GTEST_SKIP() << "this machine has /dev/gpiochip0";
  } catch (const StrobeError &e) {
    EXPECT_STREQ(e.what(), "/dev/gpiochip0: no such GPIO chip");
  }
  EXPECT_FALSE(strobe.health().configured);
  EXPECT_EQ(strobe.health().lastError, "/dev/gpiochip0: no such GPIO chip");
  EXPECT_THROW(strobe.arm(StrobeSequence({0, 1, 2, 3})), StrobeError);
  EXPECT_FALSE(strobe.select(0));
  GpiodStrobe byPath("/dev/gpiochip9", {1}, true, 0);
  EXPECT_THROW(byPath.open(), StrobeError);
}

StrobeConfig load(const std::string &yaml) {
  StrobeConfig c;
  config::Schema s;
  declareStrobeConfig(s, &c);
  s.load(config::parseYaml(yaml, "s.yaml"), "s.yaml");
  return c;
}

TEST(StrobeConfig, KeysAndValidation) {
  const StrobeConfig c =
      load("strobe: {mode: select, backend: gpiod, chip: gpiochip1, lines: [3, 4, 5, 6], active_low: true, "
           "settle_us: 20}");
  EXPECT_EQ(c.mode, "select");
  EXPECT_EQ(c.backend, "gpiod");
  EXPECT_EQ(c.chip, "gpiochip1");
  EXPECT_EQ(c.lines, (std::vector<int>{3, 4, 5, 6}));
  EXPECT_TRUE(c.activeLow);
  EXPECT_EQ(c.settleUs, 20);
  EXPECT_NO_THROW(validateStrobeConfig(c, 4));
  try {
    validateStrobeConfig(c, 3);
    ADD_FAILURE() << "4 lines for 3 lights accepted";
  } catch (const config::ConfigError &e) {
    EXPECT_STREQ(e.what(), "strobe.lines: 4 lines for 3 lights (one line per light)");
  }
  EXPECT_THROW(validateStrobeConfig(load("strobe: {mode: select, lines: [1, 1]}"), 2), config::ConfigError);
  EXPECT_THROW(validateStrobeConfig(load("strobe: {mode: select}"), 2), config::ConfigError);
  EXPECT_THROW(load("strobe: {mode: flash}"), config::ConfigError);
  EXPECT_THROW(load("strobe: {backend: spi}"), config::ConfigError);
  EXPECT_THROW(load("strobe: {settle_us: -1}"), config::ConfigError);
  EXPECT_THROW(load("strobe: {lines: [-1]}"), config::ConfigError);
  EXPECT_NO_THROW(validateStrobeConfig(load("strobe: {mode: none}"), 4));

  EXPECT_EQ(makeStrobe(load("strobe: {mode: none}"), 4), nullptr);
  EXPECT_EQ(makeStrobe(load("strobe: {mode: camera, lines: [1]}"), 4), nullptr);
  const auto sim = makeStrobe(load("strobe: {mode: select, lines: [0, 1]}"), 2);
  ASSERT_NE(sim, nullptr);
  EXPECT_EQ(sim->name(), "sim strobe");
  const auto gpio = makeStrobe(c, 4);
  ASSERT_NE(gpio, nullptr);
  EXPECT_THROW(gpio->open(), StrobeError);
}

TEST(StrobeConfig, CameraModeSettings) {
  const StrobeConfig c = load("strobe: {mode: camera, lines: [1, 2], active_low: true}");
  EXPECT_NO_THROW(validateStrobeConfig(c, 4));
  const std::vector<std::pair<std::string, std::string>> expected = {
      {"LineSelector", "Line1"}, {"LineMode", "Output"}, {"LineInverter", "true"}, {"LineSource", "ExposureActive"},
      {"LineSelector", "Line2"}, {"LineMode", "Output"}, {"LineInverter", "true"}, {"LineSource", "ExposureActive"}};
  EXPECT_EQ(cameraStrobeSettings(c), expected);
  EXPECT_TRUE(cameraStrobeSettings(load("strobe: {mode: select, lines: [1]}")).empty());
  EXPECT_THROW(validateStrobeConfig(load("strobe: {mode: camera}"), 4), config::ConfigError);
}

} // namespace
} // namespace ici
