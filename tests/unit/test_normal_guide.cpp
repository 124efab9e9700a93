// The normals' part of depth and normal fusion (core/normal_guide.h): slopes, the outlier test, the guide.

#include "core/normal_guide.h"

#include <gtest/gtest.h>
#include <opencv2/core.hpp>

#include <cmath>
#include <limits>
#include <stdexcept>
#include <utility>
#include <vector>

namespace ici {
namespace {

constexpr float kNaN = std::numeric_limits<float>::quiet_NaN();

// The normal of h = a·X + b·Y (object axes, up): (−a, −b, 1) normalised.
cv::Vec3f planeNormal(double a, double b) {
  const double n = std::sqrt(a * a + b * b + 1.0);
  return {static_cast<float>(-a / n), static_cast<float>(-b / n), static_cast<float>(1.0 / n)};
}

TEST(NormalSlopes, AreTheSurfaceGradientScaledAndUnknownOnWalls) {
  cv::Mat normals(3, 4, CV_32FC3, cv::Scalar::all(0)), rel(3, 4, CV_32FC1, cv::Scalar(1.0));
  normals.setTo(planeNormal(0.3, -0.2));
  normals.at<cv::Vec3f>(1, 1) = planeNormal(3.0, 0.0); // 72°: a wall
  normals.at<cv::Vec3f>(1, 2) = cv::Vec3f(kNaN, kNaN, kNaN);
  rel.at<float>(2, 3) = 0.0f;
  cv::Mat sx, sy;
  normalSlopes(normals, rel, 2.0f, -0.5f, sx, sy);
  EXPECT_NEAR(sx.at<float>(0, 0), 0.6f, 1e-5); // 0.3 × 2
  EXPECT_NEAR(sy.at<float>(0, 0), 0.1f, 1e-5); // −0.2 × −0.5: rows running toward −Y
  EXPECT_TRUE(std::isnan(sx.at<float>(1, 1))); // steeper than 60°
  EXPECT_TRUE(std::isnan(sx.at<float>(1, 2))); // unknown normal
  EXPECT_TRUE(std::isnan(sy.at<float>(2, 3))); // no reliability
  EXPECT_THROW(normalSlopes(cv::Mat(3, 4, CV_32FC1), rel, 1.0f, 1.0f, sx, sy), std::invalid_argument);
}

struct Scene {
  cv::Mat f, w, sx, sy, fill;
};

// A plane rising 0.05 units per cell along the columns, strongly measured, with the slopes known; the
// columns from `stepCol` on are raised by `step` (a wall the normals do not see: both sides flat-tilted).
Scene tiltedPlane(int stepCol = 1000, float step = 0.0f) {
  constexpr int kRows = 40, kCols = 60;
  Scene s{cv::Mat(kRows, kCols, CV_32FC1), cv::Mat(kRows, kCols, CV_32FC1, cv::Scalar(0.9)),
          cv::Mat(kRows, kCols, CV_32FC1, cv::Scalar(0.05)), cv::Mat(kRows, kCols, CV_32FC1, cv::Scalar(0.0)),
          cv::Mat::zeros(kRows, kCols, CV_8U)};
  for (int r = 0; r < kRows; ++r)
    for (int c = 0; c < kCols; ++c) s.f.at<float>(r, c) = 0.05f * static_cast<float>(c) + (c >= stepCol ? step : 0.0f);
  return s;
}

int rejectAll(Scene &s, int radius = 16, float minCountSupport = OutlierTest{}.minCountSupport,
              const cv::Mat &confirmed = cv::Mat(), const cv::Mat &fillUpper = cv::Mat()) {
  OutlierTest test;
  test.radius = radius;
  test.minCountSupport = minCountSupport;
  test.threshold = 0.5f;
  std::vector<std::pair<float, float>> scratch;
  return rejectOutliers(s.f, s.w, s.fill, confirmed, fillUpper, s.sx, s.sy, test, cv::Range(0, s.f.rows), scratch);
}

// Every cell tested whatever its weight (as the finisher does), with `single` marking the cells that one
// light alone measured (empty: no light's word).
int rejectEvery(Scene &s, const cv::Mat &single = cv::Mat()) {
  OutlierTest test;
  test.threshold = 0.5f;
  test.maxWeight = std::numeric_limits<float>::infinity();
  std::vector<std::pair<float, float>> scratch;
  return rejectOutliers(s.f, s.w, s.fill, cv::Mat(), cv::Mat(), s.sx, s.sy, test, cv::Range(0, s.f.rows), scratch,
                        single);
}

// A plate of weak matches (weight `plate`), right and with its slopes known; at (20, 30) a spike 30 units
// below it and at (30, 45) a right cell, both of weight `cell` and marked in `single` as one light's alone.
Scene plateWithOneLightCells(float plate, float cell, cv::Mat &single) {
  Scene s = tiltedPlane();
  s.w.setTo(plate);
  single = cv::Mat::zeros(s.f.size(), CV_8U);
  s.f.at<float>(20, 30) -= 30.0f;
  for (const cv::Point p : {cv::Point(30, 20), cv::Point(45, 30)}) {
    s.w.at<float>(p) = cell;
    single.at<uchar>(p) = 1;
  }
  return s;
}

Scene copyOf(const Scene &s) {
  Scene c = s;
  c.w = s.w.clone();
  return c;
}

TEST(NormalOutliers, AWeakWrongMatchLosesItsDataAWeakRightOneKeepsIt) {
  Scene s = tiltedPlane();
  s.f.at<float>(20, 30) += 3.0f; // wrong by 3 units, weak
  s.w.at<float>(20, 30) = 0.01f;
  s.w.at<float>(10, 10) = 0.01f; // right, weak
  s.f.at<float>(30, 40) += 3.0f; // wrong but strong: a measurement the test does not overrule
  const int rejected = rejectAll(s);
  EXPECT_EQ(rejected, 1);
  EXPECT_EQ(s.w.at<float>(20, 30), 0.0f);
  EXPECT_EQ(s.w.at<float>(10, 10), 0.01f);
  EXPECT_EQ(s.w.at<float>(30, 40), 0.9f);
}

TEST(NormalOutliers, ALoneStrongMatchOfOneLightAmidWeakDataLosesItsData) {
  // A plate that only weak matches reach (0.001), right and with its slopes known, and strong cells
  // (0.6) that outweigh every neighbour together: a spike 30 units off that one light alone measured,
  // the same spike where a second light agreed, and a right strong cell of one light alone.
  cv::Mat single;
  Scene s = plateWithOneLightCells(0.001f, 0.6f, single);
  s.f.at<float>(10, 15) += 30.0f; // two lights
  s.w.at<float>(10, 15) = 0.6f;
  Scene without = copyOf(s);
  EXPECT_EQ(rejectEvery(s, single), 1);
  EXPECT_EQ(s.w.at<float>(20, 30), 0.0f);
  EXPECT_EQ(s.w.at<float>(10, 15), 0.6f);
  EXPECT_EQ(s.w.at<float>(30, 45), 0.6f);
  // Without the lights' word the spike outweighs its neighbours and stands.
  EXPECT_EQ(rejectEvery(without), 0);
}

TEST(NormalOutliers, AMatchOfOneLightThatOnlyAFewStrongWrongCellsSupportLosesItsData) {
  // A weak spike of one light alone on a plate of weak matches, with three strong wrong cells at its
  // height among its voters (the lattice of radius 16 reads offsets −16, −13, …, −1, 2, …, 14): they hold
  // over a third of the voters' weight, so the spike passes the weighted vote, but they are 3 of 120. A
  // right cell of one light alone, as weak, stands.
  cv::Mat single;
  Scene s = plateWithOneLightCells(0.01f, 0.02f, single);
  for (const cv::Point p : {cv::Point(32, 22), cv::Point(32, 19), cv::Point(29, 22)}) {
    s.f.at<float>(p) -= 30.0f;
    s.w.at<float>(p) = 0.3f;
  }
  Scene without = copyOf(s);
  // The three strong cells go either way (no voter of theirs agrees with them).
  EXPECT_EQ(rejectEvery(s, single), 4);
  EXPECT_EQ(s.w.at<float>(20, 30), 0.0f);
  EXPECT_EQ(s.w.at<float>(30, 45), 0.02f);
  // Without the lights' word the weighted vote keeps the spike.
  EXPECT_EQ(rejectEvery(without), 3);
  EXPECT_EQ(without.w.at<float>(20, 30), 0.02f);
}

TEST(NormalOutliers, AWeakClusterOfWrongMatchesBesideStrongDataIsRejected) {
  Scene s = tiltedPlane();
  for (int r = 15; r < 22; ++r)
    for (int c = 25; c < 32; ++c) {
      s.f.at<float>(r, c) = 5.0f; // 49 weak cells that agree with each other, not with the plane
      s.w.at<float>(r, c) = 0.005f;
    }
  EXPECT_EQ(rejectAll(s), 49);
}

TEST(NormalOutliers, WeakCellsBesideATrueStepStand) {
  // Weak cells on the raised side of a wall next to it: their own side supports them.
  Scene s = tiltedPlane(30, 2.0f);
  for (int r = 0; r < s.f.rows; ++r) s.w.at<float>(r, 30) = s.w.at<float>(r, 31) = 0.02f;
  EXPECT_EQ(rejectAll(s), 0);
}

TEST(NormalOutliers, AWeaklyMeasuredFloorBesideAStrongRimStandsByNumber) {
  // A pit's floor that only weak matches reach, 3 units below a strongly measured rim on both sides, with
  // walls the normals do not see: beside each wall the rim outweighs the floor by far, but a floor cell
  // agrees with most floor cells around it, which are a third or more of its neighbours.
  Scene s = tiltedPlane();
  for (int r = 0; r < s.f.rows; ++r)
    for (int c = 20; c < 46; ++c) {
      s.f.at<float>(r, c) -= 3.0f;
      s.w.at<float>(r, c) = 0.005f;
    }
  Scene byWeight = s;
  byWeight.w = s.w.clone();
  EXPECT_EQ(rejectAll(s), 0);
  // Counted by weight alone, the floor beside the walls loses its data (what the pit of photo-trenches showed).
  EXPECT_GT(rejectAll(byWeight, 16, 2.0f), 100);
}

TEST(NormalOutliers, AFillIsRejectedWhereTheNormalsBridgeTheHoleButKeptAtAStep) {
  // An occlusion fill (the lower side's height across a hole): wrong on the smooth plane, where every
  // measured neighbour agrees on one height; right beside a step, where they do not.
  Scene smooth = tiltedPlane();
  for (int c = 28; c < 34; ++c) {
    smooth.f.at<float>(20, c) = smooth.f.at<float>(20, 27) - 2.0f;
    smooth.w.at<float>(20, c) = 0.02f;
    smooth.fill.at<uchar>(20, c) = 1;
  }
  EXPECT_EQ(rejectAll(smooth), 6);
  Scene step = tiltedPlane(31, -2.0f);
  for (int c = 28; c < 34; ++c) {
    step.f.at<float>(20, c) = step.f.at<float>(20, 34); // the lower side
    step.w.at<float>(20, c) = 0.02f;
    step.fill.at<uchar>(20, c) = 1;
  }
  EXPECT_EQ(rejectAll(step), 0);
}

TEST(NormalOutliers, AFillBesideAStrongRimStandsWhereTheLightsConfirmedTheWeakFloor) {
  // A pit's floor 3 units below a strongly measured rim (weight 0.9), reached only by weak matches
  // (0.005) that several lights agree on, with walls the normals do not see; beside the wall on the floor
  // side, occlusion fills at the floor's height. By weight the rim holds the consensus (99 % of it) and
  // the fills go; the confirmed floor counts as measured, so there is no consensus and they stand.
  Scene s = tiltedPlane();
  cv::Mat confirmed = cv::Mat::zeros(s.f.size(), CV_8U);
  for (int r = 0; r < s.f.rows; ++r)
    for (int c = 20; c < 46; ++c) {
      s.f.at<float>(r, c) -= 3.0f;
      s.w.at<float>(r, c) = 0.005f;
      confirmed.at<uchar>(r, c) = 1;
    }
  // The fills keep their cells' mark (TileFinisher::markConfirmed runs before the fill): a fill is judged
  // by measured neighbours only, so the mark of another fill does not count.
  for (int r = 10; r < 30; ++r)
    for (int c = 20; c < 22; ++c) {
      s.w.at<float>(r, c) = 0.02f;
      s.fill.at<uchar>(r, c) = 1;
    }
  Scene unconfirmed = s;
  unconfirmed.w = s.w.clone();
  EXPECT_EQ(rejectAll(s, 16, OutlierTest{}.minCountSupport, confirmed), 0);
  EXPECT_EQ(rejectAll(unconfirmed), 40);
  // Confirmed neighbours that all agree on one height still overrule a fill off it (the smooth plane).
  Scene smooth = tiltedPlane();
  for (int c = 28; c < 34; ++c) {
    smooth.f.at<float>(20, c) = smooth.f.at<float>(20, 27) - 2.0f;
    smooth.w.at<float>(20, c) = 0.02f;
    smooth.fill.at<uchar>(20, c) = 1;
  }
  EXPECT_EQ(rejectAll(smooth, 16, OutlierTest{}.minCountSupport, 1 - smooth.fill), 6);
}

// A pit's floor `depth` units below a strongly measured rim (weight 0.9), reached only by weak matches
// (0.005) that no two lights agree on, walls the normals do not see; fills at the floor's height beside
// the wall at column 20, made between the floor and the rim (the fill's upper side: the rim's height at
// column 19). Returns the fills rejected.
int fillsRejectedBesideAWall(float depth, bool withUpper) {
  Scene s = tiltedPlane();
  for (int r = 0; r < s.f.rows; ++r)
    for (int c = 20; c < 46; ++c) {
      s.f.at<float>(r, c) -= depth;
      s.w.at<float>(r, c) = 0.005f;
    }
  cv::Mat upper(s.f.size(), CV_32FC1, cv::Scalar(kNaN));
  for (int r = 10; r < 30; ++r)
    for (int c = 20; c < 22; ++c) {
      s.w.at<float>(r, c) = 0.02f;
      s.fill.at<uchar>(r, c) = 1;
      upper.at<float>(r, c) = s.f.at<float>(r, 19);
    }
  return rejectAll(s, 16, OutlierTest{}.minCountSupport, cv::Mat(), withUpper ? upper : cv::Mat());
}

TEST(NormalOutliers, AFillFarBelowARimWhoseHeightIsTheConsensusStands) {
  // By weight the rim holds the consensus (99 % of it), and that consensus is the rim's own height: what
  // the flat normals of a deep wall's top predict across it. 15 units is 30 thresholds (wallJumps 20).
  EXPECT_EQ(fillsRejectedBesideAWall(15.0f, true), 0);
  EXPECT_EQ(fillsRejectedBesideAWall(15.0f, false), 40); // without the upper sides: rejected, as before
  // A shallow step (3 units, 6 thresholds) is no deep wall: the consensus overrules the fills.
  EXPECT_EQ(fillsRejectedBesideAWall(3.0f, true), 40);
  // The smooth plane's fills (a bridge: the consensus is the plane's height at the hole, between the
  // sides) are rejected with their upper sides known too.
  Scene smooth = tiltedPlane();
  cv::Mat upper(smooth.f.size(), CV_32FC1, cv::Scalar(kNaN));
  for (int c = 28; c < 34; ++c) {
    smooth.f.at<float>(20, c) = smooth.f.at<float>(20, 27) - 2.0f;
    smooth.w.at<float>(20, c) = 0.02f;
    smooth.fill.at<uchar>(20, c) = 1;
    upper.at<float>(20, c) = smooth.f.at<float>(20, 34);
  }
  EXPECT_EQ(rejectAll(smooth, 16, OutlierTest{}.minCountSupport, cv::Mat(), upper), 6);
}

TEST(NormalGuide, AveragesTheTwoCellsOfEachDifferenceAndWeighsWhatStereoLeft) {
  Scene s = tiltedPlane();
  s.sx.at<float>(5, 6) = 0.15f;
  s.sy.at<float>(6, 5) = 0.2f;
  s.f.at<float>(7, 7) = kNaN;
  s.w.at<float>(8, 8) = 0.25f;
  const cv::Mat rel(s.f.size(), CV_32FC1, cv::Scalar(0.8));
  s.sx.at<float>(9, 9) = kNaN;
  TgvGuide g;
  buildNormalGuide(s.sx, s.sy, rel, s.f, s.w, g);
  EXPECT_NEAR(g.gx.at<float>(5, 5), 0.1f, 1e-6);      // (0.05 + 0.15) / 2
  EXPECT_NEAR(g.gy.at<float>(5, 5), 0.1f, 1e-6);      // (0 + 0.2) / 2
  EXPECT_NEAR(g.weight.at<float>(7, 7), 0.8f, 1e-6);  // nothing measured: the normals' reliability
  EXPECT_NEAR(g.weight.at<float>(8, 8), 0.6f, 1e-6);  // 0.8 × (1 − 0.25)
  EXPECT_NEAR(g.weight.at<float>(1, 1), 0.08f, 1e-6); // 0.8 × (1 − 0.9)
  EXPECT_EQ(g.weight.at<float>(9, 9), 0.0f);          // no slope at the cell
  EXPECT_EQ(g.weight.at<float>(9, 8), 0.0f);          // nor at its right neighbour
}

} // namespace
} // namespace ici
