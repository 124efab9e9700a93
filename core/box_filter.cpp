#include "core/box_filter.h"

#include <algorithm>

namespace ici {

namespace {

// BORDER_REFLECT index of i in [0, n).
int reflectIndex(int i, int n) {
  if (n == 1) return 0;
  while (i < 0 || i >= n) i = i < 0 ? -i - 1 : 2 * n - i - 1;
  return i;
}

} // namespace

void WindowFilter::boxMean(const cv::Mat &src, cv::Mat &dst, int side) {
  CV_Assert(src.type() == CV_32FC1 && side >= 1 && side % 2 == 1 && src.data != dst.data);
  const int rows = src.rows, cols = src.cols, r = side / 2;
  horiz_.create(rows, cols, CV_32F);
  dst.create(rows, cols, CV_32F);
  // Reflected column indices for positions -r .. cols + r.
  reflect_.resize(static_cast<size_t>(std::max(cols, rows) + 2 * r + 2));
  auto table = [&](int n) {
    for (int i = -r - 1; i <= n + r; ++i) reflect_[static_cast<size_t>(i + r + 1)] = reflectIndex(i, n);
  };
  auto at = [&](int i) { return reflect_[static_cast<size_t>(i + r + 1)]; };

  // Horizontal running sums (double: no drift over long rows).
  table(cols);
  for (int v = 0; v < rows; ++v) {
    const float *s = src.ptr<float>(v);
    float *h = horiz_.ptr<float>(v);
    double sum = 0.0;
    for (int i = -r; i <= r; ++i) sum += s[at(i)];
    h[0] = static_cast<float>(sum);
    for (int u = 1; u < cols; ++u) {
      sum += s[at(u + r)] - s[at(u - r - 1)];
      h[u] = static_cast<float>(sum);
    }
  }
  // Vertical running sums per column.
  table(rows);
  colSum_.assign(static_cast<size_t>(cols), 0.0);
  for (int i = -r; i <= r; ++i) {
    const float *h = horiz_.ptr<float>(at(i));
    for (int u = 0; u < cols; ++u) colSum_[static_cast<size_t>(u)] += h[u];
  }
  const double norm = 1.0 / (static_cast<double>(side) * side);
  for (int v = 0; v < rows; ++v) {
    if (v > 0) {
      const float *add = horiz_.ptr<float>(at(v + r));
      const float *sub = horiz_.ptr<float>(at(v - r - 1));
      for (int u = 0; u < cols; ++u) colSum_[static_cast<size_t>(u)] += static_cast<double>(add[u]) - sub[u];
    }
    float *d = dst.ptr<float>(v);
    for (int u = 0; u < cols; ++u) d[u] = static_cast<float>(colSum_[static_cast<size_t>(u)] * norm);
  }
}

void WindowFilter::minFilter(cv::Mat &img, int k) {
  CV_Assert(img.type() == CV_32FC1 && k >= 1);
  if (k == 1) return;
  const int rows = img.rows, cols = img.cols, a = k / 2; // window [x − a, x − a + k − 1]
  horiz_.create(rows, cols, CV_32F);
  for (int v = 0; v < rows; ++v) {
    const float *s = img.ptr<float>(v);
    float *h = horiz_.ptr<float>(v);
    for (int u = 0; u < cols; ++u) {
      const int lo = std::max(0, u - a), hi = std::min(cols - 1, u - a + k - 1);
      float m = s[lo];
      for (int i = lo + 1; i <= hi; ++i) m = std::min(m, s[i]);
      h[u] = m;
    }
  }
  line_.resize(static_cast<size_t>(cols));
  for (int v = 0; v < rows; ++v) {
    const int lo = std::max(0, v - a), hi = std::min(rows - 1, v - a + k - 1);
    std::copy_n(horiz_.ptr<float>(lo), cols, line_.data());
    for (int i = lo + 1; i <= hi; ++i) {
      const float *h = horiz_.ptr<float>(i);
      for (int u = 0; u < cols; ++u) line_[static_cast<size_t>(u)] = std::min(line_[static_cast<size_t>(u)], h[u]);
    }
    std::copy_n(line_.data(), cols, img.ptr<float>(v));
  }
}

} // namespace ici
