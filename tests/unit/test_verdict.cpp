// The pass/fail verdict of a scan against a recipe's tolerances (core/verdict.h): region in mm, robust
// min/max, coverage, mean confidence, NaN handling, empty regions, failed scans.

#include <gtest/gtest.h>

#include <cmath>
#include <limits>

#include "core/verdict.h"

namespace {

using ici::Grid;
using ici::Tolerances;
using ici::Verdict;
using ici::VerdictResult;

constexpr float kNaN = std::numeric_limits<float>::quiet_NaN();

// A w × h grid with origin (10, 20) mm and pitch 0.5 mm, heights `h`, confidence `k` everywhere.
struct Rasters {
  Grid grid{10.0, 20.0, 0.5, 0, 0};
  cv::Mat height, confidence;
  Rasters(int w, int h, float heightMm, float conf)
      : height(h, w, CV_32FC1, cv::Scalar(heightMm)), confidence(h, w, CV_32FC1, cv::Scalar(conf)) {
    grid.width = w;
    grid.height = h;
  }
  [[nodiscard]] Verdict judge(const Tolerances &t) const { return ici::judge(height, confidence, grid, t); }
};

const ici::VerdictCheck *checkOf(const Verdict &v, const std::string &name) {
  for (const auto &c : v.checks)
    if (c.name == name) return &c;
  return nullptr;
}

} // namespace

TEST(Verdict, NoToleranceNoVerdict) {
  const Rasters r(10, 10, 1.0f, 1.0f);
  Tolerances t;
  t.regionMm = std::array<double, 4>{10, 20, 12, 22}; // a region alone checks nothing
  const Verdict v = r.judge(t);
  EXPECT_EQ(v.result, VerdictResult::None);
  EXPECT_TRUE(v.checks.empty());
  EXPECT_TRUE(v.reasons.empty());
  EXPECT_STREQ(ici::verdictName(v.result), "none");
}

TEST(Verdict, HeightLimitsPassAndFailWithReasons) {
  Rasters r(20, 10, 0.3f, 0.9f);
  Tolerances t;
  t.heightMinMm = 0.0;
  t.heightMaxMm = 0.4;
  Verdict v = r.judge(t);
  EXPECT_EQ(v.result, VerdictResult::Pass);
  ASSERT_EQ(v.checks.size(), 2u);
  EXPECT_EQ(v.checks[0].name, "height_min_mm");
  EXPECT_NEAR(v.checks[0].value, 0.3, 1e-6);
  EXPECT_EQ(v.checks[0].limit, 0.0);
  EXPECT_TRUE(v.checks[0].ok);
  EXPECT_EQ(v.regionCells, 200);
  EXPECT_EQ(v.validCells, 200);

  t.heightMaxMm = 0.25;
  v = r.judge(t);
  EXPECT_EQ(v.result, VerdictResult::Fail);
  ASSERT_EQ(v.reasons.size(), 1u);
  EXPECT_NE(v.reasons[0].find("height_max_mm"), std::string::npos) << v.reasons[0];
  EXPECT_FALSE(checkOf(v, "height_max_mm")->ok);
  EXPECT_TRUE(checkOf(v, "height_min_mm")->ok);
}

TEST(Verdict, RobustExtremesIgnoreAFewOutliers) {
  // 40 × 50 = 2000 cells at 0.2 mm with 5 spikes to 5 mm and 5 pits to -5 mm: 0.25% at each end.
  Rasters r(40, 50, 0.2f, 1.0f);
  for (int i = 0; i < 5; ++i) {
    r.height.at<float>(i, 3) = 5.0f;
    r.height.at<float>(10 + i, 7) = -5.0f;
  }
  Tolerances t;
  t.heightMinMm = 0.1;
  t.heightMaxMm = 0.3;
  t.robustFraction = 0.005; // 10 of 2000 at each end: more than the outliers
  EXPECT_EQ(r.judge(t).result, VerdictResult::Pass);
  t.robustFraction = 0.0; // the true extremes
  const Verdict v = r.judge(t);
  EXPECT_EQ(v.result, VerdictResult::Fail);
  EXPECT_EQ(v.reasons.size(), 2u);
  EXPECT_NEAR(checkOf(v, "height_max_mm")->value, 5.0, 1e-6);
  EXPECT_NEAR(checkOf(v, "height_min_mm")->value, -5.0, 1e-6);
  // Many spikes are not noise: 5% of the cells at 5 mm fail even the robust maximum.
  for (int row = 0; row < 50; ++row) r.height.at<float>(row, 39) = r.height.at<float>(row, 38) = 5.0f;
  t.robustFraction = 0.005;
  EXPECT_EQ(r.judge(t).result, VerdictResult::Fail);
}

TEST(Verdict, RegionSelectsCellsByTheirCentresInMm) {
  // Left half (columns 0..9) at 1 mm, right half at 0 mm; columns 10..19 have centres x = 15.0 .. 19.5 mm.
  Rasters r(20, 10, 0.0f, 1.0f);
  r.height(cv::Rect(0, 0, 10, 10)).setTo(1.0f);
  Tolerances t;
  t.heightMaxMm = 0.5;
  EXPECT_EQ(r.judge(t).result, VerdictResult::Fail); // whole grid
  t.regionMm = std::array<double, 4>{15.0, 20.0, 19.5, 24.5}; // exactly the right half, edges on centres
  const Verdict v = r.judge(t);
  EXPECT_EQ(v.result, VerdictResult::Pass);
  EXPECT_EQ(v.regionCells, 100);
  t.regionMm = std::array<double, 4>{14.9, 20.0, 19.5, 24.5}; // one more column: column 9 at x = 14.5 stays out
  EXPECT_EQ(r.judge(t).regionCells, 100);
  t.regionMm = std::array<double, 4>{14.4, 20.0, 19.5, 24.5}; // now column 9 (1 mm) is in
  EXPECT_EQ(r.judge(t).result, VerdictResult::Fail);
}

