// WindowFilter must give what OpenCV's boxFilter (BORDER_REFLECT) and erode (rectangle) give, on odd
// and even sizes, small images and one-row images, and must not allocate once warm.

#include <gtest/gtest.h>

#include <cstdint>
#include <limits>
#include <vector>

#include <opencv2/imgproc.hpp>

#include "core/box_filter.h"

namespace {

cv::Mat noise(int rows, int cols, int seed) {
  cv::Mat m(rows, cols, CV_32F);
  cv::RNG rng(static_cast<uint64_t>(seed));
  rng.fill(m, cv::RNG::UNIFORM, 0.0, 1.0);
  return m;
}

} // namespace

TEST(WindowFilter, BoxMeanMatchesOpenCvReflect) {
  ici::WindowFilter f;
  // Rows fewer than, equal to and a few more than the window's: the vertical pass's ring of horizontal
  // sums then holds reflected rows, and a row may be needed again after the ring dropped it.
  for (const cv::Size size : {cv::Size(37, 23), cv::Size(5, 3), cv::Size(1, 9), cv::Size(64, 1), cv::Size(19, 2),
                              cv::Size(19, 10), cv::Size(19, 12), cv::Size(19, 17)}) {
    for (int side : {1, 3, 5, 9, 11, 15}) {
      const cv::Mat src = noise(size.height, size.width, side);
      cv::Mat ours, theirs;
      f.boxMean(src, ours, side);
      cv::boxFilter(src, theirs, CV_32F, cv::Size(side, side), cv::Point(-1, -1), true, cv::BORDER_REFLECT);
      EXPECT_LT(cv::norm(ours, theirs, cv::NORM_INF), 1e-5) << size << " side " << side;
    }
  }
}

// boxMean's vertical pass reads two rows of horizontal sums a step, at reflected positions v + r and
// v − r − 1, from a ring of side + 1 = 2r + 2 slots: the two must never share a slot, for any image
// height and any radius the config allows (windows up to 41) and beyond.
TEST(WindowFilter, BoxMeanRingNeverEvictsARowItStillReads) {
  for (int rows = 1; rows < 80; ++rows)
    for (int r = 0; r < 25; ++r)
      for (int v = 1; v < rows; ++v) {
        const int add = ici::reflectIndex(v + r, rows), sub = ici::reflectIndex(v - r - 1, rows);
        if (add != sub) {
          ASSERT_NE(add % (2 * r + 2), sub % (2 * r + 2)) << rows << " rows, r " << r << ", v " << v;
        }
      }
}

TEST(WindowFilter, MinFilterMatchesErode) {
  // On 16-bit keys (the matcher's window sums) and on 32-bit ones compared through their 16-bit low half
  // (cv::erode has no unsigned 32-bit type; the values here fit 16 bits), with spans up to past the
  // unrolled ones (k = 9) and sizes smaller than the window.
  ici::WindowFilter f;
  for (const cv::Size size : {cv::Size(41, 29), cv::Size(3, 2), cv::Size(1, 7), cv::Size(70, 12)}) {
    for (int k : {2, 3, 4, 5, 9}) {
      cv::Mat src;
      noise(size.height, size.width, 10 + k).convertTo(src, CV_16U, 60000.0);
      cv::Mat ours = src.clone(), theirs;
      f.minFilter(ours, k);
      cv::erode(src, theirs, cv::getStructuringElement(cv::MORPH_RECT, cv::Size(k, k)));
      EXPECT_EQ(cv::norm(ours, theirs, cv::NORM_INF), 0.0) << size << " k " << k;
      cv::Mat wide, back;
      src.convertTo(wide, CV_32S);
      f.minFilter(wide, k);
      wide.convertTo(back, CV_16U);
      EXPECT_EQ(cv::norm(back, theirs, cv::NORM_INF), 0.0) << size << " k " << k << " (32-bit)";
    }
  }
}

// The padded horizontal minimum (the matcher's integer search) equals the clipped one at every span the
// config allows and at row lengths around whole vectors, for 16- and 32-bit keys.
template <class T> void expectPaddedRowMinEqualsRowMin() {
  constexpr int kPad = 24;
  cv::RNG rng(3);
  for (const int cols : {1, 5, 31, 32, 33, 64, 97}) {
    std::vector<T> padded(static_cast<size_t>(cols + 2 * kPad), std::numeric_limits<T>::max());
    T *row = padded.data() + kPad;
    for (int u = 0; u < cols; ++u) row[u] = static_cast<T>(rng.uniform(0, 60000));
    for (int k = 1; k <= 21; ++k) {
      std::vector<T> clipped(static_cast<size_t>(cols)), fromPadded(static_cast<size_t>(cols));
      ici::WindowFilter::rowMin(row, clipped.data(), cols, k);
      ici::WindowFilter::rowMinPadded(row, fromPadded.data(), cols, k);
      EXPECT_EQ(clipped, fromPadded) << "cols " << cols << ", k " << k;
    }
  }
}
TEST(WindowFilter, PaddedRowMinEqualsRowMin) {
  expectPaddedRowMinEqualsRowMin<uint16_t>();
  expectPaddedRowMinEqualsRowMin<uint32_t>();
}
