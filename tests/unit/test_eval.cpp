// ici-eval (tools/eval): metrics on fabricated results, the evaluation region, and the SGBM baseline on
// a synthetic textured plate rendered with the DESIGN §1 projection (which checks the sign conventions).

#include <gtest/gtest.h>

#include <cmath>
#include <cstdint>
#include <cstdlib>
#include <fstream>
#include <random>
#include <sstream>

#include "core/io/result_io.h"
#include "core/io/scan_io.h"
#include "core/io/truth_io.h"
#include "tools/eval/eval.h"

#include "tests/unit/temp_dir.h"

namespace {

using namespace ici;
namespace fs = std::filesystem;

class TempDir : public ici::test::TempDir {
public:
  TempDir() : ici::test::TempDir("ici_eval") {}
};

constexpr int kW = 64, kH = 96, kFrames = 30;
constexpr double kPitchMm = 0.05, kStepMm = 0.25; // transport per frame: 5 px
constexpr double kDepthMm = 0.025;
const RectMm kFloor{-0.3, -4.0, 0.3, -3.0};
const std::vector<RectMm> kRefs{{-0.3, -5.0, 0.3, -4.2}, {-0.3, -2.8, 0.3, -2.0}};

// Smooth value noise on the object (mm), 8 bit: random but identical wherever the point is seen.
double texture(double x, double y) {
  constexpr double kCellMm = 0.07;
  auto hash = [](int64_t i, int64_t j) {
    uint64_t h = static_cast<uint64_t>(i) * 0x9E3779B97F4A7C15ull ^ static_cast<uint64_t>(j) * 0xC2B2AE3D27D4EB4Full;
    h ^= h >> 29;
    h *= 0xBF58476D1CE4E5B9ull;
    h ^= h >> 32;
    return static_cast<double>(h & 0xFFFF) / 65535.0;
  };
  const double fx = x / kCellMm, fy = y / kCellMm;
  const auto i = static_cast<int64_t>(std::floor(fx)), j = static_cast<int64_t>(std::floor(fy));
  auto smooth = [](double t) { return t * t * (3 - 2 * t); };
  const double tx = smooth(fx - i), ty = smooth(fy - j);
  const double a = hash(i, j) * (1 - tx) + hash(i + 1, j) * tx;
  const double b = hash(i, j + 1) * (1 - tx) + hash(i + 1, j + 1) * tx;
  return 40.0 + 175.0 * (a * (1 - ty) + b * ty);
}

// Truth: a plate at plateMm with a trench of kDepthMm over kFloor.
double truthHeight(double plateMm, double x, double y) {
  const bool inFloor = x >= kFloor[0] && x <= kFloor[2] && y >= kFloor[1] && y <= kFloor[3];
  return inFloor ? plateMm - kDepthMm : plateMm;
}

ScanInfo plateInfo(std::optional<double> zcMm) {
  ScanInfo info;
  info.sensor = {kW, kH, 8};
  info.optics.pixelPitchMm = kPitchMm;
  info.optics.projectionCenterMm = zcMm;
  info.optics.u0 = (kW - 1) / 2.0;
  info.optics.v0 = (kH - 1) / 2.0;
  info.lights = {{"C1", {0.0, 0.0, 1.0}}};
  return info;
}

// Renders a flat plate at plateMm (the trench is too shallow to matter for the images) with the DESIGN §1
// projection: pixel (u, v) at transport T sees object point objectFromPixel(u, v, h, T).
void makePlateScan(const fs::path &dir, std::optional<double> zcMm, double plateMm) {
  const ScanInfo info = plateInfo(zcMm);
  ScanWriter w(dir, info);
  for (int k = 0; k < kFrames; ++k) {
    const double t = kStepMm * k;
    cv::Mat img(kH, kW, CV_8UC1);
    for (int v = 0; v < kH; ++v)
      for (int u = 0; u < kW; ++u) {
        const Point2 o = info.optics.objectFromPixel(u, v, plateMm, t);
        img.at<uchar>(v, u) = cv::saturate_cast<uchar>(texture(o.x, o.y));
      }
    // Index gap after frame 10: a dropped frame must shift nothing.
    w.writeFrame({k + (k > 10 ? 1 : 0), 1000 * k, 0, t}, img);
  }
  w.close();
  Truth truth;
  truth.grid = {-2.0, -10.0, 0.025, 161, 521};
  truth.height = cv::Mat(truth.grid.height, truth.grid.width, CV_32FC1);
  for (int i = 0; i < truth.grid.height; ++i)
    for (int j = 0; j < truth.grid.width; ++j)
      truth.height.at<float>(i, j) = static_cast<float>(truthHeight(plateMm, truth.grid.xOf(j), truth.grid.yOf(i)));
  truth.scene = "plate";
  truth.heightMinMm = plateMm - kDepthMm;
  truth.heightMaxMm = plateMm;
  truth.steps = {{"trench_25um", kDepthMm, kFloor, kRefs}};
  writeTruth(dir / "truth", truth);
}

const Grid kResultGrid{-1.5, -8.0, 0.05, 61, 201};

Result plateResult(double plateMm, double offsetMm) {
  Result r;
  r.grid = kResultGrid;
  r.height = cv::Mat(r.grid.height, r.grid.width, CV_32FC1);
  for (int i = 0; i < r.grid.height; ++i)
    for (int j = 0; j < r.grid.width; ++j)
      r.height.at<float>(i, j) = static_cast<float>(truthHeight(plateMm, r.grid.xOf(j), r.grid.yOf(i)) + offsetMm);
  r.confidence = cv::Mat(r.grid.height, r.grid.width, CV_32FC1, cv::Scalar(1.0));
  r.texture = cv::Mat(r.grid.height, r.grid.width, CV_8UC1, cv::Scalar(128));
  return r;
}

TEST(Eval, RegionFollowsTheMiddleThirds) {
  TempDir tmp;
  makePlateScan(tmp.path() / "scan", 100.0, 5.0);
  const ScanReader scan(tmp.path() / "scan");
  const eval::Region r = eval::evalRegion(scan.info(), scan.frames(), kResultGrid, {});
  const double u0 = (kW - 1) / 2.0, v0 = (kH - 1) / 2.0;
  const double tMax = kStepMm * (kFrames - 1);
  EXPECT_NEAR(r.xMinMm, (kW / 3.0 - u0) * kPitchMm, 1e-12);
  EXPECT_NEAR(r.xMaxMm, (2 * kW / 3.0 - u0) * kPitchMm, 1e-12);
  // Crosses the whole middle third: at row 2H/3 at the last frame, at row H/3 at the first.
  EXPECT_NEAR(r.yMinMm, (2 * kH / 3.0 - v0) * kPitchMm - tMax, 1e-12);
  EXPECT_NEAR(r.yMaxMm, (kH / 3.0 - v0) * kPitchMm - 0.0, 1e-12);
  const int cols = static_cast<int>(std::floor((r.xMaxMm + 1.5) / 0.05) - std::ceil((r.xMinMm + 1.5) / 0.05) + 1);
  const int rows =
      static_cast<int>(std::floor((r.yMaxMm + 8.0) / 0.05 + 1e-9) - std::ceil((r.yMinMm + 8.0) / 0.05 - 1e-9) + 1);
  EXPECT_EQ(r.pixels, cols * rows);
  EXPECT_GT(r.pixels, 1000);

  // A scan shorter than a third of the field of view has no region.
  std::vector<FrameRecord> few(scan.frames().begin(), scan.frames().begin() + 3);
  EXPECT_THROW((void)eval::evalRegion(scan.info(), few, kResultGrid, {}), std::runtime_error);
}

// A trench along the transport, at the Sensors 2022 scale (0.7 µm/px, hypercentric, Zc = −0.667 mm):
// rays lean outwards as they rise, so the floor beside the outer wall (the one farther from the axis)
// is hidden from every frame, a strip of |X_wall|·d/|Zc| (DESIGN §1: a floor point X is imaged where
// the plate point X·Zc/(Zc + d) would be). The floor beside the inner wall and the plate are seen.
TEST(Eval, PointsHiddenFromEveryViewAreMarked) {
  constexpr double kP = 0.0007, kD = 0.05, kOuter = -0.030, kInner = -0.012;
  ScanInfo info;
  info.sensor = {320, 240, 8};
  info.optics.pixelPitchMm = kP;
  info.optics.projectionCenterMm = -0.667;
  info.optics.u0 = 159.5;
  info.optics.v0 = 119.5;
  info.lights = {{"C1", {0.0, 0.0, 1.0}}};
  std::vector<FrameRecord> frames;
  for (int k = 0; k < 120; ++k)
    frames.push_back({k, 0, 0, -0.1 + k * 0.2 / 119});
  Truth truth;
  truth.grid = {-0.15, -0.3, kP, 429, 858};
  truth.height = cv::Mat(truth.grid.height, truth.grid.width, CV_32FC1);
  auto inTrench = [&](double x) { return x > kOuter && x < kInner; };
  for (int i = 0; i < truth.grid.height; ++i)
    for (int j = 0; j < truth.grid.width; ++j)
      truth.height.at<float>(i, j) = inTrench(truth.grid.xOf(j)) ? static_cast<float>(-kD) : 0.0f;
  const Grid result{-0.15 + 0.3 * kP, -0.3 + 0.3 * kP, kP, 428, 857}; // another phase than the truth's
  eval::Region r = eval::evalRegion(info, frames, result, {});
  const cv::Mat truthL = eval::resampleBilinear(truth.height, truth.grid, r.lattice);
  eval::markHidden(r, info, frames, truth, truthL);
  ASSERT_GT(r.hiddenPixels, 0);

  // Hidden: the floor cells that image outside the outer wall's edge, give or take the cell at the edge.
  const double zc = -0.667, edge = kOuter * (zc + kD) / zc; // the floor point imaged at the wall's top edge
  int expectedCols = 0, hiddenCols = 0;
  for (int j = 0; j < r.lattice.width; ++j) {
    const double x = r.lattice.xOf(j);
    int hidden = 0, inBand = 0;
    for (int i = 0; i < r.lattice.height; ++i) {
      inBand += r.mask.at<uchar>(i, j) != 0;
      hidden += r.mask.at<uchar>(i, j) && r.hidden.at<uchar>(i, j);
    }
    if (inBand == 0)
      continue;
    const bool clearlyHidden = x > kOuter + 0.5 * kP && x < edge - 0.5 * kP;
    const bool clearlySeen = x < kOuter - 0.5 * kP || x > edge + 0.5 * kP;
    if (clearlyHidden) {
      ++expectedCols;
      EXPECT_EQ(hidden, inBand) << "x " << x << ": floor beside the outer wall must be hidden in every row";
    }
    if (clearlySeen) {
      EXPECT_EQ(hidden, 0) << "x " << x << ": seen from the middle third, must stay in the region";
    }
    hiddenCols += hidden == inBand;
  }
  EXPECT_GE(expectedCols, 2); // |X|·d/|Zc| = 2.2 µm = 3.2 px
  EXPECT_LE(hiddenCols, expectedCols + 2);

  // Completeness counts only what could be seen; a height reported at a hidden point is still scored.
  cv::Mat height = truthL.clone(), conf(truthL.size(), CV_32FC1, cv::Scalar(1.0));
  height.setTo(0.0f, r.hidden); // wrong by the depth, and not confident
  conf.setTo(0.0f, r.hidden);
  const eval::MethodMetrics m = eval::computeMetrics(r, truthL, height, conf, {}, {}, 0.001, {});
  EXPECT_EQ(m.seenPixels, m.regionPixels - r.hiddenPixels);
  EXPECT_NEAR(m.completenessPct, 100.0, 1e-9);
  EXPECT_EQ(m.finitePixels, m.regionPixels);
  double sq = 0.0;
  int off = 0; // hidden pixels wrong by more than the tolerance
  for (int i = 0; i < r.lattice.height; ++i)
    for (int j = 0; j < r.lattice.width; ++j)
      if (r.mask.at<uchar>(i, j) && r.hidden.at<uchar>(i, j)) {
        const double e = truthL.at<float>(i, j);
        sq += e * e;
        off += std::abs(e) > 0.001;
      }
  EXPECT_GT(sq, 0.0);
  EXPECT_NEAR(m.rmseMm, std::sqrt(sq / m.finitePixels), 1e-7);
  EXPECT_NEAR(m.badPct, 100.0 * off / m.finitePixels, 1e-9);

  // Entocentric EI-like rays (Zc = 100 mm) lean by X/Zc: nothing of the same trench is hidden.
  info.optics.projectionCenterMm = 100.0;
  eval::Region e = eval::evalRegion(info, frames, result, {});
  eval::markHidden(e, info, frames, truth, eval::resampleBilinear(truth.height, truth.grid, e.lattice));
  EXPECT_EQ(e.hiddenPixels, 0);
}

TEST(Eval, MetricsOfFabricatedResults) {
  TempDir tmp;
  const double plate = 5.0;
  makePlateScan(tmp.path() / "scan", 100.0, plate);
  eval::EvalOptions noSgbm;
  noSgbm.sgbm = false;

  // A known offset: RMSE = MAE = bias = offset, step depth unchanged, nothing bad at the default tolerance.
  writeResult(tmp.path() / "offset", plateResult(plate, 0.01));
  const eval::EvalReport a = eval::evaluate(tmp.path() / "scan", tmp.path() / "offset", noSgbm);
  EXPECT_NEAR(a.tolMm, 100.0 * 0.25 / (kH / 3.0 + 0.25), 1e-12);
  EXPECT_NEAR(a.ours.rmseMm, 0.01, 1e-5);
  EXPECT_NEAR(a.ours.maeMm, 0.01, 1e-5);
  EXPECT_NEAR(a.ours.biasMm, 0.01, 1e-5);
  EXPECT_NEAR(a.ours.completenessPct, 100.0, 1e-9);
  EXPECT_EQ(a.ours.badPct, 0.0);
  EXPECT_EQ(a.ours.regionPixels, a.region.pixels);
  ASSERT_EQ(a.ours.steps.size(), 1u);
  EXPECT_NEAR(a.ours.steps[0].measuredMm, kDepthMm, 1e-5);
  EXPECT_NEAR(a.ours.steps[0].errorMm, 0.0, 1e-5);
  EXPECT_FALSE(a.sgbm.has_value());
  EXPECT_TRUE(a.lightNames.empty());
  EXPECT_TRUE(a.ours.steps[0].lightMeasuredMm.empty());

  // Each light's own heights give their own depth: one light's floor 3 µm shallow, one with no floor at all.
  Result lit = plateResult(plate, 0.0);
  LightPlanes shallow{"C1", lit.height.clone(), lit.confidence.clone()};
  LightPlanes blind{"C2", lit.height.clone(), lit.confidence.clone()};
  for (int i = 0; i < lit.grid.height; ++i)
    for (int j = 0; j < lit.grid.width; ++j) {
      const double x = lit.grid.xOf(j), y = lit.grid.yOf(i);
      if (x >= kFloor[0] && x <= kFloor[2] && y >= kFloor[1] && y <= kFloor[3]) {
        shallow.height.at<float>(i, j) += 0.003f;
        blind.height.at<float>(i, j) = NAN;
      }
    }
  lit.lights = {shallow, blind};
  writeResult(tmp.path() / "lit", lit);
  const eval::EvalReport l = eval::evaluate(tmp.path() / "scan", tmp.path() / "lit", noSgbm);
  EXPECT_EQ(l.lightNames, (std::vector<std::string>{"C1", "C2"}));
  ASSERT_EQ(l.ours.steps.size(), 1u);
  EXPECT_NEAR(l.ours.steps[0].errorMm, 0.0, 1e-5); // the fused heights are right
  ASSERT_EQ(l.ours.steps[0].lightMeasuredMm.size(), 2u);
  EXPECT_NEAR(l.ours.steps[0].lightMeasuredMm[0], kDepthMm - 0.003, 1e-5);
  EXPECT_TRUE(std::isnan(l.ours.steps[0].lightMeasuredMm[1]));

  eval::EvalOptions tight = noSgbm;
  tight.tolMm = 0.005;
  EXPECT_NEAR(eval::evaluate(tmp.path() / "scan", tmp.path() / "offset", tight).ours.badPct, 100.0, 1e-9);

  // Left half NaN: completeness = the share of region columns that remain.
  Result half = plateResult(plate, 0.0);
  const int cut = 31;
  half.height.colRange(0, cut).setTo(NAN);
  // Confidence tells the truth: large errors on some rows carry low confidence.
  for (int i = 0; i < half.grid.height; i += 4) {
    half.height.row(i).colRange(cut, half.grid.width) += 2.0;
    half.confidence.row(i).setTo(0.3);
  }
  // Normals tilted by 10 degrees about X.
  const double tilt = 10.0 * M_PI / 180.0;
  half.normals = cv::Mat(half.grid.height, half.grid.width, CV_32FC3, cv::Scalar(0.0, std::sin(tilt), std::cos(tilt)));
  writeResult(tmp.path() / "half", half);
  const eval::EvalReport b = eval::evaluate(tmp.path() / "scan", tmp.path() / "half", noSgbm);
  int regionCols = 0, keptCols = 0;
  for (int j = 0; j < kResultGrid.width; ++j) {
    const double x = kResultGrid.xOf(j);
    if (x < b.region.xMinMm || x > b.region.xMaxMm)
      continue;
    ++regionCols;
    keptCols += j >= cut;
  }
  ASSERT_GT(keptCols, 0);
  ASSERT_LT(keptCols, regionCols);
  EXPECT_NEAR(b.ours.completenessPct, 100.0 * keptCols / regionCols, 1e-9);
  EXPECT_EQ(b.ours.highConfBadPct, 0.0);
  EXPECT_EQ(b.ours.midConfBadPct, 100.0);
  EXPECT_GT(b.ours.midConfPixels, 0);
  EXPECT_EQ(b.ours.highConfPixels + b.ours.midConfPixels, b.ours.finitePixels);
  EXPECT_NEAR(b.ours.badPct, 100.0 * b.ours.midConfPixels / b.ours.finitePixels, 1e-9);
  EXPECT_NEAR(b.ours.normalMedianDeg, 10.0, 1e-3);
  EXPECT_GT(b.ours.normalPixels, 0);
}

// Reliability table and ECE on a synthetic result whose calibration is known: 10 deciles of 100 cells,
// confidence 0.1·b + 0.05 in decile b, and a chosen number of cells within the tolerance.
TEST(Eval, ReliabilityTableOfAKnownCalibration) {
  const double tol = 0.01;
  eval::Region region;
  region.lattice = {0.0, 0.0, 0.01, 100, 11};
  region.mask = cv::Mat(11, 100, CV_8UC1, cv::Scalar(255));
  region.hidden = cv::Mat(11, 100, CV_8UC1, cv::Scalar(0));
  cv::Mat truth(11, 100, CV_32FC1, cv::Scalar(0.0)), height(11, 100, CV_32FC1), conf(11, 100, CV_32FC1);
  // Row b (0..9): confidence 0.1·b + 0.05, the first within(b) cells within the tolerance, the rest 2·tol off.
  // Row 10 (confidence 0.95, 2·tol off): hidden, no height, no truth: not counted; its last cell has a NaN
  // confidence (counted in decile 0) unless extraCell is false.
  auto metrics = [&](auto within, bool extraCell) {
    for (int b = 0; b < 10; ++b)
      for (int j = 0; j < 100; ++j) {
        conf.at<float>(b, j) = static_cast<float>(0.1 * b + 0.05);
        height.at<float>(b, j) = static_cast<float>(j < within(b) ? 0.5 * tol : 2.0 * tol);
      }
    conf.row(10).setTo(0.95);
    height.row(10).setTo(2.0 * tol);
    region.hidden.row(10).colRange(0, 40).setTo(255);
    height.row(10).colRange(40, 80).setTo(NAN);
    truth.row(10).colRange(80, 99).setTo(NAN);
    conf.at<float>(10, 99) = NAN;
    if (!extraCell) height.at<float>(10, 99) = NAN;
    return eval::computeMetrics(region, truth, height, conf, {}, {}, tol, {});
  };
  const double decile0Conf = 0.05 * 100 / 101.0; // decile 0 with the extra cell (confidence NaN = 0)

  // Calibrated: 5, 15, ..., 95 of 100 within.
  eval::MethodMetrics m = metrics([](int b) { return 10 * b + 5; }, true);
  ASSERT_EQ(m.reliability.cells, 1001);
  EXPECT_EQ(m.reliability.bins[0].cells, 101);
  EXPECT_NEAR(m.reliability.bins[0].meanConfidence, decile0Conf, 1e-6);
  EXPECT_NEAR(m.reliability.bins[0].withinFraction, 5 / 101.0, 1e-9);
  for (int b = 1; b < 10; ++b) {
    EXPECT_EQ(m.reliability.bins[b].cells, 100) << b;
    EXPECT_NEAR(m.reliability.bins[b].meanConfidence, 0.1 * b + 0.05, 1e-6) << b;
    EXPECT_NEAR(m.reliability.bins[b].withinFraction, 0.1 * b + 0.05, 1e-9) << b;
  }
  EXPECT_NEAR(m.reliability.ece, 101 / 1001.0 * std::abs(decile0Conf - 5 / 101.0), 1e-6);
  EXPECT_LT(m.reliability.ece, 1e-3);

  // Underconfident by 0.05 in deciles 0..2, overconfident by 0.3 from decile 3 up.
  m = metrics([](int b) { return b < 3 ? 10 * b + 10 : 10 * b - 25; }, true);
  const double gap0 = std::abs(decile0Conf - 10 / 101.0);
  EXPECT_NEAR(m.reliability.ece, (101 * gap0 + 2 * 100 * 0.05 + 7 * 100 * 0.3) / 1001.0, 1e-6);

  // Everything within the tolerance: ECE = mean(1 − confidence) = 0.5.
  m = metrics([](int) { return 100; }, false);
  ASSERT_EQ(m.reliability.cells, 1000);
  EXPECT_NEAR(m.reliability.ece, 0.5, 1e-6);
  for (int b = 0; b < 10; ++b) EXPECT_DOUBLE_EQ(m.reliability.bins[b].withinFraction, 1.0) << b;

  // Printed, and in the JSON.
  eval::EvalReport rep;
  rep.tolMm = tol;
  rep.ours = m;
  const std::string json = eval::toJson(rep), table = eval::formatTable(rep);
  const auto at = json.find("\"ece\": ");
  ASSERT_NE(at, std::string::npos) << json;
  EXPECT_NEAR(std::strtod(json.c_str() + at + 7, nullptr), 0.5, 1e-6);
  EXPECT_NE(json.find("\"reliability\": [{\"conf_min\": 0, \"conf_max\": 0.1, \"cells\": 100, "), std::string::npos)
      << json;
  EXPECT_NE(table.find("expected calibration error (1000 px)"), std::string::npos) << table;
  EXPECT_NE(table.find("0.9-1.0"), std::string::npos) << table;

  // No cells: no ECE.
  EXPECT_TRUE(std::isnan(eval::reliabilityOf({}).ece));
}

// Heights far from anything measured: the distance of each reported height to the nearest measured cell.
TEST(Eval, DistanceOfFilledHeightsFromMeasuredCells) {
  eval::Region region;
  region.lattice = {0.0, 0.0, 0.01, 150, 3};
  region.mask = cv::Mat(3, 150, CV_8UC1, cv::Scalar(255));
  const cv::Mat truth(3, 150, CV_32FC1, cv::Scalar(0.0)), height(3, 150, CV_32FC1, cv::Scalar(0.0));
  cv::Mat conf(3, 150, CV_32FC1, cv::Scalar(0.0));
  conf.colRange(0, 10).setTo(1.0); // measured: columns 0..9; filled (confidence 0): 10..149
  eval::MethodMetrics m = eval::computeMetrics(region, truth, height, conf, {}, {}, 0.01, {});
  EXPECT_NEAR(m.maxFillDistanceCells, 140.0, 1e-3);
  EXPECT_EQ(m.farFilledPixels, 3 * 76); // columns 74..149 are more than 64 cells from column 9
  // A measured cell outside the region still counts; a NaN height is not a reported height.
  region.mask.colRange(0, 20).setTo(0);
  height.colRange(100, 150).setTo(NAN);
  m = eval::computeMetrics(region, truth, height, conf, {}, {}, 0.01, {});
  EXPECT_NEAR(m.maxFillDistanceCells, 90.0, 1e-3);
  EXPECT_EQ(m.farFilledPixels, 3 * 26); // columns 74..99
  conf.setTo(0.05);                     // nothing measured
  EXPECT_TRUE(std::isnan(eval::computeMetrics(region, truth, height, conf, {}, {}, 0.01, {}).maxFillDistanceCells));
}

// The SGBM baseline must find a flat plate at its height with the right sign, for entocentric and
// hypercentric optics and for heights above and below the reference plane.
struct PlateCase {
  double zcMm;
  double plateMm;
};

class SgbmPlate : public ::testing::TestWithParam<PlateCase> {};

TEST_P(SgbmPlate, RecoversTheHeight) {
  TempDir tmp;
  const auto [zc, plate] = GetParam();
  makePlateScan(tmp.path() / "scan", zc, plate);
  writeResult(tmp.path() / "res", plateResult(plate, 0.0));
  eval::EvalOptions opts;
  opts.threads = 2;
  const eval::EvalReport rep = eval::evaluate(tmp.path() / "scan", tmp.path() / "res", opts);
  ASSERT_TRUE(rep.sgbm.has_value());
  const eval::MethodMetrics &s = *rep.sgbm;
  EXPECT_GT(rep.sgbmInfo.pairs, 10);
  // Mostly 6 frames of 5 px (closest to H/3 = 32 px); near the end of the scan shorter partners.
  EXPECT_GT(rep.sgbmInfo.shiftPx, 25.0);
  EXPECT_LE(rep.sgbmInfo.shiftPx, 30.0);
  EXPECT_GT(s.completenessPct, 80.0);
  // A wrong sign or a wrong model would miss by the whole plate height (or ~2x of it). What remains is
  // SGBM's sub-pixel bias toward integer disparities (~0.1 px of d ~ 1.5 px here).
  EXPECT_LT(std::abs(s.biasMm), 0.1 * std::abs(plate)) << "bias " << s.biasMm;
  EXPECT_LT(s.medianAbsMm, 0.1 * std::abs(plate));
  EXPECT_LT(s.rmseMm, 0.15 * std::abs(plate));
}

INSTANTIATE_TEST_SUITE_P(Optics, SgbmPlate,
                         ::testing::Values(PlateCase{100.0, 5.0}, PlateCase{-100.0, 5.0}, PlateCase{100.0, -4.0}));

TEST(Eval, RepeatNoiseAndCommandLine) {
  TempDir tmp;
  makePlateScan(tmp.path() / "scan", 100.0, 2.0);
  Result a = plateResult(2.0, 0.0), b = plateResult(2.0, 0.0);
  cv::Mat noise(b.height.size(), CV_32FC1);
  cv::theRNG().state = 7;
  cv::randn(noise, 0.0, 0.01);
  b.height += noise;
  writeResult(tmp.path() / "a", a);
  writeResult(tmp.path() / "b", b);
  eval::EvalOptions opts;
  opts.threads = 2;
  const eval::RepeatReport rep =
      eval::evaluateRepeat(tmp.path() / "scan", tmp.path() / "a", tmp.path() / "scan", tmp.path() / "b", opts);
  EXPECT_NEAR(rep.oursNoiseMm, 0.01 / std::sqrt(2.0), 0.001);
  EXPECT_GT(rep.pixels, 1000);
  EXPECT_EQ(rep.sgbmNoiseMm, 0.0); // the same images give the same SGBM heights
  EXPECT_GT(rep.sgbmPixels, 1000);

  // The executable: table on stdout, JSON file, non-zero exit on bad input.
  const std::string exe = std::string(ICI_BIN_DIR) + "/ici-eval";
  if (!fs::exists(exe))
    GTEST_SKIP() << exe << " not built";
  const fs::path json = tmp.path() / "out.json";
  const std::string cmd = exe + " " + (tmp.path() / "scan").string() + " " + (tmp.path() / "b").string() +
                          " --threads 2 --json " + json.string() + " > " + (tmp.path() / "table.txt").string();
  ASSERT_EQ(std::system(cmd.c_str()), 0) << cmd;
  std::stringstream js, table;
  js << std::ifstream(json).rdbuf();
  table << std::ifstream(tmp.path() / "table.txt").rdbuf();
  EXPECT_NE(js.str().find("\"rmse_mm\": 0.00"), std::string::npos) << js.str();
  EXPECT_NE(js.str().find("\"sgbm\": {"), std::string::npos);
  EXPECT_NE(table.str().find("RMSE um"), std::string::npos) << table.str();
  EXPECT_NE(table.str().find("SGBM"), std::string::npos);
  const std::string bad =
      exe + " " + (tmp.path() / "nope").string() + " " + (tmp.path() / "b").string() + " 2>/dev/null";
  EXPECT_NE(std::system(bad.c_str()), 0);
}

TEST(Eval, RefusesTelecentricScans) {
  TempDir tmp;
  makePlateScan(tmp.path() / "scan", std::nullopt, 0.0);
  writeResult(tmp.path() / "res", plateResult(0.0, 0.0));
  try {
    (void)eval::evaluate(tmp.path() / "scan", tmp.path() / "res");
    ADD_FAILURE() << "telecentric scan accepted";
  } catch (const std::runtime_error &e) {
    EXPECT_NE(std::string(e.what()).find("telecentric"), std::string::npos) << e.what();
  }
}

TEST(Eval, TruthRoundTrip) {
  TempDir tmp;
  makePlateScan(tmp.path() / "scan", 100.0, 1.0);
  const Truth t = readTruth(tmp.path() / "scan" / "truth");
  EXPECT_EQ(t.scene, "plate");
  EXPECT_EQ(t.grid.width, 161);
  EXPECT_EQ(t.heightMinMm, 1.0 - kDepthMm);
  ASSERT_EQ(t.steps.size(), 1u);
  EXPECT_EQ(t.steps[0].referenceMm.size(), 2u);
  EXPECT_EQ(t.steps[0].floorMm[3], kFloor[3]);
  EXPECT_FLOAT_EQ(t.height.at<float>(0, 0), 1.0f);
  EXPECT_THROW((void)parseTruthYaml("grid: {origin_mm: [0, 0], pitch_mm: 1, size: [2, 2]}\n", "truth.yaml"),
               FormatError);
}

} // namespace
