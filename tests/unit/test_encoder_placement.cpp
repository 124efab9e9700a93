// Frame placement by the stage encoder (daemon/encoder_placement.h), against the simulated encoder twin
// (drivers/encoder/sim_encoder.h): the same sampling thread, ring, interpolation and staleness as the
// Modbus encoder, with a scripted position.

#include <gtest/gtest.h>

#include <atomic>
#include <chrono>
#include <memory>
#include <thread>

#include "core/clock.h"
#include "daemon/encoder_placement.h"
#include "drivers/encoder/sim_encoder.h"

namespace {

using ici::EncoderPlacement;
using Outcome = EncoderPlacement::Outcome;
using namespace std::chrono_literals;

constexpr double kSpeed = 10.0; // mm/s
constexpr double kStep = 0.05;  // mm between frames at 200 frames/s

ici::EncoderPlacementSettings settings(bool fallback, int stallFrames = 16) {
  return {kSpeed, fallback, 50'000'000, stallFrames};
}

// Waits until the encoder has sampled past t (its first samples come one poll period after start).
void waitPast(const ici::SimEncoder &enc, int64_t t) {
  for (int i = 0; i < 500 && !enc.positionAt(t); ++i) std::this_thread::sleep_for(1ms);
}

TEST(EncoderPlacement, TheFirstFrameSitsAtThePlansStartAndTheRestFollowTheEncoder) {
  ici::SimEncoder enc(ici::SimEncoder::constantSpeed(kSpeed, 500.0), 1000.0, 50);
  enc.start();
  EncoderPlacement placement(enc, settings(false));
  placement.begin(2.0, kStep);
  std::this_thread::sleep_for(20ms);
  const int64_t t0 = ici::monotonicNs() - 10'000'000;
  const int64_t t1 = t0 + 5'000'000; // 5 ms later: 0.05 mm on
  waitPast(enc, t1);
  const auto a = placement.place(0, t0);
  const auto b = placement.place(1, t1);
  enc.stop();
  ASSERT_EQ(a.outcome, Outcome::Placed) << a.why;
  ASSERT_EQ(b.outcome, Outcome::Placed) << b.why;
  EXPECT_DOUBLE_EQ(a.transportMm, 2.0);
  EXPECT_TRUE(a.originSet);
  EXPECT_FALSE(b.originSet);
  EXPECT_NEAR(b.transportMm - a.transportMm, kSpeed * 0.005, 1e-3);
  ASSERT_TRUE(placement.originMm());
  EXPECT_GT(*placement.originMm(), 500.0); // the encoder's own position of the first frame
}

TEST(EncoderPlacement, AStageThatRunsBackwardsFailsTheScanWithTheDistance) {
  // Forward for 40 ms, then backwards at the same speed.
  ici::SimEncoder enc([](double t) { return t < 0.04 ? kSpeed * t : kSpeed * (0.08 - t); }, 1000.0, 50);
  enc.start();
  EncoderPlacement placement(enc, settings(false));
  placement.begin(0.0, kStep);
  const int64_t start = enc.startNs();
  waitPast(enc, start + 75'000'000);
  const auto fwd = placement.place(0, start + 40'000'000);  // at 0.4 mm
  const auto back = placement.place(1, start + 75'000'000); // at 0.05 mm: 0.35 mm behind
  enc.stop();
  ASSERT_EQ(fwd.outcome, Outcome::Placed) << fwd.why;
  ASSERT_EQ(back.outcome, Outcome::Failed);
  EXPECT_NE(back.why.find("encoder ran backwards: frame 1"), std::string::npos) << back.why;
}

TEST(EncoderPlacement, AFrozenCounterFailsTheScanAfterStallFrames) {
  ici::SimEncoder enc([](double) { return 3.0; }, 1000.0, 50);
  enc.start();
  EncoderPlacement placement(enc, settings(false, 4));
  placement.begin(0.0, kStep);
  std::this_thread::sleep_for(20ms);
  const int64_t t = ici::monotonicNs() - 5'000'000;
  EncoderPlacement::Placement p;
  int placed = 0;
  for (int i = 0; i < 10; ++i) {
    p = placement.place(i, t);
    if (p.outcome != Outcome::Placed) break;
    ++placed;
  }
  enc.stop();
  EXPECT_EQ(placed, 4); // frames 0..3 placed, frame 4 is the fourth without motion
  ASSERT_EQ(p.outcome, Outcome::Failed);
  EXPECT_NE(p.why.find("encoder frozen or stage stopped: frames 0..4"), std::string::npos) << p.why;
}

TEST(EncoderPlacement, WithoutAPositionTheFallbackPlacesAtTheNominalSpeedAndTheEncoderContinuesFromThere) {
  ici::SimEncoder enc(ici::SimEncoder::constantSpeed(kSpeed, 100.0), 1000.0, 50);
  enc.setAnswering(false); // no samples at all: stale from the start
  enc.start();
  EncoderPlacement placement(enc, settings(true));
  placement.begin(1.0, kStep);
  const int64_t t0 = ici::monotonicNs();
  const auto a = placement.place(0, t0);
  const auto b = placement.place(1, t0 + 10'000'000); // 10 ms later at 10 mm/s: 0.1 mm on
  ASSERT_EQ(a.outcome, Outcome::Fallback);
  ASSERT_EQ(b.outcome, Outcome::Fallback);
  EXPECT_DOUBLE_EQ(a.transportMm, 1.0);
  EXPECT_NEAR(b.transportMm, 1.1, 1e-9);
  EXPECT_FALSE(placement.originMm());
  // The encoder answers again: the next frame continues from the fallback's position, not from a jump
  // to the encoder's own coordinates.
  enc.setAnswering(true);
  std::this_thread::sleep_for(20ms);
  const int64_t t2 = ici::monotonicNs() - 5'000'000;
  waitPast(enc, t2);
  const auto c = placement.place(2, t2);
  enc.stop();
  ASSERT_EQ(c.outcome, Outcome::Placed) << c.why;
  const double nominal = 1.1 + kSpeed * 1e-9 * static_cast<double>(t2 - (t0 + 10'000'000));
  EXPECT_NEAR(c.transportMm, nominal, 1e-9);
}

TEST(EncoderPlacement, WithoutAPositionAndNoFallbackTheScanFailsNamingTheFrame) {
  ici::SimEncoder enc(ici::SimEncoder::constantSpeed(kSpeed), 1000.0, 50);
  enc.setAnswering(false);
  enc.start();
  EncoderPlacement placement(enc, settings(false));
  placement.begin(0.0, kStep);
  const auto p = placement.place(7, ici::monotonicNs());
  enc.stop();
  ASSERT_EQ(p.outcome, Outcome::Failed);
  EXPECT_NE(p.why.find("encoder lost: no position for frame 7"), std::string::npos) << p.why;
}

} // namespace
