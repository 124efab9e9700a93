#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <cstdlib>
#include <cstring>
#include <limits>
#include <random>
#include <tuple>
#include <utility>

#include "core/matcher.h"
#include "core/matcher_kernels.h"
#include "tests/support/wave_texture.h"

namespace {

using Texture = ici::test::WaveTexture;

cv::Mat render(const Texture &t, int rows, int cols, double dv, double noise, unsigned seed) {
  cv::Mat m(rows, cols, CV_32F);
  std::mt19937 rng(seed);
  std::normal_distribution<float> n(0.0f, static_cast<float>(noise));
  for (int v = 0; v < rows; ++v) {
    for (int u = 0; u < cols; ++u) m.at<float>(v, u) = static_cast<float>(t.at(u, v - dv)) + n(rng);
  }
  return m;
}

struct Stats {
  double medianAbsErr, meanConf;
};

Stats run(double shift, double d, double noise, int lo, int hi) {
  Texture tex(7);
  const int rows = 120, cols = 96;
  cv::Mat ref = render(tex, rows, cols, 0.0, noise, 1);
  cv::Mat tgt = render(tex, rows, cols, shift + d, noise, 2);
  cv::Mat grad;
  ici::gradientV(ref, grad);
  ici::MatchParams params;
  ici::PairMatcher matcher(params);
  ici::PairEstimate est;
  matcher.match(ref, grad, tgt, shift, cv::Mat(), lo, hi, est);
  std::vector<double> err;
  double conf = 0;
  int n = 0;
  for (int v = 10; v < rows - static_cast<int>(shift) - 12; ++v) {
    for (int u = 10; u < cols - 10; ++u) {
      err.push_back(std::abs(est.disparity.at<float>(v, u) - d));
      conf += est.confidence.at<float>(v, u);
      ++n;
    }
  }
  std::nth_element(err.begin(), err.begin() + static_cast<std::ptrdiff_t>(err.size() / 2), err.end());
  return {err[err.size() / 2], conf / n};
}

} // namespace

// Sub-pixel accuracy of a few hundredths of a pixel at every fractional position, where a parabola fit
// on integer costs alone shows pixel locking of about a tenth.
TEST(Matcher, SubPixelAccuracyAcrossFractions) {
  for (double d : {-1.5, -0.37, 0.0, 0.25, 0.5, 0.73, 1.9}) {
    const Stats s = run(9.3, d, std::getenv("NZ") ? std::atof(std::getenv("NZ")) : 0.004, -3, 3);
    EXPECT_LT(s.medianAbsErr, 0.03) << "d=" << d;
    if (std::getenv("NZ")) std::printf("d=%.2f err=%.4f conf=%.3f\n", d, s.medianAbsErr, s.meanConf);
    EXPECT_GT(s.meanConf, 0.5) << "d=" << d;
  }
}

TEST(Matcher, ConfidenceDropsWithoutTexture) {
  const int rows = 80, cols = 64;
  cv::Mat flat(rows, cols, CV_32F, cv::Scalar(0.5));
  cv::Mat noise(rows, cols, CV_32F);
  cv::randn(noise, 0, 0.004);
  cv::Mat ref = flat + noise;
  cv::randn(noise, 0, 0.004);
  cv::Mat tgt = flat + noise;
  cv::Mat grad;
  ici::gradientV(ref, grad);
  ici::PairMatcher matcher(ici::MatchParams{});
  ici::PairEstimate est;
  matcher.match(ref, grad, tgt, 5.0, cv::Mat(), -3, 3, est);
  const double textured = run(5.0, 0.3, 0.004, -3, 3).meanConf;
  EXPECT_LT(cv::mean(est.confidence)[0], 0.5 * textured);
}

TEST(Matcher, PredictionCentresTheSearch) {
  // With a prediction 6 px off the truth a ±2 search finds it only relative to the prediction.
  Texture tex(3);
  const int rows = 100, cols = 64;
  const double shift = 20.0, d = 6.2;
  cv::Mat ref = render(tex, rows, cols, 0.0, 0.002, 1);
  cv::Mat tgt = render(tex, rows, cols, shift + d, 0.002, 2);
  cv::Mat grad;
  ici::gradientV(ref, grad);
  ici::PairMatcher matcher(ici::MatchParams{});
  ici::PairEstimate est;
  cv::Mat pred(rows, cols, CV_32F, cv::Scalar(6.0));
  matcher.match(ref, grad, tgt, shift, pred, -2, 2, est);
  EXPECT_NEAR(est.disparity.at<float>(40, 32), d, 0.03);
}

