// TGV² cost per iteration and megapixel, whole-map and tiled, against cv::denoise_TVL1 (OpenCV photo:
// first-order TV with an L1 data term, also primal–dual) on the same 1-Mpixel map. The
// TgvVsTvl1 benchmark reports the ratio of the two per-iteration costs as the counter `ratio`, and as
// `ratio_ref` that of the one-sweep-per-iteration reference (TgvSolver::setSweepBlock(1)).
//   build/bin/bench_tgv [--benchmark_filter=...]

#include "core/tgv.h"

#include <benchmark/benchmark.h>
#include <opencv2/core.hpp>
#include <opencv2/photo.hpp>

#include <chrono>
#include <ctime>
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

double processCpuSeconds() {
  timespec t{};
  clock_gettime(CLOCK_PROCESS_CPUTIME_ID, &t);
  return static_cast<double>(t.tv_sec) + 1e-9 * static_cast<double>(t.tv_nsec);
}

// CPU time of the process (all its threads) spent in fn: on a machine shared with other loads the wall
// time mostly measures the wait for a core; the ratio is also given from these.
double cpuSecondsOf(const auto &fn) {
  const double t0 = processCpuSeconds();
  fn();
  return processCpuSeconds() - t0;
}

// ms per iteration and megapixel, from the wall time of the timed calls alone.
void setPerIterationCounter(benchmark::State &state, double seconds, int iterations) {
  const double n = static_cast<double>(state.iterations()) * iterations * kSide * kSide / 1e6;
  state.counters["ms_per_iter_mpx"] = 1e3 * seconds / n;
}

