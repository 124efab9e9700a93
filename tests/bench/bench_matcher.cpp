// Integer-search throughput of ici::PairMatcher::match against cv::StereoBM (OpenCV calib3d: SAD block
// matching with a Sobel prefilter, the usual baseline) on the same pair of frames, in pixel·disparities
// per second. Both are timed inside one benchmark, so the counter `ratio` (ours / StereoBM throughput;
// > 1: ours is faster) is not skewed by a busy machine between two benchmarks.
//   build/bin/bench_matcher [--benchmark_filter=...]
//
// The pair: a band-limited random texture (640x480, CV_32F in [0, 1] for ours, the same ×255 as CV_8U for
// StereoBM) and a target that is the reference moved by kTrueShiftPx along v (rows). StereoBM searches
// along x, so it gets both frames transposed (our v becomes its x); transposing is done once, outside the
// timing, as is ∂ref/∂v (a per-reference cost the reconstruction pays once for many pairs).
// Both search the same 16 integer disparities 0..15 over the same pixel count. Ours also refines to
// sub-pixel (Lucas–Kanade, refineIterations at its default) and computes confidence and σ, which
// StereoBM does not: the ratio charges ours for that extra work.

#include "core/matcher.h"
#include "core/recon_params.h"

#include <benchmark/benchmark.h>
#include <opencv2/calib3d.hpp>
#include <opencv2/core.hpp>
#include <opencv2/imgproc.hpp>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <limits>
#include <vector>

