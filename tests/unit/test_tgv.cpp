// TGV² regulariser: the semantics promised in core/tgv.h, on small synthetic maps with known truth.

#include "core/tgv.h"

#include <gtest/gtest.h>
#include <opencv2/core.hpp>

#include <cmath>
#include <cstdio>
#include <limits>
#include <memory>
#include <stdexcept>
#include <string>

namespace ici {
namespace {

constexpr float kNaN = std::numeric_limits<float>::quiet_NaN();

// Two tilted planes meeting at a vertical step at column stepCol, and a raised tilted plateau.
cv::Mat piecewiseAffine(int width, int height, int stepCol, float stepHeight) {
  cv::Mat m(height, width, CV_32FC1);
  for (int i = 0; i < height; ++i)
    for (int j = 0; j < width; ++j) {
      float v = 1.0f + 0.02f * static_cast<float>(j) + 0.01f * static_cast<float>(i);
      if (j >= stepCol)
        v += stepHeight - 0.015f * static_cast<float>(j - stepCol);
      if (i > height / 2 && j < stepCol / 2)
        v += 2.0f + 0.03f * static_cast<float>(i - height / 2);
      m.at<float>(i, j) = v;
    }
  return m;
}

double rmse(const cv::Mat &a, const cv::Mat &b, const cv::Mat &mask = cv::Mat()) {
  cv::Mat d = a - b;
  return std::sqrt(cv::mean(d.mul(d), mask)[0]);
}

double maxAbsDiff(const cv::Mat &a, const cv::Mat &b) { return cv::norm(a, b, cv::NORM_INF); }

bool allFinite(const cv::Mat &m) { return cv::checkRange(m, true, nullptr, -1e30, 1e30); }

TEST(Tgv, LargeConfidenceReproducesData) {
  cv::Mat f(48, 64, CV_32FC1);
  cv::RNG rng(1);
  rng.fill(f, cv::RNG::UNIFORM, -5.0, 5.0); // rough data: the regulariser would change it a lot
  const cv::Mat c(f.size(), CV_32FC1, cv::Scalar(1e7));
  const cv::Mat u = tgvSolve(f, c, TgvParams{});
  ASSERT_EQ(u.size(), f.size());
  ASSERT_EQ(u.type(), CV_32FC1);
  EXPECT_LT(maxAbsDiff(u, f), 1e-3);
}

TEST(Tgv, PlaneWithHolesIsFilledByThePlane) {
  const int w = 128, h = 112;
  cv::Mat truth(h, w, CV_32FC1);
  for (int i = 0; i < h; ++i)
    for (int j = 0; j < w; ++j)
      truth.at<float>(i, j) = 2.0f + 0.05f * static_cast<float>(j) - 0.03f * static_cast<float>(i);
  cv::Mat f = truth.clone();
  cv::Mat hole(f.size(), CV_8UC1, cv::Scalar(0));
  for (int i = 0; i < h; ++i)
    for (int j = 0; j < w; ++j) {
      const bool disc = std::hypot(i - 50.0, j - 60.0) < 12.0;
      const bool slot = i >= 80 && i < 92 && j >= 10 && j < 40;
      const bool corner = i < 8 && j >= w - 10; // at the map border: Neumann must not bend it
      if (disc || slot || corner) {
        f.at<float>(i, j) = kNaN;
        hole.at<uchar>(i, j) = 1;
      }
    }
  const cv::Mat c(f.size(), CV_32FC1, cv::Scalar(1.0));
  const cv::Mat u = tgvSolve(f, c, TgvParams{});
  ASSERT_TRUE(allFinite(u));
  double worst = 0.0;
  cv::minMaxLoc(cv::abs(u - truth), nullptr, &worst, nullptr, nullptr, hole);
  // Range of the plane ≈ 9.7: the holes are filled to 0.01 % of it, the map corner included.
  EXPECT_LT(worst, 1e-3) << "max error inside the holes";
  EXPECT_LT(maxAbsDiff(u, truth), 1e-3);
}

TEST(Tgv, StepIsPreserved) {
  const int w = 128, h = 96, stepCol = 64;
  const float stepHeight = 5.0f;
  const cv::Mat truth = piecewiseAffine(w, h, stepCol, stepHeight);
  const cv::Mat c(truth.size(), CV_32FC1, cv::Scalar(1.0));
  const cv::Mat u = tgvSolve(truth, c, TgvParams{});
  // Step height as a profilometer evaluates it (ISO 5436-1 style): per row, a line fitted to each side
  // away from the edge zone, both extrapolated to the edge, compared with the same for the truth.
  const auto stepAt = [&](const cv::Mat &m, int i) {
    const auto lineAt = [&](int from, int to, double x) {
      double sx = 0, sy = 0, sxx = 0, sxy = 0;
      const int n = to - from;
      for (int j = from; j < to; ++j) {
        sx += j, sy += m.at<float>(i, j), sxx += double(j) * j, sxy += j * double(m.at<float>(i, j));
      }
      const double slope = (n * sxy - sx * sy) / (n * sxx - sx * sx);
      return (sy - slope * sx) / n + slope * x;
    };
    const double edge = stepCol - 0.5;
    return lineAt(stepCol + 8, stepCol + 40, edge) - lineAt(stepCol - 40, stepCol - 8, edge);
  };
  for (int i = 4; i < h / 2; i += 8)
    EXPECT_NEAR(stepAt(u, i), stepAt(truth, i), 0.02 * stepHeight) << "row " << i;
  // No staircasing: inside the tilted planes the second differences stay tiny.
  double worstCurvature = 0.0;
  for (int i = 8; i < h / 2 - 8; ++i)
    for (int j = 8; j < stepCol - 16; ++j) { // TGV bends u legitimately within ~10 px of the step
      const double d2 = u.at<float>(i, j + 1) - 2.0 * u.at<float>(i, j) + u.at<float>(i, j - 1);
      worstCurvature = std::max(worstCurvature, std::fabs(d2));
    }
  EXPECT_LT(worstCurvature, 1e-3);
}

TEST(Tgv, NoiseIsReduced) {
  const cv::Mat truth = piecewiseAffine(160, 128, 80, 4.0f);
  cv::Mat noise(truth.size(), CV_32FC1);
  cv::RNG rng(7);
  rng.fill(noise, cv::RNG::NORMAL, 0.0, 0.3);
  const cv::Mat f = truth + noise;
  const cv::Mat c(f.size(), CV_32FC1, cv::Scalar(1.0));
  TgvParams params;
  params.lambda = 1.0f;
  const cv::Mat u = tgvSolve(f, c, params);
  const double before = rmse(f, truth);
  const double after = rmse(u, truth);
  EXPECT_GT(before / after, 3.0) << "rmse before " << before << " after " << after;
  std::printf("noise: rmse %.3f -> %.3f (%.1fx)\n", before, after, before / after);
}

// Planes, steps, noise, varying confidence and holes: the kind of map the reconstruction produces.
cv::Mat realisticMap(int w, int h, cv::Mat &c) {
  cv::Mat f = piecewiseAffine(w, h, w / 2 + 7, 3.0f);
  cv::RNG rng(11);
  cv::Mat noise(f.size(), CV_32FC1);
  rng.fill(noise, cv::RNG::NORMAL, 0.0, 0.1);
  f += noise;
  c.create(f.size(), CV_32FC1);
  rng.fill(c, cv::RNG::UNIFORM, 0.2, 1.0);
  for (int k = 0; k < 12; ++k) { // small holes, as shadows and specular spots leave them
    const int ci = rng.uniform(0, h), cj = rng.uniform(0, w), r = rng.uniform(2, 9);
    for (int i = std::max(0, ci - r); i < std::min(h, ci + r); ++i)
      for (int j = std::max(0, cj - r); j < std::min(w, cj + r); ++j)
        f.at<float>(i, j) = kNaN;
  }
  for (int i = 0; i < h; ++i)
    for (int j = 0; j < w; ++j)
      if (rng.uniform(0.0, 1.0) < 0.05)
        c.at<float>(i, j) = 0.0f; // scattered rejected matches
  return f;
}

TEST(Tgv, TiledMatchesWhole) {
  cv::Mat c;
  const cv::Mat f = realisticMap(300, 236, c); // not a multiple of the tile size
  TgvParams params;
  params.tileSize = 96;
  params.halo = 32;
  params.iterations = 300;
  const cv::Mat whole = tgvSolve(f, c, params);
  const cv::Mat tiled = tgvSolveTiled(f, c, params);
  double lo = 0.0, hi = 0.0;
  cv::minMaxLoc(f, &lo, &hi, nullptr, nullptr, f == f); // f == f masks out NaN
  const double diff = maxAbsDiff(whole, tiled);
  EXPECT_LT(diff, 1e-3 * (hi - lo)) << "max |tiled − whole| " << diff << " of range " << hi - lo;
  EXPECT_GT(diff, 0.0) << "tiles must really be solved separately";
  std::printf("tiled vs whole: max |diff| %.3g of range %.3g\n", diff, hi - lo);

  // tgvSolveTile of one tile is exactly that tile of the tiled solution.
  const cv::Rect tile(96, 96, 96, 96);
  const cv::Mat one = tgvSolveTile(f, c, tile, params);
  EXPECT_EQ(maxAbsDiff(one, tiled(tile)), 0.0);
}

TEST(Tgv, AllUnknownGivesFiniteOutput) {
  const cv::Mat f(40, 30, CV_32FC1, cv::Scalar(kNaN));
  const cv::Mat c(f.size(), CV_32FC1, cv::Scalar(1.0));
  const cv::Mat u = tgvSolve(f, c, TgvParams{});
  ASSERT_EQ(u.size(), f.size());
  EXPECT_TRUE(allFinite(u));
  EXPECT_EQ(cv::norm(u, cv::NORM_INF), 0.0);
  EXPECT_TRUE(allFinite(tgvSolveTiled(f, c, TgvParams{})));
  // That start is the solution, so no iteration is run (and the result is what 300 would give).
  TgvSolver solver;
  cv::Mat out;
  EXPECT_EQ(solver.solve(f, c, TgvParams{}, out).iterations, 0);
  // Zero confidence everywhere with finite data is unknown as well.
  EXPECT_EQ(cv::norm(tgvSolve(cv::Mat(8, 8, CV_32FC1, cv::Scalar(3.0)), cv::Mat::zeros(8, 8, CV_32FC1), {}),
                     cv::NORM_INF),
            0.0);
}

TEST(Tgv, BadWeightsCountAsUnknown) {
  cv::Mat f(32, 32, CV_32FC1, cv::Scalar(1.5));
  cv::Mat c(f.size(), CV_32FC1, cv::Scalar(1.0));
  c.at<float>(3, 4) = kNaN;
  c.at<float>(10, 10) = -1.0f;
  c.at<float>(20, 5) = std::numeric_limits<float>::infinity();
  f.at<float>(3, 4) = 100.0f;   // would pull u if its NaN weight counted
  f.at<float>(10, 10) = -50.0f; // likewise for the negative weight
  f.at<float>(7, 7) = std::numeric_limits<float>::infinity();
  const cv::Mat u = tgvSolve(f, c, TgvParams{});
  EXPECT_TRUE(allFinite(u));
  EXPECT_NEAR(u.at<float>(3, 4), 1.5, 1e-3);
  EXPECT_NEAR(u.at<float>(10, 10), 1.5, 1e-3);
  EXPECT_NEAR(u.at<float>(7, 7), 1.5, 1e-3);
}

TEST(Tgv, DegenerateSizes) {
  const cv::Mat empty;
  EXPECT_TRUE(tgvSolve(empty, empty, TgvParams{}).empty());
  EXPECT_TRUE(tgvSolveTiled(empty, empty, TgvParams{}).empty());
  EXPECT_TRUE(tgvSolve(cv::Mat(0, 5, CV_32FC1), cv::Mat(0, 5, CV_32FC1), TgvParams{}).empty());
  for (const cv::Size s : {cv::Size(1, 1), cv::Size(1, 17), cv::Size(23, 1), cv::Size(2, 2)}) {
    cv::Mat f(s, CV_32FC1);
    cv::RNG rng(3);
    rng.fill(f, cv::RNG::UNIFORM, 0.0, 1.0);
    const cv::Mat c(s, CV_32FC1, cv::Scalar(1e7));
    const cv::Mat u = tgvSolve(f, c, TgvParams{});
    ASSERT_EQ(u.size(), s);
    EXPECT_LT(maxAbsDiff(u, f), 1e-3) << s;
  }
  // An empty tile is allowed and yields an empty result.
  const cv::Mat f(10, 10, CV_32FC1, cv::Scalar(1.0));
  EXPECT_TRUE(tgvSolveTile(f, cv::Mat(), cv::Rect(3, 3, 0, 0), TgvParams{}).empty());
}

TEST(Tgv, EmptyConfidenceMeansOneWhereFinite) {
  cv::Mat c;
  const cv::Mat f = realisticMap(64, 48, c);
  const cv::Mat ones(f.size(), CV_32FC1, cv::Scalar(1.0));
  EXPECT_EQ(maxAbsDiff(tgvSolve(f, cv::Mat(), TgvParams{}), tgvSolve(f, ones, TgvParams{})), 0.0);
}

TEST(Tgv, RejectsBadInput) {
  const cv::Mat f(8, 8, CV_32FC1, cv::Scalar(1.0));
  const cv::Mat c(8, 8, CV_32FC1, cv::Scalar(1.0));
  EXPECT_THROW(tgvSolve(f, cv::Mat(7, 8, CV_32FC1), TgvParams{}), std::invalid_argument);
  EXPECT_THROW(tgvSolve(cv::Mat(8, 8, CV_64FC1), cv::Mat(), TgvParams{}), std::invalid_argument);
  EXPECT_THROW(tgvSolveTile(f, c, cv::Rect(4, 4, 8, 8), TgvParams{}), std::invalid_argument);
  TgvParams p;
  p.alpha0 = 0.0f;
  EXPECT_THROW(tgvSolve(f, c, p), std::invalid_argument);
  p = {};
  p.alpha1 = kNaN;
  EXPECT_THROW(tgvSolve(f, c, p), std::invalid_argument);
  p = {};
  p.iterations = -1;
  EXPECT_THROW(tgvSolve(f, c, p), std::invalid_argument);
  p = {};
  p.tileSize = 0;
  EXPECT_THROW(tgvSolveTiled(f, c, p), std::invalid_argument);
}

TEST(Tgv, DeterministicAndReusable) {
  cv::Mat c;
  const cv::Mat f = realisticMap(80, 70, c);
  TgvSolver solver;
  cv::Mat a, b, small;
  solver.solve(f, c, TgvParams{}, a);
  solver.solve(f(cv::Rect(5, 5, 30, 20)), c(cv::Rect(5, 5, 30, 20)), TgvParams{},
               small); // other size between
  solver.solve(f, c, TgvParams{}, b);
  EXPECT_EQ(maxAbsDiff(a, b), 0.0);
  EXPECT_EQ(maxAbsDiff(a, tgvSolve(f, c, TgvParams{})), 0.0);
  EXPECT_EQ(maxAbsDiff(small, tgvSolve(f(cv::Rect(5, 5, 30, 20)), c(cv::Rect(5, 5, 30, 20)), TgvParams{})),
            0.0);
}

// The gap rule: the relative primal–dual gap is never negative, falls as the iterate converges and is
// near 0 at convergence; a tolerance ends the solve early, near the converged result.
TEST(Tgv, GapFallsToZeroAndStopsEarly) {
  cv::Mat c;
  const cv::Mat f = realisticMap(96, 80, c);
  double lo = 0.0, hi = 0.0;
  cv::minMaxLoc(f, &lo, &hi, nullptr, nullptr, f == f);
  TgvSolver solver;
  solver.setSweepBlock(4);
  float last = std::numeric_limits<float>::infinity();
  cv::Mat converged;
  for (const int n : {100, 400, 1000, 4000}) {
    TgvParams p;
    p.iterations = n;
    p.tolerance = 1e-12f; // never reached: the gap after the last block is reported
    const TgvStats st = solver.solve(f, c, p, converged);
    EXPECT_EQ(st.iterations, n);
    EXPECT_GE(st.gap, 0.0f) << n;
    EXPECT_LT(st.gap, last) << n;
    last = st.gap;
  }
  EXPECT_LT(last, 0.01f);

  TgvParams early;
  early.iterations = 4000;
  early.tolerance = 0.05f;
  cv::Mat got;
  const TgvStats st = solver.solve(f, c, early, got);
  EXPECT_GT(st.iterations, 100);
  EXPECT_LT(st.iterations, 1000);
  EXPECT_LE(st.gap, 0.05f);
  EXPECT_LT(maxAbsDiff(got, converged), 0.02 * (hi - lo));
  TgvParams fixed = early;
  fixed.tolerance = 0.0f;
  fixed.iterations = st.iterations;
  cv::Mat same;
  EXPECT_EQ(solver.solve(f, c, fixed, same).gap, 0.0f); // not computed without a tolerance
  EXPECT_EQ(maxAbsDiff(same, got), 0.0);                 // the check does not change the iterate
}

// The blocked, chunked sweep (several iterations per pass over memory, rows in column chunks) against
// the plain one-whole-row-sweep-per-iteration reference, on random data with holes, for block sizes that
// do and do not divide the iteration count, maps shorter than a block and chunk boundaries (default
// chunk 256, and chunks of 1 and 7 columns).
TEST(Tgv, BlockedSweepMatchesReference) {
  cv::RNG rng(23);
  for (const cv::Size s : {cv::Size(67, 45), cv::Size(40, 5), cv::Size(1, 9), cv::Size(300, 19)}) {
    cv::Mat f(s, CV_32FC1), c(s, CV_32FC1);
    rng.fill(f, cv::RNG::UNIFORM, -3.0, 3.0);
    rng.fill(c, cv::RNG::UNIFORM, 0.0, 1.0);
    for (int i = 0; i < s.height; ++i)
      for (int j = 0; j < s.width; ++j)
        if (rng.uniform(0.0, 1.0) < 0.15)
          f.at<float>(i, j) = kNaN;
    TgvParams params;
    params.iterations = 37;
    TgvSolver reference;
    reference.setSweepBlock(1);
    reference.setSweepChunk(s.width);
    cv::Mat want;
    ASSERT_EQ(reference.solve(f, c, params, want).iterations, 37);
    for (const int block : {1, 2, 5, 16, 0})
      for (const int chunk : {0, 1, 7}) {
        TgvSolver blocked;
        blocked.setSweepBlock(block);
        blocked.setSweepChunk(chunk);
        cv::Mat got;
        EXPECT_EQ(blocked.solve(f, c, params, got).iterations, 37);
        EXPECT_LE(maxAbsDiff(got, want), 1e-5 * cv::norm(want, cv::NORM_INF))
            << s << " block " << block << " chunk " << chunk;
      }
    // The solution really moved from the start in 37 iterations (the comparison is not vacuous).
    params.iterations = 0;
    cv::Mat start;
    reference.solve(f, c, params, start);
    EXPECT_GT(maxAbsDiff(start, want), 1e-3) << s;
  }
}

TEST(Tgv, BackendByName) {
  cv::Mat c;
  const cv::Mat f = realisticMap(40, 30, c);
  const std::unique_ptr<TgvBackend> cpu = makeTgvBackend("cpu");
  ASSERT_NE(cpu, nullptr);
  EXPECT_STREQ(cpu->name(), "cpu");
  cv::Mat out;
  cpu->solve(f, c, TgvParams{}, out);
  EXPECT_EQ(maxAbsDiff(out, tgvSolve(f, c, TgvParams{})), 0.0);
  try {
    makeTgvBackend("cuda");
    ADD_FAILURE() << "an unknown backend must be refused";
  } catch (const std::invalid_argument &e) {
    EXPECT_NE(std::string(e.what()).find("cuda"), std::string::npos) << e.what();
  }
}

} // namespace
} // namespace ici