void tgvWhole(benchmark::State &state) {
  (void)map(); // built before the first timed call, not inside it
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

// Whole map with the normal term (TgvGuide: a gradient and a reliability everywhere), CPU time: against
// tgvBlock/0 it is what the guide adds per iteration (three more planes read in the primal step).
void tgvGuided(benchmark::State &state) {
  (void)map(); // built before the first timed call, not inside it
  ici::TgvParams params;
  params.iterations = kIterations;
  params.normalWeight = 100.0f;
  cv::Mat gx(kSide, kSide, CV_32FC1, cv::Scalar(0.01)), gy(kSide, kSide, CV_32FC1, cv::Scalar(0.0));
  cv::Mat weight(kSide, kSide, CV_32FC1);
  cv::RNG(7).fill(weight, cv::RNG::UNIFORM, 0.0, 1.0);
  const ici::TgvGuide guide{gx, gy, weight};
  ici::TgvSolver solver;
  cv::Mat out;
  double seconds = 0.0;
  for (auto _ : state) {
    seconds += cpuSecondsOf([&] { solver.solve(map().f, map().c, guide, params, out); });
    benchmark::DoNotOptimize(out.data);
  }
  setPerIterationCounter(state, seconds, kIterations);
}

// Whole map with an explicit sweep block (iterations per pass over memory; 0 = automatic), CPU time.
void tgvBlock(benchmark::State &state) {
  (void)map(); // built before the first timed call, not inside it
  ici::TgvParams params;
  params.iterations = kIterations;
  ici::TgvSolver solver;
  solver.setSweepBlock(static_cast<int>(state.range(0)));
  cv::Mat out;
  double seconds = 0.0;
  for (auto _ : state) {
    seconds += cpuSecondsOf([&] { solver.solve(map().f, map().c, params, out); });
    benchmark::DoNotOptimize(out.data);
  }
  setPerIterationCounter(state, seconds, kIterations);
}

// The set-up alone (initial fill, no iteration), CPU time: what the per-iteration costs above include
// once per solve, i.e. spread over kIterations.
void tgvSetup(benchmark::State &state) {
  (void)map(); // built before the first timed call, not inside it
  ici::TgvParams params;
  params.iterations = 0;
  ici::TgvSolver solver;
  cv::Mat out;
  double seconds = 0.0;
  for (auto _ : state) {
    seconds += cpuSecondsOf([&] { solver.solve(map().f, map().c, params, out); });
    benchmark::DoNotOptimize(out.data);
  }
  state.counters["ms_per_solve_mpx"] = 1e3 * seconds / static_cast<double>(state.iterations());
}

// What the gap rule (TgvParams::tolerance) costs: one solve of 128 iterations in blocks of 16 computes the
// primal–dual gap twice, after iterations 64 and 128 (a tolerance that is never reached), against the
// same solve without it and the set-up alone, alternated in one loop, CPU time.
// `check_in_iterations`: one gap evaluation in units of one iteration's cost.
void tgvGapCheck(benchmark::State &state) {
  (void)map(); // built before the first timed call, not inside it
  constexpr int kBlock = 16, kChecks = 2;
  ici::TgvParams plain;
  plain.iterations = ici::TgvSolver::kGapEvery * kChecks;
  ici::TgvParams checked = plain;
  checked.tolerance = 1e-12f;
  ici::TgvParams setup = plain;
  setup.iterations = 0;
  ici::TgvSolver solver;
  solver.setSweepBlock(kBlock);
  cv::Mat out;
  double tPlain = 0.0, tChecked = 0.0, tSetup = 0.0;
  for (auto _ : state) {
    tPlain += cpuSecondsOf([&] { solver.solve(map().f, map().c, plain, out); });
    tChecked += cpuSecondsOf([&] { solver.solve(map().f, map().c, checked, out); });
    tSetup += cpuSecondsOf([&] { solver.solve(map().f, map().c, setup, out); });
    benchmark::DoNotOptimize(out.data);
  }
  setPerIterationCounter(state, tChecked, plain.iterations);
  const double perIteration = (tPlain - tSetup) / plain.iterations;
  state.counters["check_in_iterations"] = (tChecked - tPlain) / kChecks / perIteration;
}

void tgvTiled(benchmark::State &state) {
  (void)map(); // built before the first timed call, not inside it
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
  (void)map(); // built before the first timed call, not inside it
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
  (void)map(); // built before the first timed call, not inside it
  ici::TgvParams params;
  params.iterations = kIterations;
  ici::TgvSolver solver, reference;
  reference.setSweepBlock(1); // one sweep per iteration: the solver before temporal blocking
  cv::Mat out, result;
  const std::vector<cv::Mat> observations{map().asU8()};
  double tgvSeconds = 0.0, refSeconds = 0.0, tvl1Seconds = 0.0;
  double tgvCpu = 0.0, refCpu = 0.0, tvl1Cpu = 0.0;
  for (auto _ : state) {
    tgvCpu += cpuSecondsOf([&] { tgvSeconds += secondsOf([&] { solver.solve(map().f, map().c, params, out); }); });
    refCpu += cpuSecondsOf(
        [&] { refSeconds += secondsOf([&] { reference.solve(map().f, map().c, params, out); }); });
    tvl1Cpu += cpuSecondsOf([&] {
      tvl1Seconds += secondsOf([&] { cv::denoise_TVL1(observations, result, 1.0, kIterations); });
    });
  }
  state.counters["cpu_ratio"] = tgvCpu / tvl1Cpu;
  state.counters["cpu_ratio_ref"] = refCpu / tvl1Cpu;
  // Marginal cost of an iteration, without the once-per-solve set-up of either method: the CPU time of
  // kIterations minus that of kShort iterations, over the difference.
  constexpr int kShort = 10;
  ici::TgvParams shortParams = params;
  shortParams.iterations = kShort;
  double tgvShort = 0.0, tvl1Short = 0.0;
  for (int k = 0; k < static_cast<int>(state.iterations()); ++k) {
    tgvShort += cpuSecondsOf([&] { solver.solve(map().f, map().c, shortParams, out); });
    tvl1Short += cpuSecondsOf([&] { cv::denoise_TVL1(observations, result, 1.0, kShort); });
  }
  const double perIter = static_cast<double>(state.iterations()) * (kIterations - kShort);
  state.counters["cpu_tgv_marginal_ms_per_iter_mpx"] = 1e3 * (tgvCpu - tgvShort) / perIter / (kSide * kSide / 1e6);
  state.counters["cpu_tvl1_marginal_ms_per_iter_mpx"] = 1e3 * (tvl1Cpu - tvl1Short) / perIter / (kSide * kSide / 1e6);
  state.counters["cpu_ratio_marginal"] = (tgvCpu - tgvShort) / (tvl1Cpu - tvl1Short);
  const double n = static_cast<double>(state.iterations()) * kIterations * kSide * kSide / 1e6;
  state.counters["tgv_ms_per_iter_mpx"] = 1e3 * tgvSeconds / n;
  state.counters["ref_ms_per_iter_mpx"] = 1e3 * refSeconds / n;
  state.counters["tvl1_ms_per_iter_mpx"] = 1e3 * tvl1Seconds / n;
  state.counters["ratio"] = tgvSeconds / tvl1Seconds;
  state.counters["ratio_ref"] = refSeconds / tvl1Seconds;
}

} // namespace

BENCHMARK(tgvWhole)->Unit(benchmark::kMillisecond);
BENCHMARK(tgvBlock)->Arg(1)->Arg(2)->Arg(4)->Arg(8)->Arg(16)->Arg(0)->Unit(benchmark::kMillisecond);
BENCHMARK(tgvGuided)->Unit(benchmark::kMillisecond);
BENCHMARK(tgvSetup)->Unit(benchmark::kMillisecond);
BENCHMARK(tgvGapCheck)->Unit(benchmark::kMillisecond);
BENCHMARK(tgvTiled)->Unit(benchmark::kMillisecond);
BENCHMARK(tvl1)->Unit(benchmark::kMillisecond);
BENCHMARK(tgvVsTvl1)->Unit(benchmark::kMillisecond)->Iterations(3);
BENCHMARK_MAIN();
