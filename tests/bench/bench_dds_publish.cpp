// bench_dds_publish DOMAIN SECONDS [--side N] [--lights S] [--readers R] [--rate HZ]
// Publishes synthetic tiles (side x side cells: height, confidence, texture, normals and S light planes,
// the daemon's layout) through DdsPublisher as fast as the readers take them (or at --rate), after R
// tile readers matched; prints the sample size, tiles/s and MB/s sent. scripts/bench_dds.sh runs it
// beside ici-sub --no-write --stats and ddsperf with the same sample size. Outside ctest.
#include <chrono>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <string>
#include <thread>

#include "drivers/dds/dds_publisher.h"

int main(int argc, char **argv) {
  if (argc < 3) {
    std::fprintf(stderr, "usage: bench_dds_publish DOMAIN SECONDS [--side N] [--lights S] [--readers R] [--rate HZ]\n");
    return 2;
  }
  const int domain = std::atoi(argv[1]);
  const double seconds = std::atof(argv[2]);
  int side = 256, lights = 4, readers = 1;
  double rate = 0.0;
  for (int i = 3; i + 1 < argc; i += 2) {
    const std::string a = argv[i];
    if (a == "--side") side = std::atoi(argv[i + 1]);
    else if (a == "--lights") lights = std::atoi(argv[i + 1]);
    else if (a == "--readers") readers = std::atoi(argv[i + 1]);
    else if (a == "--rate") rate = std::atof(argv[i + 1]);
  }
  ici::DdsConfig cfg;
  cfg.domain = domain;
  cfg.source = "bench";
  cfg.maxBlockingMs = 1000; // throughput: let reliable flow control pace the writer instead of dropping
  ici::DdsPublisher pub(cfg);
  for (int i = 0; i < 1000 && pub.tileReaders() < static_cast<uint32_t>(readers); ++i)
    std::this_thread::sleep_for(std::chrono::milliseconds(10));
  if (pub.tileReaders() < static_cast<uint32_t>(readers)) {
    std::fprintf(stderr, "bench_dds_publish: %u of %d readers matched\n", pub.tileReaders(), readers);
    return 1;
  }
  std::this_thread::sleep_for(std::chrono::milliseconds(500));
  ici::Tile t;
  t.grid.pitchMm = 0.022;
  t.grid.width = t.grid.height = side;
  t.height = cv::Mat(side, side, CV_32F);
  cv::randu(t.height, -1.0, 1.0);
  t.confidence = cv::Mat(side, side, CV_32F, cv::Scalar(0.5));
  t.texture = cv::Mat(side, side, CV_8U, cv::Scalar(100));
  t.normals = cv::Mat(side, side, CV_32FC3, cv::Scalar(0, 0, 1));
  std::vector<ici::Light> names;
  for (int l = 0; l < lights; ++l) {
    t.lightHeight.push_back(t.height.clone());
    t.lightConf.push_back(t.confidence.clone());
    names.push_back({"L" + std::to_string(l), {0, 0, 1}});
  }
  ici::TileMeta meta;
  meta.scanId = "bench";
  meta.tileSide = side;
  meta.lights = &names;
  const uint64_t bytes = ici::Publisher::tileBytes(t);
  uint64_t sent = 0, timeouts = 0;
  const auto t0 = std::chrono::steady_clock::now();
  auto next = t0;
  while (std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count() < seconds) {
    t.tileRow = static_cast<int64_t>(sent / 8);
    t.tileCol = static_cast<int>(sent % 8);
    const ici::WriteResult r = pub.publishTile(meta, t);
    if (r == ici::WriteResult::Ok) ++sent;
    else ++timeouts;
    if (rate > 0) {
      next += std::chrono::nanoseconds(static_cast<int64_t>(1e9 / rate));
      std::this_thread::sleep_until(next);
    }
  }
  const double s = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  std::printf("bench_dds_publish: sample %llu bytes (%dx%d, %d lights, normals), %llu tiles in %.2f s: %.1f tiles/s, "
              "%.1f MB/s, %llu timeouts, %d readers\n",
              static_cast<unsigned long long>(bytes), side, side, lights, static_cast<unsigned long long>(sent), s,
              sent / s, sent * static_cast<double>(bytes) / 1e6 / s, static_cast<unsigned long long>(timeouts), readers);
  std::this_thread::sleep_for(std::chrono::seconds(1)); // let the last samples be acknowledged
  return 0;
}