TEST(Matcher, AZeroPredictionGivesTheSameResultBitForBit) {
  // Without a prediction the integer search treats target rows outside the frame as whole rows (one
  // valid fraction per row); with a prediction of 0 it takes the per-pixel path. Both must agree to
  // the bit, at every pixel, near the borders included.
  Texture tex(5);
  const int rows = 90, cols = 70;
  const double shift = 7.6;
  const cv::Mat ref = render(tex, rows, cols, 0.0, 0.003, 1);
  const cv::Mat tgt = render(tex, rows, cols, shift + 1.3, 0.003, 2);
  cv::Mat grad;
  ici::gradientV(ref, grad);
  ici::PairMatcher plain(ici::MatchParams{}), predicted(ici::MatchParams{});
  ici::PairEstimate a, b;
  plain.match(ref, grad, tgt, shift, cv::Mat(), -8, 7, a);
  predicted.match(ref, grad, tgt, shift, cv::Mat(rows, cols, CV_32F, cv::Scalar(0.0)), -8, 7, b);
  for (const auto &[x, y] : {std::pair{&a.disparity, &b.disparity}, std::pair{&a.confidence, &b.confidence},
                             std::pair{&a.sigmaPx, &b.sigmaPx}}) {
    ASSERT_EQ(x->size(), y->size());
    EXPECT_EQ(std::memcmp(x->data, y->data, x->total() * x->elemSize()), 0);
  }
  EXPECT_EQ(plain.lastNoiseSigma(), predicted.lastNoiseSigma());
  // And the borders were really in play: rows near the bottom have no partner for some offsets.
  int invalid = 0;
  for (int v = 0; v < rows; ++v) invalid += std::isnan(a.disparity.at<float>(v, 35)) ? 1 : 0;
  EXPECT_GT(invalid, 0);
}

TEST(Matcher, TheStreamedSearchEqualsTheCostVolume) {
  // The integer search streams rows through rings (the default) or keeps every cost image (the
  // reference); both must give the same result to the bit. Cases: rows of the target outside the frame
  // (large shifts, both signs), a per-pixel prediction that pushes some pixels out, non-finite target
  // pixels, even and odd shiftable spans, no shiftable windows, an image barely tall enough to stream (the
  // fallback to the reference below 2·(largest half window) + 3 rows), and a window too large for 16-bit sums.
  // The streamed search in row bands (setSearchBands) gives the same bits too: 2 or 3 bands where the
  // image has the rows for them, their seams inside the window sums' and the minimum's reach.
  struct Case {
    int rows, cols;
    double shift;
    int lo, hi;
    std::vector<int> windows;
    bool shiftable;
    int prediction; // 0: none, 1: zero, 2: a ramp of ±4 px
    bool nanTarget;
  };
  const std::vector<Case> cases = {
      {90, 70, 7.6, -8, 7, {3, 5, 9}, true, 0, false},   {120, 53, -5.2, -3, 3, {3, 5, 9}, true, 0, false},
      {64, 48, 0.4, -3, 3, {7}, true, 2, false},         {64, 48, 2.1, -2, 2, {3, 5, 9}, true, 2, true},
      {40, 33, 3.3, -4, 4, {11, 5}, true, 1, false},     {80, 61, 1.7, -3, 3, {3, 5, 9}, false, 0, true},
      {21, 30, 1.2, -2, 2, {3, 5, 9}, true, 0, false},   {300, 40, 12.5, -6, 6, {3, 5, 9}, true, 2, false},
      {70, 45, -3.0, -3, 3, {15, 3}, true, 2, true}, // 32-bit window sums; a whole-pixel shift
  };
  for (size_t n = 0; n < cases.size(); ++n) {
    const Case &k = cases[n];
    Texture tex(11 + static_cast<unsigned>(n));
    const cv::Mat ref = render(tex, k.rows, k.cols, 0.0, 0.003, 1);
    cv::Mat tgt = render(tex, k.rows, k.cols, k.shift + 0.8, 0.003, 2);
    if (k.nanTarget) {
      for (int i = 0; i < 12; ++i) tgt.at<float>((i * 37) % k.rows, (i * 19) % k.cols) = NAN;
    }
    cv::Mat pred;
    if (k.prediction == 1) pred = cv::Mat(k.rows, k.cols, CV_32F, cv::Scalar(0.0));
    if (k.prediction == 2) {
      pred.create(k.rows, k.cols, CV_32F);
      for (int v = 0; v < k.rows; ++v)
        for (int u = 0; u < k.cols; ++u) pred.at<float>(v, u) = -4.0f + 8.0f * static_cast<float>(u) / k.cols;
    }
    cv::Mat grad;
    ici::gradientV(ref, grad);
    ici::MatchParams params;
    params.windows = k.windows;
    params.shiftableWindows = k.shiftable;
    ici::PairMatcher streamed(params), volume(params), banded(params);
    volume.useCostVolume(true);
    banded.setSearchBands(3);
    ici::PairEstimate a, b, c;
    // Twice each, so that reused rings and buffers are covered too.
    for (int repeat = 0; repeat < 2; ++repeat) {
      streamed.match(ref, grad, tgt, k.shift, pred, k.lo, k.hi, a);
      volume.match(ref, grad, tgt, k.shift, pred, k.lo, k.hi, b);
      banded.match(ref, grad, tgt, k.shift, pred, k.lo, k.hi, c);
      for (const auto &[x, y, z] : {std::tuple{&a.disparity, &b.disparity, &c.disparity},
                                    std::tuple{&a.confidence, &b.confidence, &c.confidence},
                                    std::tuple{&a.sigmaPx, &b.sigmaPx, &c.sigmaPx}}) {
        ASSERT_EQ(x->size(), y->size()) << "case " << n;
        ASSERT_EQ(z->size(), y->size()) << "case " << n;
        EXPECT_EQ(std::memcmp(x->data, y->data, x->total() * x->elemSize()), 0) << "case " << n;
        EXPECT_EQ(std::memcmp(z->data, y->data, z->total() * z->elemSize()), 0) << "case " << n << " in bands";
      }
      EXPECT_EQ(streamed.lastNoiseSigma(), volume.lastNoiseSigma()) << "case " << n;
      EXPECT_EQ(banded.lastNoiseSigma(), volume.lastNoiseSigma()) << "case " << n << " in bands";
    }
    // Without a prediction, the search skips the per-pixel masks of values where every row is whole
    // and writes them only when some row is not. A prediction of 0 everywhere asks for the same search
    // through the path that always writes them: the bits must agree.
    if (k.prediction == 0) {
      ici::PairMatcher zeroPred(params);
      ici::PairEstimate d;
      zeroPred.match(ref, grad, tgt, k.shift, cv::Mat(k.rows, k.cols, CV_32F, cv::Scalar(0.0)), k.lo, k.hi, d);
      for (const auto &[x, y] : {std::pair{&a.disparity, &d.disparity}, std::pair{&a.confidence, &d.confidence}}) {
        ASSERT_EQ(x->size(), y->size()) << "case " << n;
        EXPECT_EQ(std::memcmp(x->data, y->data, x->total() * x->elemSize()), 0) << "case " << n << " with prediction 0";
      }
    }
  }
}