namespace ici {
namespace {

// A textureless curved patch: stereo gives the heights only in a frame around it, the normals give the
// gradient in the hole. Plain TGV² bridges the hole with the smoothest surface its border allows; with
// the normal term the hole takes the shape the gradient integrates to.
TEST(TgvNormalTerm, TheShapeInAHoleFollowsTheNormals) {
  constexpr int kSide = 64, kHole0 = 12, kHole1 = 52;
  // A tilted, curved plate with a bump in the middle that the frame of data does not see.
  auto height = [](double x, double y) {
    const double r2 = (x - 32.0) * (x - 32.0) + (y - 30.0) * (y - 30.0);
    return 0.03 * x + 0.004 * (y - 32.0) * (y - 32.0) + 1.5 * std::exp(-r2 / (2.0 * 36.0));
  };
  cv::Mat truth(kSide, kSide, CV_32FC1), f(kSide, kSide, CV_32FC1), c(kSide, kSide, CV_32FC1);
  TgvGuide guide{cv::Mat(kSide, kSide, CV_32FC1), cv::Mat(kSide, kSide, CV_32FC1), cv::Mat(kSide, kSide, CV_32FC1)};
  cv::Mat hole = cv::Mat::zeros(kSide, kSide, CV_8U);
  for (int i = 0; i < kSide; ++i)
    for (int j = 0; j < kSide; ++j) {
      truth.at<float>(i, j) = static_cast<float>(height(j, i));
      const bool inHole = i >= kHole0 && i < kHole1 && j >= kHole0 && j < kHole1;
      hole.at<uchar>(i, j) = inHole ? 255 : 0;
      f.at<float>(i, j) = inHole ? kNaN : truth.at<float>(i, j);
      c.at<float>(i, j) = inHole ? 0.0f : 1.0f;
      // w1 at (i, j) stands for u(i, j+1) − u(i, j), w2 for u(i+1, j) − u(i, j).
      guide.gx.at<float>(i, j) = static_cast<float>(height(j + 1, i) - height(j, i));
      guide.gy.at<float>(i, j) = static_cast<float>(height(j, i + 1) - height(j, i));
      guide.weight.at<float>(i, j) = inHole ? 1.0f : 0.0f;
    }
  TgvParams params;
  params.iterations = 600;
  const cv::Mat plain = tgvSolve(f, c, params);
  params.normalWeight = 100.0f;
  const cv::Mat guided = tgvSolve(f, c, guide, params);
  const double plainError = rmse(plain, truth, hole), guidedError = rmse(guided, truth, hole);
  std::printf("hole rmse: plain TGV %.4f, with the normal term %.4f (height range %.2f)\n", plainError, guidedError,
              cv::norm(truth, cv::NORM_INF));
  EXPECT_GT(plainError, 0.2);
  EXPECT_LT(guidedError, 0.1 * plainError);
  // A zero weight (or β = 0) is the plain solver, bit for bit.
  params.normalWeight = 0.0f;
  EXPECT_EQ(maxAbsDiff(tgvSolve(f, c, guide, params), tgvSolve(f, c, params)), 0.0);
}

TEST(TgvNormalTerm, RejectsAMismatchedGuide) {
  const cv::Mat f(8, 8, CV_32FC1, cv::Scalar(1.0)), c(8, 8, CV_32FC1, cv::Scalar(1.0));
  TgvParams params;
  params.normalWeight = 1.0f;
  const TgvGuide small{cv::Mat(7, 8, CV_32FC1), cv::Mat(7, 8, CV_32FC1), cv::Mat(7, 8, CV_32FC1)};
  EXPECT_THROW(tgvSolve(f, c, small, params), std::invalid_argument);
  const TgvGuide wrongType{cv::Mat(8, 8, CV_64FC1), cv::Mat(8, 8, CV_32FC1), cv::Mat(8, 8, CV_32FC1)};
  EXPECT_THROW(tgvSolve(f, c, wrongType, params), std::invalid_argument);
  params.normalWeight = -1.0f;
  EXPECT_THROW(tgvSolve(f, c, params), std::invalid_argument);
}

// The start's certainty (TgvGuide::start) changes where the iterations begin, not the problem: a flat map
// with scattered weak spikes, started with the spikes ignored, is flat after few iterations where the start
// from every datum at its value still shows them; both reach the same solution; all ones is the default.
TEST(TgvStart, IgnoringWeakDataInTheStartReachesTheSameSolutionSooner) {
  const int w = 96, h = 80;
  cv::Mat f(h, w, CV_32FC1, cv::Scalar(0.0)), c(h, w, CV_32FC1, cv::Scalar(1.0));
  TgvGuide ignoreWeak;
  ignoreWeak.start = cv::Mat(h, w, CV_32FC1, cv::Scalar(1.0));
  cv::RNG rng(3);
  for (int i = 0; i < h; ++i)
    for (int j = 0; j < w; ++j) {
      if (j < 24) continue; // columns [0, 24): the measured plane at 0
      if (rng.uniform(0.0, 1.0) < 0.7) {
        f.at<float>(i, j) = static_cast<float>(rng.uniform(-5.0, 5.0));
        c.at<float>(i, j) = 0.002f;
        ignoreWeak.start.at<float>(i, j) = 0.0f;
      } else {
        f.at<float>(i, j) = kNaN;
        c.at<float>(i, j) = 0.0f;
      }
    }
  const cv::Rect plate(30, 10, 40, 60);
  TgvParams params;
  params.iterations = 30;
  const double fromAll = cv::norm(tgvSolve(f, c, params)(plate), cv::NORM_INF);
  const double fromPlane = cv::norm(tgvSolve(f, c, ignoreWeak, params)(plate), cv::NORM_INF);
  EXPECT_GT(fromAll, 0.5) << "30 iterations from the spikes' values leave them";
  EXPECT_LT(fromPlane, 0.25 * fromAll);
  TgvGuide ones;
  ones.start = cv::Mat(h, w, CV_32FC1, cv::Scalar(1.0));
  EXPECT_EQ(maxAbsDiff(tgvSolve(f, c, ones, params), tgvSolve(f, c, params)), 0.0) << "all ones is the default";
  params.iterations = 20000;
  EXPECT_LT(maxAbsDiff(tgvSolve(f, c, ignoreWeak, params), tgvSolve(f, c, params)), 0.02) << "the same problem";
  TgvGuide small;
  small.start = cv::Mat(h - 1, w, CV_32FC1, cv::Scalar(1.0));
  EXPECT_THROW(tgvSolve(f, c, small, params), std::invalid_argument);
}

} // namespace
} // namespace ici
