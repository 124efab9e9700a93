// The reconstruction end to end in one process (so the sanitizer presets cover it): frames rendered
// by the simulator's renderer, fed one at a time, the result compared with the scene's true height.

#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <functional>
#include <string>
#include <vector>

#include "core/reconstructor.h"
#include "sim/renderer.h"
#include "sim/schedule.h"
#include "sim/sim_spec.h"

namespace {

struct ReconRun {
  ici::Result result;
  ici::ReconStats stats;
  double rmseMm = 0, biasMm = 0;
  double meanConf = 0;
  size_t cells = 0;
};

// Reconstructs a preset and scores the central part of the grid against the renderer's height field.
ReconRun reconstruct(const std::string &preset, const std::vector<std::string> &overrides) {
  const ici::sim::SimSpec spec = ici::sim::buildSpec(preset, {}, overrides);
  const ici::sim::Schedule schedule = ici::sim::makeSchedule(spec);
  const ici::sim::Renderer renderer(spec, schedule.transportMinMm, schedule.transportMaxMm);
  const ici::ScanInfo info = spec.scanInfo();
  ici::ReconParams params;
  params.tgv.iterations = 60;
  ici::Reconstructor recon(info, ici::planFromFrames(info, schedule.frames), params);
  cv::Mat frame;
  for (const auto &rec : schedule.frames) {
    renderer.renderFrame(rec.transportMm, rec.light, rec.index, frame);
    recon.addFrame(rec, frame);
  }
  ReconRun run;
  run.result = recon.finish();
  run.stats = recon.stats();
  const ici::Grid &g = run.result.grid;
  double se = 0, sb = 0, sc = 0;
  size_t region = 0;
  // Central region: the object seen by the middle third of the columns and the middle of the scan;
  // unknown cells (beyond tgv.fill_limit_px of every measured cell) are not scored, but most must be known.
  for (int r = g.height / 3; r < 2 * g.height / 3; ++r) {
    for (int c = g.width / 3; c < 2 * g.width / 3; ++c) {
      ++region;
      const double h = run.result.height.at<float>(r, c);
      if (!std::isfinite(h)) continue;
      const double t = renderer.rasterHeightAt(g.xOf(c), g.yOf(r));
      se += (h - t) * (h - t);
      sb += h - t;
      sc += run.result.confidence.at<float>(r, c);
      ++run.cells;
    }
  }
  EXPECT_GT(run.cells, region / 2) << preset << ": most central cells have a height";
  run.rmseMm = std::sqrt(se / static_cast<double>(run.cells));
  run.biasMm = sb / static_cast<double>(run.cells);
  run.meanConf = sc / static_cast<double>(run.cells);
  return run;
}

} // namespace

TEST(Reconstructor, PyramidWithinMicrometres) {
  const ReconRun run = reconstruct("ei-pyramid", {"transport.frames=64"});
  EXPECT_EQ(run.stats.framesIn, 64u);
  EXPECT_EQ(run.stats.framesIntegrated, 64u); // every frame leaves the stacks: nothing is held back
  EXPECT_GT(run.stats.pairsMatched, 64u);
  // Height unit here is ~0.17 mm: a few µm is a few hundredths of a pixel of disparity.
  EXPECT_LT(run.rmseMm, 0.010) << "bias " << run.biasMm;
  EXPECT_GT(run.meanConf, 0.4);
  EXPECT_EQ(run.result.lights.size(), 4u);
  EXPECT_FALSE(run.result.normals.empty());
  // TGV: every tile with data runs the 60 iterations (no gap tolerance), one without runs none.
  EXPECT_GT(run.stats.tgvSolves, 0u);
  EXPECT_GT(run.stats.tgvIterations, 0u);
  EXPECT_LE(run.stats.tgvIterations, 60u * run.stats.tgvSolves);
  EXPECT_EQ(run.stats.tgvIterations % 60u, 0u);
  EXPECT_EQ(run.result.summary.count("tgv_iterations_mean"), 1u);
  EXPECT_EQ(run.result.summary.count("tgv_gap_median"), 0u);
}

