// The cascade root's coarse-to-fine search (core/root_search.h): its plan, a disparity beyond the narrow
// root's ±search_px found on synthetic frames, the default height range against the optics' depth of
// field (tools/optics), and the deep off-axis trench of photo-trenches measured end to end.

#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <random>
#include <vector>

#include "core/matcher.h"
#include "core/reconstructor.h"
#include "core/root_search.h"
#include "sim/renderer.h"
#include "sim/schedule.h"
#include "sim/sim_spec.h"
#include "tests/support/wave_texture.h"
#include "tools/optics/optics_calc.h"

namespace {

using Texture = ici::test::WaveTexture;

// Column u of the target shows the reference's column shifted by shift + d(u) along v.
cv::Mat render(const Texture &t, int rows, int cols, const std::vector<double> &dv, double noise, unsigned seed) {
  cv::Mat m(rows, cols, CV_32F);
  std::mt19937 rng(seed);
  std::normal_distribution<float> n(0.0f, static_cast<float>(noise));
  for (int v = 0; v < rows; ++v) {
    for (int u = 0; u < cols; ++u) m.at<float>(v, u) = static_cast<float>(t.at(u, v - dv[u])) + n(rng);
  }
  return m;
}

struct Outcome {
  double medianErr[2]; // columns with d = 0, columns with d = deep
  double meanConf[2];
};

// Left half of the columns at disparity 0, right half at `deep` px; the root searches [dLo, dHi].
Outcome matchRoot(double deep, double dLo, double dHi, bool coarse) {
  const Texture tex(11);
  const int rows = 128, cols = 128;
  const double shift = 12.3;
  std::vector<double> zero(cols, 0.0), dv(cols);
  for (int u = 0; u < cols; ++u) dv[u] = shift + (u < cols / 2 ? 0.0 : deep);
  const cv::Mat ref = render(tex, rows, cols, zero, 0.004, 1);
  const cv::Mat tgt = render(tex, rows, cols, dv, 0.004, 2);
  cv::Mat grad;
  ici::gradientV(ref, grad);
  const ici::MatchParams params;
  const ici::RootSearch plan = ici::planRootSearch(dLo, dHi, params.searchPx);
  EXPECT_EQ(plan.factor > 1, coarse);
  cv::Mat pred;
  if (plan.factor > 1) {
    ici::CoarseRoot root(params);
    EXPECT_GT(root.predict(ref, tgt, shift, plan, pred), 0) << "the coarse level found the deep half";
  }
  ici::PairMatcher matcher(params);
  ici::PairEstimate est;
  matcher.match(ref, grad, tgt, shift, pred, plan.lo, plan.hi, est);
  Outcome o{};
  for (int half = 0; half < 2; ++half) {
    std::vector<double> err;
    double conf = 0;
    const int u0 = half == 0 ? 8 : cols / 2 + 8, u1 = half == 0 ? cols / 2 - 8 : cols - 8;
    for (int v = 12; v < rows - 12 - static_cast<int>(shift + std::max(deep, 0.0)); ++v) {
      for (int u = u0; u < u1; ++u) {
        const float d = est.disparity.at<float>(v, u);
        err.push_back(std::isfinite(d) ? std::abs(d - (half == 0 ? 0.0 : deep)) : 1e9);
        conf += est.confidence.at<float>(v, u);
      }
    }
    std::nth_element(err.begin(), err.begin() + static_cast<std::ptrdiff_t>(err.size() / 2), err.end());
    o.medianErr[half] = err[err.size() / 2];
    o.meanConf[half] = conf / static_cast<double>(err.size());
  }
  return o;
}

} // namespace

TEST(RootSearch, PlanIsTheNarrowRootWhenTheRangeFitsAndCoarseToFineBeyond) {
  // ±3 px (search_px 3): every offset at full resolution, as before.
  const ici::RootSearch narrow = ici::planRootSearch(-3.0, 3.0, 3.0);
  EXPECT_EQ(narrow.factor, 1);
  EXPECT_EQ(narrow.lo, -4);
  EXPECT_EQ(narrow.hi, 4);
  // [-3.1, 16]: the fine window ±4 around the prediction, a coarse level at 2 covering the range.
  const ici::RootSearch wide = ici::planRootSearch(-3.1, 16.0, 3.0);
  EXPECT_EQ(wide.factor, 2);
  EXPECT_EQ(wide.lo, -4);
  EXPECT_EQ(wide.hi, 4);
  EXPECT_LE(wide.coarseLo * wide.factor, -3.1);
  EXPECT_GE(wide.coarseHi * wide.factor, 16.0);
  EXPECT_EQ(wide.centre, 0.0);
  // A range 60 px wide goes down to a level of 8; a range that excludes 0 centres the fine window in it.
  EXPECT_EQ(ici::planRootSearch(-20.0, 40.0, 3.0).factor, 8);
  EXPECT_DOUBLE_EQ(ici::planRootSearch(5.0, 20.0, 3.0).centre, 8.0);
}

// A surface 7.6 px of disparity away (beyond the narrow root's ±4 offsets) next to one at 0: the narrow
// root loses it (its minimum lies on the border: no confidence), coarse to fine measures both.
TEST(RootSearch, CoarseToFineFindsADisparityBeyondTheNarrowRange) {
  const Outcome narrow = matchRoot(7.6, -3.0, 3.0, false);
  EXPECT_LT(narrow.medianErr[0], 0.03);
  EXPECT_GT(narrow.medianErr[1], 1.0);
  EXPECT_LT(narrow.meanConf[1], 0.2);
  const Outcome wide = matchRoot(7.6, -4.0, 12.0, true);
  EXPECT_LT(wide.medianErr[0], 0.03);
  EXPECT_LT(wide.medianErr[1], 0.03);
  EXPECT_GT(wide.meanConf[1], 0.5);
  // The same on the other side.
  const Outcome neg = matchRoot(-9.4, -12.0, 4.0, true);
  EXPECT_LT(neg.medianErr[0], 0.03);
  EXPECT_LT(neg.medianErr[1], 0.03);
}

