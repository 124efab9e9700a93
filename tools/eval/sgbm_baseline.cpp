// The two-view StereoSGBM baseline: what a user would build with OpenCV instead of icid
// (docs/eval.md, "SGBM baseline"). Same optics model and sign conventions as DESIGN §1.

#include <algorithm>
#include <atomic>
#include <chrono>
#include <cmath>
#include <exception>
#include <mutex>
#include <stdexcept>
#include <thread>

#include <opencv2/calib3d.hpp>
#include <opencv2/imgproc.hpp>

#include "tools/eval/eval.h"

namespace ici::eval {

namespace {

struct Pair {
  size_t k = 0;         // reference frame (index into scan.frames())
  size_t j = 0;         // partner, same light, later in the table
  double shiftPx = 0.0; // ΔT/p = (T_j − T_k)/p, signed
};

constexpr int kBlockSize = 5;
constexpr int kBorderPx = kBlockSize / 2; // SGBM's window does not fit closer to the image edge

// Both images of a pair scaled by one factor to 8 bit (StereoSGBM takes 8-bit input).
void to8Bit(const cv::Mat &a, const cv::Mat &b, cv::Mat &a8, cv::Mat &b8) {
  if (a.depth() == CV_8U) {
    a8 = a;
    b8 = b;
    return;
  }
  double maxA = 0.0, maxB = 0.0;
  cv::minMaxLoc(a, nullptr, &maxA);
  cv::minMaxLoc(b, nullptr, &maxB);
  const double scale = 255.0 / std::max({maxA, maxB, 1.0});
  a.convertTo(a8, CV_8U, scale);
  b.convertTo(b8, CV_8U, scale);
}

} // namespace

cv::Mat sgbmBaseline(const ScanReader &scan, const Grid &lattice, double heightMinMm, double heightMaxMm,
                     const EvalOptions &opts, SgbmInfo *infoOut) {
  const auto started = std::chrono::steady_clock::now();
  const ScanInfo &info = scan.info();
  const Optics &o = info.optics;
  if (o.telecentric())
    throw std::runtime_error("SGBM baseline: telecentric optics have no parallax");
  const int W = info.sensor.width, H = info.sensor.height;
  const double p = o.pixelPitchMm;
  const double zc = o.zc();
  if (!(heightMinMm <= heightMaxMm))
    throw std::runtime_error("SGBM baseline: height range min > max");
  if ((zc - heightMinMm) * (zc - heightMaxMm) <= 0.0)
    throw std::runtime_error("SGBM baseline: height range reaches the projection centre");
  const auto &frames = scan.frames();

  // Partner of each reference frame: same light, later, transport difference closest to H/3 · p.
  const double targetPx = H / 3.0;
  std::vector<std::vector<size_t>> byLight(info.lights.size());
  for (size_t i = 0; i < frames.size(); ++i)
    byLight[static_cast<size_t>(frames[i].light)].push_back(i);
  std::vector<Pair> pairs;
  const size_t stride = static_cast<size_t>(std::max(1, opts.sgbmStride));
  for (const auto &list : byLight) {
    for (size_t a = 0; a < list.size(); a += stride) {
      double bestErr = INFINITY;
      Pair best;
      for (size_t b = a + 1; b < list.size(); ++b) {
        const double s = (frames[list[b]].transportMm - frames[list[a]].transportMm) / p;
        const double err = std::abs(std::abs(s) - targetPx);
        if (err < bestErr) {
          bestErr = err;
          best = {list[a], list[b], s};
        }
      }
      // Near the end of the scan no frame is far enough: a much shorter baseline is not this baseline.
      if (bestErr <= 0.5 * targetPx)
        pairs.push_back(best);
    }
  }
  if (pairs.empty())
    throw std::runtime_error("SGBM baseline: no frame pair of one light is about a third of the field of view "
                             "apart (scan too short?)");

  // SGBM matches left pixel x with right pixel x − D. Left = reference frame, right = partner shifted
  // back by its known transport shift, both transposed (v horizontal); a surface point at height h
  // then sits at v + d in the right image, so D = −d with d = ΔT/p · h/(Zc − h).
  double dMin = INFINITY, dMax = -INFINITY, shiftSum = 0.0;
  for (const auto &pr : pairs) {
    for (double h : {heightMinMm, heightMaxMm}) {
      const double D = -o.disparityFromHeight(h, pr.shiftPx);
      dMin = std::min(dMin, D);
      dMax = std::max(dMax, D);
    }
    shiftSum += std::abs(pr.shiftPx);
  }
  constexpr int kMarginPx = 3;
  const int minDisparity = static_cast<int>(std::floor(dMin)) - kMarginPx;
  const int span = static_cast<int>(std::ceil(dMax)) + kMarginPx - minDisparity + 1;
  const int numDisparities = std::max(16, (span + 15) / 16 * 16);
  if (numDisparities >= H - 2 * kBorderPx)
    throw std::runtime_error("SGBM baseline: disparity range " + std::to_string(numDisparities) +
                             " px does not fit the " + std::to_string(H) + "-row sensor");

  cv::Mat sum(lattice.height, lattice.width, CV_64FC1, cv::Scalar(0));
  cv::Mat count(lattice.height, lattice.width, CV_32SC1, cv::Scalar(0));
  std::mutex accMutex;
  std::atomic<size_t> next{0};
  std::atomic<bool> stop{false};
  std::exception_ptr error;

  auto worker = [&] {
    try {
      const int bs2 = kBlockSize * kBlockSize;
      auto sgbm = cv::StereoSGBM::create(minDisparity, numDisparities, kBlockSize, 8 * bs2, 32 * bs2,
                                         /*disp12MaxDiff=*/1, /*preFilterCap=*/63, /*uniquenessRatio=*/10,
                                         /*speckleWindowSize=*/100, /*speckleRange=*/2, cv::StereoSGBM::MODE_SGBM);
      std::vector<std::pair<int, float>> estimates; // (lattice cell, height mm)
      for (size_t idx = next++; idx < pairs.size() && !stop; idx = next++) {
        const Pair &pr = pairs[idx];
        const FrameRecord &fk = frames[pr.k];
        cv::Mat ik, ij, ik8, ij8;
        ik = scan.readFrame(fk);
        ij = scan.readFrame(frames[pr.j]);
        to8Bit(ik, ij, ik8, ij8);
        // Remove the known transport shift: shifted(v) = partner(v + ΔT/p).
        const cv::Mat shift = (cv::Mat_<double>(2, 3) << 1, 0, 0, 0, 1, pr.shiftPx);
        cv::Mat shifted;
        cv::warpAffine(ij8, shifted, shift, ij8.size(), cv::INTER_CUBIC | cv::WARP_INVERSE_MAP, cv::BORDER_CONSTANT,
                       cv::Scalar(0));
        const cv::Mat left = ik8.t(), right = shifted.t();
        cv::Mat disp; // CV_16S, 4 fractional bits; rows = u, cols = v
        sgbm->compute(left, right, disp);
        estimates.clear();
        for (int u = kBorderPx; u < W - kBorderPx; ++u) {
          const short *row = disp.ptr<short>(u);
          for (int v = kBorderPx; v < H - kBorderPx; ++v) {
            const int d16 = row[v];
            if (d16 < minDisparity * 16)
              continue; // SGBM's invalid value is (minDisparity − 1) · 16
            const double d = -d16 / 16.0;
            // The match must lie inside the partner's real pixels, not the zero border of the shift.
            const double vPartner = v + d + pr.shiftPx;
            if (vPartner < kBorderPx || vPartner > H - 1 - kBorderPx)
              continue;
            const double h = o.heightFromDisparity(d, pr.shiftPx);
            if (!std::isfinite(h))
              continue;
            // Parallax-compensated placement with the estimate's own height, in the reference frame.
            const Point2 obj = o.objectFromPixel(u, v, h, fk.transportMm);
            const long col = std::lround(lattice.colOf(obj.x));
            const long rowIdx = std::lround(lattice.rowOf(obj.y));
            if (col < 0 || col >= lattice.width || rowIdx < 0 || rowIdx >= lattice.height)
              continue;
            estimates.emplace_back(static_cast<int>(rowIdx * lattice.width + col), static_cast<float>(h));
          }
        }
        const std::lock_guard lock(accMutex);
        auto *s = sum.ptr<double>();
        auto *c = count.ptr<int>();
        for (const auto &[cell, h] : estimates) {
          s[cell] += h;
          c[cell] += 1;
        }
      }
    } catch (...) {
      const std::lock_guard lock(accMutex);
      if (!error)
        error = std::current_exception();
      stop = true;
    }
  };
  unsigned nThreads = opts.threads > 0 ? static_cast<unsigned>(opts.threads) : std::thread::hardware_concurrency();
  nThreads = std::clamp(nThreads, 1u, static_cast<unsigned>(pairs.size()));
  std::vector<std::thread> pool;
  for (unsigned t = 1; t < nThreads; ++t)
    pool.emplace_back(worker);
  worker();
  for (auto &t : pool)
    t.join();
  if (error)
    std::rethrow_exception(error);

  cv::Mat out(lattice.height, lattice.width, CV_32FC1, cv::Scalar(NAN));
  for (int i = 0; i < out.rows; ++i)
    for (int j = 0; j < out.cols; ++j)
      if (const int n = count.at<int>(i, j); n > 0)
        out.at<float>(i, j) = static_cast<float>(sum.at<double>(i, j) / n);

  if (infoOut) {
    infoOut->pairs = static_cast<int>(pairs.size());
    infoOut->shiftPx = shiftSum / static_cast<double>(pairs.size());
    infoOut->minDisparity = minDisparity;
    infoOut->numDisparities = numDisparities;
    infoOut->seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - started).count();
  }
  return out;
}

} // namespace ici::eval