TEST(Reconstructor, HypercentricTrenchesHaveTheRightSign) {
  const ReconRun run = reconstruct("sensors-trenches", {"transport.frames=72"});
  // Trenches go below the plate: the map must reach most of the deepest depth, never rise above it.
  double lo = INFINITY, hi = -INFINITY;
  cv::minMaxLoc(run.result.height, &lo, &hi);
  EXPECT_LT(lo, -0.08);
  EXPECT_LT(run.rmseMm, 0.02);
}

TEST(Reconstructor, DroppedFramesShiftNothing) {
  const ReconRun run = reconstruct("ei-flat", {"transport.frames=48", "transport.drop=0.1"});
  EXPECT_LT(run.stats.framesIn, 48u);
  EXPECT_LT(std::abs(run.biasMm), 0.003);
  EXPECT_LT(run.rmseMm, 0.006);
}

TEST(Reconstructor, RefusesTelecentricOptics) {
  const ici::sim::SimSpec spec = ici::sim::buildSpec("ei-flat", {}, {"transport.frames=8"});
  ici::ScanInfo info = spec.scanInfo();
  info.optics.projectionCenterMm.reset();
  const ici::sim::Schedule schedule = ici::sim::makeSchedule(spec);
  try {
    ici::Reconstructor recon(info, ici::planFromFrames(info, schedule.frames), ici::ReconParams{});
    FAIL() << "telecentric scan accepted";
  } catch (const ici::ReconError &e) {
    EXPECT_NE(std::string(e.what()).find("no parallax"), std::string::npos) << e.what();
  }
}

TEST(Baselines, FractionsBecomeDistinctOrdinalsInsteadOfMerging) {
  const std::vector<double> fov{0.04, 0.08, 0.16, 0.32};
  // A field of view of 25 same-light steps (EI reduced, 4 lights): 1, 2, 4, 8 as before.
  EXPECT_EQ(ici::baselineOrdinals(fov, 25.0), (std::vector<int>{1, 2, 4, 8}));
  // 8.3 steps (6 lights on a cropped sensor): 0.33, 0.66, 1.33 and 2.66 round to 1, 1, 1, 3; they move up to
  // the next free ordinal instead of merging into [1, 3].
  EXPECT_EQ(ici::baselineOrdinals(fov, 8.3), (std::vector<int>{1, 2, 3, 4}));
  // Equal fractions are allowed (the config asks only for ascending) and still give distinct pairs.
  EXPECT_EQ(ici::baselineOrdinals({0.1, 0.1}, 20.0), (std::vector<int>{2, 3}));
  // A baseline that would leave under 20 % overlap is dropped, and so is every one after it.
  EXPECT_EQ(ici::baselineOrdinals(fov, 4.0), (std::vector<int>{1, 2, 3}));
  EXPECT_EQ(ici::baselineOrdinals(fov, 2.0), (std::vector<int>{1}));
  // A field of view narrower than one step still matches neighbours (the old rule's fallback).
  EXPECT_EQ(ici::baselineOrdinals(fov, 1.0), (std::vector<int>{1}));
}

TEST(Baselines, AsManyPairsPerFrameWhateverTheNumberOfLights) {
  // The cost of a frame is two matches per baseline; the configured four baselines must survive the wide
  // same-light spacing of many lights (before, 6 lights kept 3 of them on this scene).
  for (const int lights : {1, 4, 6}) {
    const ici::sim::SimSpec spec =
        ici::sim::buildSpec("ei-flat", {}, {"transport.frames=48", "lights.count=" + std::to_string(lights)});
    const ici::sim::Schedule schedule = ici::sim::makeSchedule(spec);
    const ici::ScanInfo info = spec.scanInfo();
    const ici::ReconSetup setup = ici::makeReconSetup(info, ici::planFromFrames(info, schedule.frames), {});
    const std::vector<int> &b = setup.geometry.baselines;
    EXPECT_EQ(b.size(), 4u) << lights << " light(s)";
    EXPECT_TRUE(std::adjacent_find(b.begin(), b.end(), std::greater_equal<>()) == b.end()) << lights;
  }
}
