// TGV² cost per iteration and megapixel, whole-map and tiled, against cv::denoise_TVL1 (OpenCV photo:
// first-order TV with an L1 data term, also primal–dual) on the same 1-Mpixel map. The
// TgvVsTvl1 benchmark reports the ratio of the two per-iteration costs as the counter `ratio`.
//   build/bin/bench_tgv [--benchmark_filter=...]

#include "core/tgv.h"

#include <benchmark/benchmark.h>
#include <opencv2/core.hpp>
#include <opencv2/photo.hpp>

#include <chrono>
#include <limits>
#include <vector>

namespace {

constexpr int kSide = 1024; // 1 Mpixel
constexpr int kIterations = 50;

// Noisy piecewise-affine map with holes, in height units of order 1 (the reconstruction's scaling).
struct Map {
  cv::Mat f, c;
  Map() : f(kSide, kSide, CV_32FC1), c(kSide, kSide, CV_32FC1) {
    cv::RNG rng(5);
    for (int i = 0; i < kSide; ++i)
      for (int j = 0; j < kSide; ++j)
        f.at<float>(i, j) = 0.01f * static_cast<float>(j) + (j > kSide / 2 ? 3.0f : 0.0f) +
                            (i > kSide / 3 ? 0.005f * static_cast<float>(i) : 0.0f);
    cv::Mat noise(f.size(), CV_32FC1);
    rng.fill(noise, cv::RNG::NORMAL, 0.0, 0.1);
    f += noise;
    rng.fill(c, cv::RNG::UNIFORM, 0.0, 1.0);
    for (int k = 0; k < 200; ++k)
      cv::circle(f, cv::Point(rng.uniform(0, kSide), rng.uniform(0, kSide)), rng.uniform(2, 10),
                 cv::Scalar(std::numeric_limits<float>::quiet_NaN()), cv::FILLED);
  }
  // The same map as 8 bits, the only input denoise_TVL1 takes.
  cv::Mat asU8() const {
    cv::Mat known = f.clone();
    known.setTo(0.0f, f != f);
    cv::Mat u8;
    known.convertTo(u8, CV_8U, 255.0 / 20.0);
    return u8;
  }
};

const Map &map() {
  static const Map m;
  return m;
}

double secondsOf(const auto &fn) {
  const auto t0 = std::chrono::steady_clock::now();
  fn();
  return std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
}

// ms per iteration and megapixel, from the wall time of the timed calls alone.
void setPerIterationCounter(benchmark::State &state, double seconds, int iterations) {
  const double n = static_cast<double>(state.iterations()) * iterations * kSide * kSide / 1e6;
  state.counters["ms_per_iter_mpx"] = 1e3 * seconds / n;
}

void tgvWhole(benchmark::State &state) {
  ici::TgvParams params;
  params.iterations = kIterations;
  ici::TgvSolver solver;
  cv::Mat out;
  double seconds = 0.0;
  for (auto _ : state) {
    seconds += secondsOf([&] { solver.solve(map().f, map().c, params, out); });
    benchmark::DoNotOptimize(out.data);
  }
  setPerIterationCounter(state, seconds, kIterations);
}

void tgvTiled(benchmark::State &state) {
  ici::TgvParams params;
  params.iterations = kIterations;
  double seconds = 0.0;
  for (auto _ : state) {
    cv::Mat out;
    seconds += secondsOf([&] { out = ici::tgvSolveTiled(map().f, map().c, params); });
    benchmark::DoNotOptimize(out.data);
  }
  setPerIterationCounter(state, seconds, kIterations);
}

void tvl1(benchmark::State &state) {
  const std::vector<cv::Mat> observations{map().asU8()};
  cv::Mat result;
  double seconds = 0.0;
  for (auto _ : state) {
    seconds += secondsOf([&] { cv::denoise_TVL1(observations, result, 1.0, kIterations); });
    benchmark::DoNotOptimize(result.data);
  }
  setPerIterationCounter(state, seconds, kIterations);
}

// Both per-iteration costs measured in the same run, so the ratio is not skewed by a busy machine
// between two benchmarks. ratio > 1: a TGV² iteration costs more than a TV-L1 one.
void tgvVsTvl1(benchmark::State &state) {
  ici::TgvParams params;
  params.iterations = kIterations;
  ici::TgvSolver solver;
  cv::Mat out, result;
  const std::vector<cv::Mat> observations{map().asU8()};
  double tgvSeconds = 0.0, tvl1Seconds = 0.0;
  for (auto _ : state) {
    tgvSeconds += secondsOf([&] { solver.solve(map().f, map().c, params, out); });
    tvl1Seconds += secondsOf([&] { cv::denoise_TVL1(observations, result, 1.0, kIterations); });
  }
  const double n = static_cast<double>(state.iterations()) * kIterations * kSide * kSide / 1e6;
  state.counters["tgv_ms_per_iter_mpx"] = 1e3 * tgvSeconds / n;
  state.counters["tvl1_ms_per_iter_mpx"] = 1e3 * tvl1Seconds / n;
  state.counters["ratio"] = tgvSeconds / tvl1Seconds;
}

} // namespace

BENCHMARK(tgvWhole)->Unit(benchmark::kMillisecond);
BENCHMARK(tgvTiled)->Unit(benchmark::kMillisecond);
BENCHMARK(tvl1)->Unit(benchmark::kMillisecond);
BENCHMARK(tgvVsTvl1)->Unit(benchmark::kMillisecond)->Iterations(3);
BENCHMARK_MAIN();
