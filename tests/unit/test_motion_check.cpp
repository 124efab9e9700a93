// The transport check (core/motion_check.h): the image motion between two frames of one light, measured
// by phase correlation, against the transport's ΔT / p; a scan whose transport disagrees is refused.

#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <optional>
#include <string>
#include <vector>

#include "core/reconstructor.h"
#include "sim/renderer.h"
#include "sim/schedule.h"
#include "sim/sim_spec.h"

namespace {

// Renders the preset and reconstructs it with every frame's transport multiplied by `transportScale`
// (a wrong encoder.counts_per_mm; −1: the axis reversed). Returns the error, or "" when the scan ran.
std::string reconstructWithTransport(const std::string &preset, double transportScale,
                                     std::optional<ici::MotionMeasurement> *motion = nullptr,
                                     std::vector<std::string> overrides = {}) {
  overrides.emplace_back("transport.frames=24");
  const ici::sim::SimSpec spec = ici::sim::buildSpec(preset, {}, overrides);
  const ici::sim::Schedule schedule = ici::sim::makeSchedule(spec);
  const ici::sim::Renderer renderer(spec, schedule.transportMinMm, schedule.transportMaxMm);
  const ici::ScanInfo info = spec.scanInfo();
  std::vector<ici::FrameRecord> told = schedule.frames;
  for (auto &rec : told) rec.transportMm *= transportScale;
  ici::ReconParams params;
  params.tgv.iterations = 10;
  params.match.oversampling = 1; // a band that fits whatever step the transport claims
  try {
    const ici::ReconSetup setup = ici::makeReconSetup(info, ici::planFromFrames(info, told), params);
    ici::LightStack stack(setup.geometry, setup.params);
    cv::Mat frame;
    for (size_t k = 0; k < told.size(); ++k) {
      if (told[k].light != 0) continue;
      renderer.renderFrame(schedule.frames[k].transportMm, told[k].light, told[k].index, frame);
      stack.push(setup.plan.sequence.ordinalOf(told[k].index), told[k], frame, [](ici::FrameEstimate &) {});
    }
    if (motion) *motion = stack.motion();
    if (stack.motion())
      std::printf("%s × %.2f: measured %.2f px, expected %.2f px, response %.3f\n", preset.c_str(), transportScale,
                  stack.motion()->measuredPx, stack.motion()->expectedPx, stack.motion()->response);
  } catch (const ici::ReconError &e) {
    return e.what();
  }
  return "";
}

} // namespace

TEST(TransportCheck, AgreeingTransportPasses) {
  for (const char *preset : {"ei-pyramid", "sensors-trenches"}) {
    std::optional<ici::MotionMeasurement> m;
    EXPECT_EQ(reconstructWithTransport(preset, 1.0, &m), "") << preset;
    ASSERT_TRUE(m.has_value()) << preset << ": no conclusive measurement on a textured scene";
    EXPECT_NEAR(m->measuredPx, m->expectedPx, std::max(1.5, 0.1 * std::abs(m->expectedPx))) << preset;
    EXPECT_GT(std::abs(m->expectedPx), 2.0) << preset;
  }
}

TEST(TransportCheck, WrongScaleOrReversedAxisIsRefusedWithBothNumbers) {
  for (double scale : {3.0, 0.25, -1.0}) {
    const std::string what = reconstructWithTransport("ei-pyramid", scale);
    std::printf("× %.2f: %s\n", scale, what.c_str());
    EXPECT_NE(what.find("the transport disagrees with the images"), std::string::npos) << scale << ": " << what;
    EXPECT_NE(what.find("px along v, the transport says"), std::string::npos) << what;
    EXPECT_NE(what.find("counts_per_mm"), std::string::npos) << what;
  }
}

TEST(TransportCheck, UntexturedFramesConcludeNothing) {
  const cv::Mat flat(120, 160, CV_32F, cv::Scalar(0.5));
  const ici::MotionMeasurement m = ici::measureMotion(flat, flat, 0, 120, 30.0);
  EXPECT_FALSE(m.conclusive());
  EXPECT_FALSE(m.disagrees());
}

// A part without texture: the frames hold their mean (and shading), which does not move with the part, and
// the sensor's noise, which moves anywhere. Neither may read as an image motion that refuses a correct
// transport: before, the windowed mean gave a peak at 0 px ("moved -0.5 px, the transport says 9.2 px").
TEST(TransportCheck, AnUntexturedPartConcludesNothing) {
  std::optional<ici::MotionMeasurement> m;
  EXPECT_EQ(reconstructWithTransport("ei-flat", 1.0, &m, {"texture.contrast=0"}), "");
  EXPECT_FALSE(m.has_value()) << "measured " << m->measuredPx << " px against " << m->expectedPx << " px, response "
                              << m->response;
}
