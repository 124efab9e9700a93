// What preview.png costs the output stage: rendering, PNG encoding and the atomic write of a stored tile's
// preview (panels at kTilePreviewSide) and of a result's, beside writing a whole stored tile (writeTileDir:
// its rasters, 4 lights' planes, the preview and result.yaml). Arguments: grid width, height, the panels'
// maximum side. The maps are synthetic with a noise texture, the costliest for PNG.
//   build/bin/bench_preview [--benchmark_filter=...]      (files under $TMPDIR, removed at the end)
// scripts/bench-preview.sh runs it and writes docs/performance.md's Previews section.

#include "core/io/preview.h"
#include "core/io/tile_dirs.h"

#include <benchmark/benchmark.h>
#include <opencv2/core.hpp>

#include <unistd.h>

#include <cmath>
#include <filesystem>

namespace {

namespace fs = std::filesystem;

ici::Result synthetic(int w, int h) {
  ici::Result r;
  r.grid = {-6.5, -5.0, 0.022, w, h};
  r.height = cv::Mat(h, w, CV_32FC1);
  for (int i = 0; i < h; ++i)
    for (int j = 0; j < w; ++j)
      r.height.at<float>(i, j) =
          0.4f * std::max(0.0f, 1.0f - std::abs(2.0f * j / w - 1.0f) - std::abs(2.0f * i / h - 1.0f));
  cv::RNG rng(3);
  cv::Mat noise(h, w, CV_32FC1);
  rng.fill(noise, cv::RNG::NORMAL, 0.0, 0.002);
  r.height += noise;
  r.confidence = cv::Mat(h, w, CV_32FC1);
  rng.fill(r.confidence, cv::RNG::UNIFORM, 0.0, 1.0);
  r.confidence(cv::Rect(0, 0, w / 5, h)).setTo(0.0f); // a band never seen: unknown
  r.texture = cv::Mat(h, w, CV_8UC1);
  rng.fill(r.texture, cv::RNG::UNIFORM, 0, 256);
  r.normals = cv::Mat(h, w, CV_32FC3, cv::Scalar(0.0f, 0.0f, 1.0f));
  return r;
}

fs::path scratch() {
  static const fs::path dir = [] {
    fs::path d = fs::temp_directory_path() / ("export_bench_preview_" + std::to_string(::getpid()));
    fs::create_directories(d);
    return d;
  }();
  return dir;
}

ici::PreviewOptions optionsOf(const benchmark::State &state) {
  ici::PreviewOptions o;
  o.maxPanelSide = static_cast<int>(state.range(2));
  return o;
}

void BM_Render(benchmark::State &state) {
  const ici::Result r = synthetic(static_cast<int>(state.range(0)), static_cast<int>(state.range(1)));
  for (auto _ : state) benchmark::DoNotOptimize(ici::renderPreview(r, optionsOf(state)));
}

void BM_Encode(benchmark::State &state) {
  const cv::Mat p = ici::renderPreview(synthetic(static_cast<int>(state.range(0)), static_cast<int>(state.range(1))),
                                       optionsOf(state));
  size_t bytes = 0;
  for (auto _ : state) bytes = ici::encodePng(p).size();
  state.counters["png_kib"] = static_cast<double>(bytes) / 1024.0;
  state.counters["canvas_kpx"] = static_cast<double>(p.total()) / 1000.0;
}

void BM_WritePreview(benchmark::State &state) {
  const ici::Result r = synthetic(static_cast<int>(state.range(0)), static_cast<int>(state.range(1)));
  for (auto _ : state) ici::writePreview(scratch() / "preview.png", r, optionsOf(state));
}

// A whole stored tile as the daemon's output stage writes it (the preview included).
void BM_WriteTileDir(benchmark::State &state) {
  const ici::Result r = synthetic(static_cast<int>(state.range(0)), static_cast<int>(state.range(1)));
  ici::Tile t;
  t.grid = r.grid;
  t.height = r.height;
  t.confidence = r.confidence;
  t.texture = r.texture;
  t.normals = r.normals;
  for (int l = 0; l < 4; ++l) {
    t.lightHeight.push_back(r.height);
    t.lightConf.push_back(r.confidence);
  }
  for (auto _ : state) ici::writeTileDir(scratch() / "tile", t, {"L1", "L2", "L3", "L4"});
}

// A stored tile of 256 x 256 cells (its preview at kTilePreviewSide); results: 595 x 635 (the demo's) and
// 4096 x 2048 (full width, decimated to 1024).
#define ICI_PREVIEW_SIZES                                                                                              \
  Args({256, 256, ici::kTilePreviewSide})                                                                              \
      ->Args({595, 635, 1024})                                                                                         \
      ->Args({4096, 2048, 1024})                                                                                       \
      ->Unit(benchmark::kMillisecond)
BENCHMARK(BM_Render)->ICI_PREVIEW_SIZES;
BENCHMARK(BM_Encode)->ICI_PREVIEW_SIZES;
BENCHMARK(BM_WritePreview)->ICI_PREVIEW_SIZES;
BENCHMARK(BM_WriteTileDir)->Args({256, 256, ici::kTilePreviewSide})->Unit(benchmark::kMillisecond);

} // namespace

int main(int argc, char **argv) {
  benchmark::Initialize(&argc, argv);
  benchmark::RunSpecifiedBenchmarks();
  benchmark::Shutdown();
  fs::remove_all(scratch());
  return 0;
}