// The gathered difference row (the cascade's integer search reads each pixel's partner row from its
// prediction) takes runs of one to three predictions as vectors and gathers the rest: every kind of run,
// rows outside the target and missing pixels give what one pixel at a time gives.
TEST(MatcherKernels, GatheredDifferencesEqualOnePixelAtATime) {
  namespace k = ici::matcher_kernels;
  const int rows = 12, cols = 16 * 9 + 5, cap = 3000;
  std::mt19937 rng(5);
  std::uniform_int_distribution<int> grey(0, 4095), coin(0, 15);
  std::vector<uint16_t> a(cols), tq(static_cast<size_t>(rows * cols));
  std::vector<uint8_t> aok(cols), tok(tq.size());
  for (auto &x : a) x = static_cast<uint16_t>(grey(rng));
  for (auto &x : tq) x = static_cast<uint16_t>(grey(rng));
  for (auto &x : aok) x = coin(rng) != 0;
  for (auto &x : tok) x = coin(rng) != 0;
  // Runs of 16: one prediction, two, three, four, a row above the target, one below, a spread, noise.
  std::vector<int32_t> pq(cols);
  const int spreads[] = {0, 1, 2, 3, 0, 0, 7, 1, 2};
  const int starts[] = {2, 4, 1, 3, -9, 9, 0, 5, 6};
  for (int u = 0; u < cols; ++u) {
    const int run = std::min(u / 16, 8);
    pq[static_cast<size_t>(u)] = starts[run] + (spreads[run] == 0 ? 0 : static_cast<int>(rng() % (spreads[run] + 1)));
  }
  for (const int base : {0, 2, -3}) {
    std::vector<uint16_t> d(cols, 7);
    std::vector<uint8_t> ok(cols, 7);
    const auto missing = k::diffRowGather(a.data(), aok.data(), tq.data(), tok.data(), cols, pq.data(), base, rows - 1,
                                          d.data(), ok.data(), cols, cap);
    int found = 0;
    for (int u = 0; u < cols; ++u) {
      const int j = base + pq[static_cast<size_t>(u)];
      const bool in = j >= 0 && j < rows;
      const size_t at = static_cast<size_t>(in ? j : 0) * cols + static_cast<size_t>(u);
      const bool valid = in && aok[static_cast<size_t>(u)] && tok[at];
      const int want = valid ? std::min(std::abs(a[static_cast<size_t>(u)] - tq[at]), cap) : 0;
      EXPECT_EQ(d[static_cast<size_t>(u)], want) << "base " << base << ", column " << u;
      EXPECT_EQ(ok[static_cast<size_t>(u)], valid ? 1 : 0) << "base " << base << ", column " << u;
      found += valid;
    }
    EXPECT_EQ(missing, found == cols ? k::kNoneMissing : found == 0 ? k::kAllMissing : k::kSomeMissing);
  }
}

