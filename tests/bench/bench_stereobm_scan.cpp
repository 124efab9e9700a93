// The OpenCV peer of the whole pipeline (issue 8's target): read every frame of an ici-scan/1 with
// cv::imread and run two cv::StereoBM calls per frame, each against an earlier frame of the same light
// (1 and 2 same-light frames back: two baselines), 16 disparities, 9×9 blocks, on the threads OpenCV is
// given (default: every core). StereoBM matches along x and the transport moves content along v, so
// each frame is transposed once (counted: the peer must do it to match along the transport).
//   build/bin/bench_stereobm_scan SCAN [--threads N] [--repeat K]
// Prints one JSON object: frames, seconds, frames/s, and the time per frame split into read, transpose
// and StereoBM. scripts/bench.sh runs it beside `icid --once` on the same scan.

#include <opencv2/calib3d.hpp>
#include <opencv2/core.hpp>
#include <opencv2/imgcodecs.hpp>

#include <chrono>
#include <cstdio>
#include <cstdlib>
#include <deque>
#include <map>
#include <string>

#include "core/io/scan_io.h"

namespace {

double secondsSince(std::chrono::steady_clock::time_point t0) {
  return std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
}

} // namespace

int main(int argc, char **argv) {
  if (argc < 2) {
    std::fprintf(stderr, "usage: bench_stereobm_scan SCAN [--threads N] [--repeat K]\n");
    return 2;
  }
  int threads = -1, repeat = 1;
  for (int i = 2; i + 1 < argc; i += 2) {
    const std::string a = argv[i];
    if (a == "--threads") threads = std::atoi(argv[i + 1]);
    else if (a == "--repeat") repeat = std::max(1, std::atoi(argv[i + 1]));
    else {
      std::fprintf(stderr, "bench_stereobm_scan: unknown option %s\n", a.c_str());
      return 2;
    }
  }
  if (threads > 0) cv::setNumThreads(threads);
  try {
    const ici::ScanReader scan(argv[1]);
    cv::Ptr<cv::StereoBM> bm = cv::StereoBM::create(16, 9);
    double readS = 0, transposeS = 0, bmS = 0;
    long frames = 0, calls = 0;
    const auto t0 = std::chrono::steady_clock::now();
    for (int r = 0; r < repeat; ++r) {
      std::map<int, std::deque<cv::Mat>> earlier; // per light: the last two frames, transposed, newest first
      cv::Mat disparity;
      for (const ici::FrameRecord &rec : scan.frames()) {
        auto t = std::chrono::steady_clock::now();
        cv::Mat raw = cv::imread(scan.framePath(rec.index).string(), cv::IMREAD_UNCHANGED);
        if (raw.empty()) throw std::runtime_error("cannot read frame " + std::to_string(rec.index));
        if (raw.depth() == CV_16U) raw.convertTo(raw, CV_8U, 1.0 / 257.0);
        readS += secondsSince(t);
        t = std::chrono::steady_clock::now();
        cv::Mat cur;
        cv::transpose(raw, cur);
        transposeS += secondsSince(t);
        t = std::chrono::steady_clock::now();
        auto &prev = earlier[rec.light];
        for (const cv::Mat &p : prev) {
          bm->compute(cur, p, disparity);
          ++calls;
        }
        bmS += secondsSince(t);
        prev.push_front(cur);
        if (prev.size() > 2) prev.pop_back();
        ++frames;
      }
    }
    const double total = secondsSince(t0);
    std::printf("{\"frames\": %ld, \"stereobm_calls\": %ld, \"seconds\": %.4f, \"frames_per_s\": %.4f, "
                "\"read_ms_per_frame\": %.3f, \"transpose_ms_per_frame\": %.3f, \"stereobm_ms_per_frame\": %.3f, "
                "\"threads\": %d, \"width\": %d, \"height\": %d}\n",
                frames, calls, total, frames / total, 1e3 * readS / frames, 1e3 * transposeS / frames,
                1e3 * bmS / frames, cv::getNumThreads(), scan.info().sensor.width, scan.info().sensor.height);
  } catch (const std::exception &e) {
    std::fprintf(stderr, "bench_stereobm_scan: %s\n", e.what());
    return 1;
  }
  return 0;
}
