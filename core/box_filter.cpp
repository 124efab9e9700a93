#include "core/box_filter.h"

#include <algorithm>

#include "core/simd_clones.h"

namespace ici {

int reflectIndex(int i, int n) {
  if (n == 1) return 0;
  while (i < 0 || i >= n) i = i < 0 ? -i - 1 : 2 * n - i - 1;
  return i;
}

ICI_SIMD_CLONES void WindowFilter::rowSums(const float *const *src, float *const *dst, int n, int cols, int r) {
  if (cols != rowReflectCols_ || r != rowReflectR_) {
    // Reflected column indices for positions -r - 1 .. cols + r.
    rowReflect_.resize(static_cast<size_t>(cols + 2 * r + 2));
    for (int i = -r - 1; i <= cols + r; ++i) rowReflect_[static_cast<size_t>(i + r + 1)] = reflectIndex(i, cols);
    rowReflectCols_ = cols;
    rowReflectR_ = r;
  }
  const int *table = rowReflect_.data() + r + 1;
  // Running sums in double: no drift over long rows. Each row's sum is one chain of dependent additions;
  // kLanes rows advance side by side so that their chains overlap in the pipeline. Every row still adds
  // the same terms in the same order, so the result does not depend on the grouping.
  constexpr int kLanes = 4;
  CV_Assert(n >= 0 && n <= kLanes);
  double sum[kLanes] = {};
  for (int j = 0; j < n; ++j) {
    for (int i = -r; i <= r; ++i) sum[j] += src[j][table[i]];
    dst[j][0] = static_cast<float>(sum[j]);
  }
  if (n < kLanes) {
    for (int j = 0; j < n; ++j) {
      for (int u = 1; u < cols; ++u) {
        sum[j] += src[j][table[u + r]] - src[j][table[u - r - 1]];
        dst[j][u] = static_cast<float>(sum[j]);
      }
    }
    return;
  }
  const float *s[kLanes] = {src[0], src[1], src[2], src[3]};
  float *h[kLanes] = {dst[0], dst[1], dst[2], dst[3]};
  for (int u = 1; u < cols; ++u) {
    const int add = table[u + r], sub = table[u - r - 1];
    for (int j = 0; j < kLanes; ++j) {
      sum[j] += s[j][add] - s[j][sub];
      h[j][u] = static_cast<float>(sum[j]);
    }
  }
}

ICI_SIMD_CLONES void WindowFilter::rowMin(const float *s, float *h, int cols, int k) {
  const int a = k / 2; // window [x − a, x − a + k − 1]
  // Columns whose window lies inside the row, [a, cols − k + a], take the window's minimum tap by tap
  // over the whole row (the comparisons vectorise, each column in the same order as the border ones).
  const int uLo = std::min(a, cols), uHi = std::max(uLo, cols - k + a + 1);
  auto border = [&](int u) {
    const int lo = std::max(0, u - a), hi = std::min(cols - 1, u - a + k - 1);
    float m = s[lo];
    for (int i = lo + 1; i <= hi; ++i) m = std::min(m, s[i]);
    h[u] = m;
  };
  for (int u = 0; u < uLo; ++u) border(u);
  if (uHi > uLo) {
    std::copy(s + uLo - a, s + uHi - a, h + uLo);
    for (int i = 1; i < k; ++i) {
      const float *t = s + uLo - a + i;
      for (int u = 0; u < uHi - uLo; ++u) h[uLo + u] = std::min(h[uLo + u], t[u]);
    }
  }
  for (int u = uHi; u < cols; ++u) border(u);
}

ICI_SIMD_CLONES void WindowFilter::columnMean(double *__restrict colSum, const float *__restrict add,
                                              const float *__restrict sub, float *__restrict mean, int cols,
                                              double norm) {
  if (add != nullptr) {
    for (int u = 0; u < cols; ++u) {
      colSum[u] += static_cast<double>(add[u]) - sub[u];
      mean[u] = static_cast<float>(colSum[u] * norm);
    }
    return;
  }
  for (int u = 0; u < cols; ++u) mean[u] = static_cast<float>(colSum[u] * norm);
}

ICI_SIMD_CLONES void WindowFilter::columnMin(float *__restrict out, const float *__restrict h, int cols) {
  for (int u = 0; u < cols; ++u) out[u] = std::min(out[u], h[u]);
}

ICI_SIMD_CLONES void WindowFilter::boxMean(const cv::Mat &src, cv::Mat &dst, int side) {
  CV_Assert(src.type() == CV_32FC1 && side >= 1 && side % 2 == 1 && src.data != dst.data);
  const int rows = src.rows, cols = src.cols, r = side / 2;
  horiz_.create(rows, cols, CV_32F);
  dst.create(rows, cols, CV_32F);
  reflect_.resize(static_cast<size_t>(rows + 2 * r + 2));
  auto at = [&](int i) { return reflect_[static_cast<size_t>(i + r + 1)]; };

  // Horizontal running sums, four rows at a time (rowSums).
  constexpr int kLanes = 4;
  for (int v0 = 0; v0 < rows; v0 += kLanes) {
    const int lanes = std::min(kLanes, rows - v0);
    const float *s[kLanes];
    float *h[kLanes];
    for (int j = 0; j < lanes; ++j) {
      s[j] = src.ptr<float>(v0 + j);
      h[j] = horiz_.ptr<float>(v0 + j);
    }
    rowSums(s, h, lanes, cols, r);
  }
  // Vertical running sums per column. Reflected row indices for positions -r - 1 .. rows + r.
  for (int i = -r - 1; i <= rows + r; ++i) reflect_[static_cast<size_t>(i + r + 1)] = reflectIndex(i, rows);
  colSum_.assign(static_cast<size_t>(cols), 0.0);
  for (int i = -r; i <= r; ++i) {
    const float *h = horiz_.ptr<float>(at(i));
    for (int u = 0; u < cols; ++u) colSum_[static_cast<size_t>(u)] += h[u];
  }
  const double norm = 1.0 / (static_cast<double>(side) * side);
  for (int v = 0; v < rows; ++v) {
    const float *add = v > 0 ? horiz_.ptr<float>(at(v + r)) : nullptr;
    const float *sub = v > 0 ? horiz_.ptr<float>(at(v - r - 1)) : nullptr;
    columnMean(colSum_.data(), add, sub, dst.ptr<float>(v), cols, norm);
  }
}

void WindowFilter::rowMaskMean(const std::vector<uint8_t> &rowOn, int side, std::vector<float> &mean) {
  CV_Assert(side >= 1 && side % 2 == 1);
  const int rows = static_cast<int>(rowOn.size()), r = side / 2;
  mean.resize(rowOn.size());
  const double norm = 1.0 / (static_cast<double>(side) * side); // as boxMean
  // A row of ones sums to `side` across the window (reflected columns are ones too).
  auto on = [&](int i) { return rowOn[static_cast<size_t>(reflectIndex(i, rows))] ? side : 0; };
  int64_t sum = 0;
  for (int i = -r; i <= r; ++i) sum += on(i);
  for (int v = 0; v < rows; ++v) {
    if (v > 0) sum += on(v + r) - on(v - r - 1);
    mean[static_cast<size_t>(v)] = static_cast<float>(static_cast<double>(sum) * norm);
  }
}

ICI_SIMD_CLONES void WindowFilter::minFilter(cv::Mat &img, int k) {
  CV_Assert(img.type() == CV_32FC1 && k >= 1);
  if (k == 1) return;
  const int rows = img.rows, cols = img.cols, a = k / 2; // window [x − a, x − a + k − 1]
  horiz_.create(rows, cols, CV_32F);
  for (int v = 0; v < rows; ++v) rowMin(img.ptr<float>(v), horiz_.ptr<float>(v), cols, k);
  line_.resize(static_cast<size_t>(cols));
  for (int v = 0; v < rows; ++v) {
    const int lo = std::max(0, v - a), hi = std::min(rows - 1, v - a + k - 1);
    std::copy_n(horiz_.ptr<float>(lo), cols, line_.data());
    for (int i = lo + 1; i <= hi; ++i) columnMin(line_.data(), horiz_.ptr<float>(i), cols);
    std::copy_n(line_.data(), cols, img.ptr<float>(v));
  }
}

} // namespace ici