// The refinement's warp reads a block of 16 columns whose taps start on one row as 8 row vectors, with
// each lane's weights transposed into place; any other block gathers every tap. Both give the same bits:
// the same 16 columns warped once as a block on one row, and once with a 17th disparity in the block that
// sends it down the gathered path (its other 15 columns unchanged), at many fractions.
TEST(MatcherKernels, WarpedBlocksEqualGatheredColumns) {
  namespace k = ici::matcher_kernels;
  const int rows = 40, cols = 16 * 6;
  std::mt19937 rng(11);
  std::uniform_real_distribution<float> grey(0.0f, 1.0f), frac(0.0f, 0.999f);
  std::vector<float> src(static_cast<size_t>(rows * cols));
  for (auto &x : src) x = grey(rng);
  for (const float vShift : {12.0f, 17.25f, 20.5f}) {
    std::vector<float> d(cols), moved(cols);
    for (int u = 0; u < cols; ++u) d[static_cast<size_t>(u)] = frac(rng); // one integer row per block
    moved = d;
    for (int b = 0; b < cols / 16; ++b) moved[static_cast<size_t>(b * 16 + b % 16)] += 3.0f;
    std::vector<float> block(cols), gathered(cols);
    k::warpRow(src.data(), cols, rows, cols, vShift, d.data(), block.data());
    k::warpRow(src.data(), cols, rows, cols, vShift, moved.data(), gathered.data());
    int compared = 0;
    for (int u = 0; u < cols; ++u) {
      if (moved[static_cast<size_t>(u)] != d[static_cast<size_t>(u)]) continue;
      uint32_t x, y;
      std::memcpy(&x, &block[static_cast<size_t>(u)], sizeof x);
      std::memcpy(&y, &gathered[static_cast<size_t>(u)], sizeof y);
      EXPECT_EQ(x, y) << "shift " << vShift << ", column " << u;
      ++compared;
    }
    EXPECT_EQ(compared, cols - cols / 16);
    // And the value itself: on a ramp, within Lanczos-4's own error (about 0.015 row; a tap on the wrong row is
    // a whole row off).
    std::vector<float> ramp(static_cast<size_t>(rows * cols));
    for (int v = 0; v < rows; ++v)
      for (int u = 0; u < cols; ++u) ramp[static_cast<size_t>(v * cols + u)] = static_cast<float>(v);
    k::warpRow(ramp.data(), cols, rows, cols, vShift, d.data(), block.data());
    for (int u = 0; u < cols; ++u)
      EXPECT_NEAR(block[static_cast<size_t>(u)], vShift + d[static_cast<size_t>(u)], 0.02) << "column " << u;
  }
}

// The noise estimate's median selection gives exactly what std::nth_element gives: on spreads of a few
// octaves, on many equal values (all in one bucket), with zeros, subnormals and the largest floats, and
// for every rank of a short sample.
TEST(MatcherKernels, KthSmallestEqualsNthElement) {
  namespace k = ici::matcher_kernels;
  std::mt19937 rng(11);
  std::vector<uint32_t> hist;
  std::vector<float> bucket;
  auto expectSame = [&](std::vector<float> v, size_t rank, const char *what) {
    std::vector<float> sorted = v;
    std::nth_element(sorted.begin(), sorted.begin() + static_cast<std::ptrdiff_t>(rank), sorted.end());
    EXPECT_EQ(k::kthSmallest(v, rank, hist, bucket), sorted[rank]) << what << ", rank " << rank;
  };
  std::lognormal_distribution<float> spread(-4.0f, 1.5f);
  std::vector<float> v(20001);
  for (auto &x : v) x = spread(rng);
  for (const size_t rank : {size_t{0}, size_t{1}, size_t{10000}, size_t{19999}, size_t{20000}})
    expectSame(v, rank, "log-normal");
  std::vector<float> ties(5000, 0.25f);
  for (size_t i = 0; i < ties.size(); i += 3) ties[i] = std::nextafter(0.25f, 1.0f);
  expectSame(ties, 2500, "ties in one bucket");
  std::vector<float> odd = {
      0.0f, std::numeric_limits<float>::denorm_min(), 1e-40f, 0.0f, std::numeric_limits<float>::max(), 3.0f, 1e30f};
  for (size_t rank = 0; rank < odd.size(); ++rank) expectSame(odd, rank, "zeros, subnormals, extremes");
  expectSame({0.5f}, 0, "one value");
}