// The default range (height_range_mm null) holds the depth of field that ici-optics computes for both
// papers' set-ups, whatever the transport step; a configured range is searched as given.
TEST(RootSearch, DefaultRangeHoldsTheDepthOfField) {
  for (const ici::OpticalSetup &setup : {ici::sensors2022Setup(), ici::ei2021Setup()}) {
    const ici::OpticalPerformance perf = ici::computeOptics(setup);
    ici::sim::SimSpec spec = ici::sim::buildSpec("ei-flat", {}, {"transport.frames=24"});
    ici::ScanInfo info = spec.scanInfo();
    info.optics.pixelPitchMm = perf.objectPixelUm * 1e-3;
    info.optics.projectionCenterMm = *setup.zcMm;
    info.sensor.height = static_cast<int>(std::lround(setup.fieldMm / info.optics.pixelPitchMm));
    info.sensor.width = info.sensor.height;
    info.optics.v0 = (info.sensor.height - 1) / 2.0;
    info.optics.u0 = info.optics.v0;
    std::vector<ici::FrameRecord> frames;
    for (int i = 0; i < 24; ++i) { // a quarter of the field per same-light frame: ±search_px means little
      ici::FrameRecord r;
      r.index = i;
      r.light = i % static_cast<int>(info.lights.size());
      r.transportMm = i * setup.fieldMm / 4.0 / static_cast<double>(info.lights.size());
      frames.push_back(r);
    }
    ici::ReconParams params;
    params.match.oversampling = 0;
    const ici::ReconSetup s = ici::makeReconSetup(info, ici::planFromFrames(info, frames), params);
    EXPECT_LE(s.geometry.rootMinMm, -0.5e-3 * perf.dofUm) << setup.name;
    EXPECT_GE(s.geometry.rootMaxMm, 0.5e-3 * perf.dofUm) << setup.name;
    params.match.heightRangeMm = std::pair{-0.01, 0.02};
    const ici::ReconSetup c = ici::makeReconSetup(info, ici::planFromFrames(info, frames), params);
    EXPECT_DOUBLE_EQ(c.geometry.rootMinMm, -0.01);
    EXPECT_DOUBLE_EQ(c.geometry.rootMaxMm, 0.02);
  }
}

// photo-trenches' 200 µm trench off the axis lies beyond ±search_px at the smallest baseline (the
// narrow root reached −0.133 mm and measured it at 76 µm): the default range and coarse to fine reach it.
TEST(RootSearch, DeepOffAxisTrenchIsMeasured) {
  const ici::sim::SimSpec spec = ici::sim::buildSpec("photo-trenches", {}, {});
  const ici::sim::Schedule schedule = ici::sim::makeSchedule(spec);
  const ici::sim::Renderer renderer(spec, schedule.transportMinMm, schedule.transportMaxMm);
  const ici::ScanInfo info = spec.scanInfo();
  ici::ReconParams params;
  // The default 300 iterations: TGV starts the floor's cells from the matches that three lights confirm
  // (TgvGuide::start), the rest from the plate around, and 60 iterations left the median at -0.1865 mm.
  // The normals' outlier test drops the occlusion fill of the strip beside the outer wall that no view sees
  // (the plate around agrees on another height), so TGV bridges it at plate height; ici-eval leaves hidden
  // cells out, this median does not: without the test the strip keeps the floor's fill.
  params.normalOutlierRadiusPx = 0;
  ici::Reconstructor recon(info, ici::planFromFrames(info, schedule.frames), params);
  cv::Mat frame;
  for (const auto &rec : schedule.frames) {
    renderer.renderFrame(rec.transportMm, rec.light, rec.index, frame);
    recon.addFrame(rec, frame);
  }
  const ici::Result result = recon.finish();
  const ici::Grid &g = result.grid;
  // Cells whose truth is the trench floor and whose 5 × 5 neighbourhood is too (away from the walls).
  std::vector<double> err; // the floor cells' measured heights
  int floorCells = 0;
  for (int r = 2; r + 2 < g.height; ++r) {
    for (int c = 2; c + 2 < g.width; ++c) {
      bool floor = true;
      for (int dr = -2; dr <= 2 && floor; ++dr)
        for (int dc = -2; dc <= 2 && floor; ++dc)
          floor = std::abs(renderer.rasterHeightAt(g.xOf(c + dc), g.yOf(r + dr)) + 0.2) < 1e-6;
      if (!floor) continue;
      ++floorCells;
      const double h = result.height.at<float>(r, c);
      if (std::isfinite(h)) err.push_back(h);
    }
  }
  ASSERT_GT(floorCells, 200) << "the trench floor is in the grid";
  EXPECT_GT(static_cast<double>(err.size()), 0.6 * floorCells) << "most of the floor is measured";
  std::nth_element(err.begin(), err.begin() + static_cast<std::ptrdiff_t>(err.size() / 2), err.end());
  // The narrow root left this median near −0.08 mm. The strip beside the outer wall that no view sees
  // (docs/accuracy.md, "Hidden points") has no height here and is not counted.
  EXPECT_NEAR(err[err.size() / 2], -0.2, 0.012) << "median height of the 200 um trench's floor (mm)";
}