namespace {

constexpr int kCols = 640; // u
constexpr int kRows = 480; // v, the matching axis
constexpr int kDisparities = 16;
constexpr int kBlockSide = 9;
// Known transport shift handed to our matcher; with offsets −8..7 it searches absolute disparities
// 0..15, the same as StereoBM with minDisparity 0 and numDisparities 16.
constexpr int kShiftPx = kDisparities / 2;
constexpr int kLo = -kShiftPx;
constexpr int kHi = kDisparities - 1 - kShiftPx;
constexpr double kTrueShiftPx = 5.3; // px along v, target row = reference row + kTrueShiftPx

struct Pair {
  cv::Mat ref, tgt, refGradV; // CV_32F, [0, 1], kRows x kCols
  cv::Mat bmLeft, bmRight;    // CV_8U, transposed: kCols x kRows, matching along x
  Pair() {
    // White noise blurred with σ = 1.5 px: band-limited, so a sub-pixel shift by interpolation is exact
    // to well below the matchers' resolution.
    cv::Mat noise(kRows, kCols, CV_32F);
    cv::RNG rng(7);
    rng.fill(noise, cv::RNG::NORMAL, 0.0, 1.0);
    cv::GaussianBlur(noise, ref, cv::Size(0, 0), 1.5, 1.5, cv::BORDER_REFLECT);
    cv::normalize(ref, ref, 0.05, 0.95, cv::NORM_MINMAX);
    // tgt(v + s, u) = ref(v, u): sample ref at v − s.
    const cv::Mat move = (cv::Mat_<double>(2, 3) << 1, 0, 0, 0, 1, kTrueShiftPx);
    cv::warpAffine(ref, tgt, move, ref.size(), cv::INTER_LANCZOS4, cv::BORDER_REFLECT);
    ici::gradientV(ref, refGradV);
    cv::Mat ref8, tgt8;
    ref.convertTo(ref8, CV_8U, 255.0);
    tgt.convertTo(tgt8, CV_8U, 255.0);
    // StereoBM: left(x) = right(x − d) for disparity d ≥ 0, so the target (moved by +s) is the left image.
    cv::transpose(tgt8, bmLeft);
    cv::transpose(ref8, bmRight);
  }
};

const Pair &pair() {
  static const Pair p;
  return p;
}

double secondsOf(const auto &fn) {
  const auto t0 = std::chrono::steady_clock::now();
  fn();
  return std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
}

// Median |estimate − truth| (px) over the interior, where both matchers have full windows and the
// whole search range inside the frame: a sanity check that both solved the pair, not a comparison of
// accuracy (StereoBM's sub-pixel step is 1/16 px by construction).
constexpr int kMargin = kDisparities + kBlockSide;
double medianErrorPx(const cv::Mat &disparity, double truthPx) {
  std::vector<float> e;
  for (int i = kMargin; i < disparity.rows - kMargin; ++i)
    for (int j = kMargin; j < disparity.cols - kMargin; ++j) {
      const float d = disparity.at<float>(i, j);
      if (std::isfinite(d)) e.push_back(std::abs(d - static_cast<float>(truthPx)));
    }
  if (e.empty()) return -1.0; // nothing valid: reported, so a broken matcher shows up in the table
  auto mid = e.begin() + static_cast<std::ptrdiff_t>(e.size() / 2);
  std::nth_element(e.begin(), mid, e.end());
  return *mid;
}

// Times `ours` (one call on the pair) against StereoBM on the same frames, alternately in one loop, with
// cv::setNumThreads(threads) for both, and sets the counters; `disparity` gives ours' residual d after
// the last call (target row = v + shift + d).
template <class Ours, class Disparity>
void againstStereoBm(benchmark::State &state, int threads, Ours &&ours, Disparity &&disparity) {
  const int threadsBefore = cv::getNumThreads();
  cv::setNumThreads(threads);
  const cv::Ptr<cv::StereoBM> bm = cv::StereoBM::create(kDisparities, kBlockSide);
  cv::Mat bmDisp; // CV_16S, disparity · 16

  const Pair &p = pair();
  // One untimed call each, so scratch allocation is not charged to either side.
  ours();
  bm->compute(p.bmLeft, p.bmRight, bmDisp);

  double oursSeconds = 0.0, bmSeconds = 0.0;
  for (auto _ : state) {
    oursSeconds += secondsOf(ours);
    bmSeconds += secondsOf([&] { bm->compute(p.bmLeft, p.bmRight, bmDisp); });
    benchmark::DoNotOptimize(disparity().data);
    benchmark::DoNotOptimize(bmDisp.data);
  }
  cv::setNumThreads(threadsBefore);

  const double pxDisp = static_cast<double>(state.iterations()) * kRows * kCols * kDisparities;
  state.counters["ours_pxdisp_per_s"] = pxDisp / oursSeconds;
  state.counters["bm_pxdisp_per_s"] = pxDisp / bmSeconds;
  state.counters["ratio"] = bmSeconds / oursSeconds;
  state.counters["ours_ms"] = 1e3 * oursSeconds / static_cast<double>(state.iterations());
  state.counters["bm_ms"] = 1e3 * bmSeconds / static_cast<double>(state.iterations());

  // Ours reports the residual d; StereoBM the whole disparity, ×16, and a negative value where invalid.
  cv::Mat bmFloat;
  bmDisp.convertTo(bmFloat, CV_32F, 1.0 / 16.0);
  bmFloat.setTo(std::numeric_limits<float>::quiet_NaN(), bmDisp < 0);
  state.counters["ours_err_px"] = medianErrorPx(disparity(), kTrueShiftPx - kShiftPx);
  state.counters["bm_err_px"] = medianErrorPx(bmFloat, kTrueShiftPx);
}

// Args: {windows, threads, refine}. windows = 1: one 9x9 window (the like-for-like case); windows = 3:
// our default MatchParams{}.windows (3, 5, 9: three cost channels, each refined). threads:
// cv::setNumThreads for the whole run; StereoBM parallelises over horizontal stripes (at this size only
// its prefilter: OpenCV sizes its stripes to ~8 M pixel·disparities), ours runs its integer search in
// that many row bands side by side (PairMatcher::setSearchBands) and the rest inside OpenCV primitives.
// refine: MatchParams::refineIterations (the default unless stated).
void matcherVsStereoBm(benchmark::State &state) {
  const int windows = static_cast<int>(state.range(0));
  ici::MatchParams params;
  if (windows == 1) params.windows = {kBlockSide};
  params.refineIterations = static_cast<int>(state.range(2));
  ici::PairMatcher matcher(params);
  matcher.setSearchBands(static_cast<int>(state.range(1)));
  ici::PairEstimate est;
  const Pair &p = pair();
  againstStereoBm(
      state, static_cast<int>(state.range(1)),
      [&] { matcher.match(p.ref, p.refGradV, p.tgt, kShiftPx, cv::Mat(), kLo, kHi, est); },
      [&]() -> const cv::Mat & { return est.disparity; });
  state.SetLabel(windows == 1 ? "ours: 1 window 9x9" : "ours: default windows 3,5,9");
}

// The integer search alone (PairMatcher::search: window SAD costs, best offset, parabola, distinctiveness),
// which is what StereoBM computes; match() adds the Lucas–Kanade refinement and the confidence model,
// whose cost is per pixel, not per disparity. Args: {windows, threads} as above. The error is that of
// the 9×9 channel (the last of the defaults).
void searchVsStereoBm(benchmark::State &state) {
  const int windows = static_cast<int>(state.range(0));
  ici::MatchParams params;
  if (windows == 1) params.windows = {kBlockSide};
  ici::PairMatcher matcher(params);
  matcher.setSearchBands(static_cast<int>(state.range(1)));
  const int last = static_cast<int>(params.windows.size()) - 1;
  const Pair &p = pair();
  againstStereoBm(
      state, static_cast<int>(state.range(1)), [&] { matcher.search(p.ref, p.tgt, kShiftPx, cv::Mat(), kLo, kHi); },
      [&]() -> const cv::Mat & { return matcher.searchDisparity(last); });
  state.SetLabel(windows == 1 ? "ours: search only, 1 window 9x9" : "ours: search only, default windows 3,5,9");
}

const int kDefaultRefine = ici::MatchParams{}.refineIterations;

} // namespace

BENCHMARK(matcherVsStereoBm)
    ->ArgNames({"windows", "threads", "refine"})
    ->Args({1, 1, kDefaultRefine})
    ->Args({1, 2, kDefaultRefine})
    ->Args({3, 1, kDefaultRefine})
    ->Args({3, 2, kDefaultRefine})
    ->Args({1, 1, 1}) // what the sub-pixel iterations beyond the first cost
    ->Unit(benchmark::kMillisecond);
BENCHMARK(searchVsStereoBm)
    ->ArgNames({"windows", "threads"})
    ->Args({1, 1})
    ->Args({1, 2})
    ->Args({3, 1})
    ->Args({3, 2})
    ->Unit(benchmark::kMillisecond);
BENCHMARK_MAIN();
