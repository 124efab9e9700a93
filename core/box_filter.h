#pragma once
// Window filters for the matcher that allocate nothing once warm: cv::boxFilter and cv::erode build a
// filter engine (and its buffers) on every call, thousands of times per frame. Both are separable and
// computed with running sums/minima over reused rows. Thread-bound: one instance per matcher.

#include <cstdint>
#include <vector>

#include <opencv2/core.hpp>

namespace ici {

class WindowFilter {
public:
  // dst = mean of src over a side × side window centred on each pixel, borders reflected
  // (cv::BORDER_REFLECT: fedcba|abcdefgh|hgfedcb). src, dst: CV_32FC1; dst (re)allocated only when
  // its size differs; dst may not alias src.
  void boxMean(const cv::Mat &src, cv::Mat &dst, int side);
  // In place: each pixel becomes the minimum over a k × k window whose anchor is at (k/2, k/2)
  // (cv::erode with a rectangle, pixels outside the image ignored).
  void minFilter(cv::Mat &img, int k);
  // mean[v] = what boxMean gives in row v of an image whose row v is all ones where rowOn[v] and all
  // zeros elsewhere (the same in every column), bit for bit: its sums are small integers, exact in any
  // order.
  void rowMaskMean(const std::vector<uint8_t> &rowOn, int side, std::vector<float> &mean);

private:
  cv::Mat horiz_;             // horizontal pass
  std::vector<double> colSum_; // vertical running sums
  std::vector<int> reflect_;  // reflected index table
  std::vector<float> line_;
};

} // namespace ici