TEST(Verdict, CoverageAndMeanConfidenceCountTheRegion) {
  Rasters r(10, 10, 0.0f, 0.0f);
  r.confidence(cv::Rect(0, 0, 10, 4)).setTo(0.5f); // 40% covered, mean 0.2
  r.confidence.at<float>(9, 9) = 0.05f;            // below the coverage threshold: counted in the mean only
  Tolerances t;
  t.coverageMin = 0.4;
  t.meanConfidenceMin = 0.2;
  Verdict v = r.judge(t);
  EXPECT_EQ(v.result, VerdictResult::Pass) << (v.reasons.empty() ? "" : v.reasons[0]);
  EXPECT_NEAR(checkOf(v, "coverage_min")->value, 0.4, 1e-9);
  EXPECT_NEAR(checkOf(v, "mean_confidence_min")->value, 0.2005, 1e-6);
  t.coverageMin = 0.41;
  v = r.judge(t);
  EXPECT_EQ(v.result, VerdictResult::Fail);
  ASSERT_EQ(v.reasons.size(), 1u);
  EXPECT_NE(v.reasons[0].find("coverage_min"), std::string::npos);
  // A region reaching past the grid: the cells outside were not measured.
  t.coverageMin = 0.4;
  t.regionMm = std::array<double, 4>{10.0, 20.0, 14.5, 26.5}; // rows 0..13, 4 of them outside the grid
  v = r.judge(t);
  EXPECT_EQ(v.regionCells, 140);
  EXPECT_NEAR(checkOf(v, "coverage_min")->value, 40.0 / 140.0, 1e-9);
  EXPECT_EQ(v.result, VerdictResult::Fail);
}

TEST(Verdict, NaNHeightsAndConfidencesAreNotValid) {
  Rasters r(10, 10, 0.1f, 1.0f);
  r.height(cv::Rect(0, 0, 10, 5)).setTo(kNaN);      // upper half: no height
  r.confidence(cv::Rect(0, 5, 5, 5)).setTo(kNaN);   // lower left: NaN confidence reads as 0
  r.height(cv::Rect(0, 5, 5, 5)).setTo(9.0f);       // ... so these heights are never judged
  Tolerances t;
  t.heightMaxMm = 0.2;
  t.meanConfidenceMin = 0.75;
  Verdict v = r.judge(t);
  EXPECT_EQ(v.validCells, 25);
  EXPECT_NEAR(checkOf(v, "mean_confidence_min")->value, 0.75, 1e-9);
  EXPECT_EQ(v.result, VerdictResult::Pass);

  // A height check with no valid height at all fails and says so; its value is NaN (null in JSON).
  r.confidence.setTo(0.05f);
  v = r.judge(t);
  EXPECT_EQ(v.result, VerdictResult::Fail);
  EXPECT_EQ(v.validCells, 0);
  EXPECT_TRUE(std::isnan(checkOf(v, "height_max_mm")->value));
  EXPECT_NE(v.reasons[0].find("no valid height"), std::string::npos) << v.reasons[0];
}

TEST(Verdict, EmptyRegionFails) {
  const Rasters r(10, 10, 0.0f, 1.0f);
  Tolerances t;
  t.coverageMin = 0.0;                                     // would pass anything
  t.regionMm = std::array<double, 4>{100, 100, 101, 101}; // far outside the grid
  Verdict v = r.judge(t);
  EXPECT_EQ(v.result, VerdictResult::Fail);
  EXPECT_EQ(v.regionCells, 3 * 3); // cells, but none of them in the grid
  EXPECT_NE(v.reasons[0].find("holds no cell"), std::string::npos) << v.reasons[0];
  t.regionMm = std::array<double, 4>{10.1, 20.1, 10.2, 20.2}; // between two cell centres: no cell
  v = r.judge(t);
  EXPECT_EQ(v.result, VerdictResult::Fail);
  EXPECT_EQ(v.regionCells, 0);
  EXPECT_NE(v.reasons[0].find("holds no cell"), std::string::npos) << v.reasons[0];
  // An empty grid (a scan without rows) holds nothing either.
  const Rasters empty(0, 0, 0.0f, 0.0f);
  t.regionMm.reset();
  EXPECT_EQ(empty.judge(t).result, VerdictResult::Fail);
}

TEST(Verdict, AFailedScanNeverPasses) {
  const Verdict v = ici::failedScanVerdict("aborted", "abort command (Modbus)");
  EXPECT_EQ(v.result, VerdictResult::Fail);
  ASSERT_EQ(v.reasons.size(), 1u);
  EXPECT_EQ(v.reasons[0], "scan aborted: abort command (Modbus)");
  EXPECT_EQ(static_cast<int>(VerdictResult::Pass), 1); // Modbus input 14
  EXPECT_EQ(static_cast<int>(VerdictResult::Fail), 2);
}
