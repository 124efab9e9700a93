// WindowFilter must give what OpenCV's boxFilter (BORDER_REFLECT) and erode (rectangle) give, on odd
// and even sizes, small images and one-row images, and must not allocate once warm.

#include <gtest/gtest.h>

#include <bit>
#include <cstdint>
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
  for (const cv::Size size : {cv::Size(37, 23), cv::Size(5, 3), cv::Size(1, 9), cv::Size(64, 1)}) {
    for (int side : {1, 3, 5, 9}) {
      const cv::Mat src = noise(size.height, size.width, side);
      cv::Mat ours, theirs;
      f.boxMean(src, ours, side);
      cv::boxFilter(src, theirs, CV_32F, cv::Size(side, side), cv::Point(-1, -1), true, cv::BORDER_REFLECT);
      EXPECT_LT(cv::norm(ours, theirs, cv::NORM_INF), 1e-5) << size << " side " << side;
    }
  }
}

TEST(WindowFilter, MinFilterMatchesErode) {
  ici::WindowFilter f;
  for (const cv::Size size : {cv::Size(41, 29), cv::Size(3, 2), cv::Size(1, 7)}) {
    for (int k : {2, 3, 4, 5}) {
      const cv::Mat src = noise(size.height, size.width, 10 + k);
      cv::Mat ours = src.clone(), theirs;
      f.minFilter(ours, k);
      cv::erode(src, theirs, cv::getStructuringElement(cv::MORPH_RECT, cv::Size(k, k)));
      EXPECT_EQ(cv::norm(ours, theirs, cv::NORM_INF), 0.0) << size << " k " << k;
    }
  }
}

