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

namespace {
// out[u] = min over the n rows (n known at compile time: one pass, the taps unrolled).
template <int N>
inline __attribute__((always_inline)) void minOfRows(float *__restrict out, const float *const *in, int cols) {
  const float *__restrict r[N];
  for (int i = 0; i < N; ++i) r[i] = in[i];
  for (int u = 0; u < cols; ++u) {
    float m = r[0][u];
    for (int i = 1; i < N; ++i) m = std::min(m, r[i][u]);
    out[u] = m;
  }
}
// out[u] = min of s[u .. u + N − 1].
template <int N>
inline __attribute__((always_inline)) void minOfTaps(float *__restrict out, const float *__restrict s, int cols) {
  for (int u = 0; u < cols; ++u) {
    float m = s[u];
    for (int i = 1; i < N; ++i) m = std::min(m, s[u + i]);
    out[u] = m;
  }
}
} // namespace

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
  const int n = uHi - uLo;
  const float *t = s + uLo - a;
  switch (uHi > uLo ? k : 0) {
  case 0: break;
  case 1: std::copy_n(t, n, h + uLo); break;
  case 2: minOfTaps<2>(h + uLo, t, n); break;
  case 3: minOfTaps<3>(h + uLo, t, n); break;
  case 4: minOfTaps<4>(h + uLo, t, n); break;
  case 5: minOfTaps<5>(h + uLo, t, n); break;
  case 6: minOfTaps<6>(h + uLo, t, n); break;
  case 7: minOfTaps<7>(h + uLo, t, n); break;
  default:
    std::copy_n(t, n, h + uLo);
    for (int i = 1; i < k; ++i) columnMin(h + uLo, t + i, n);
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


ICI_SIMD_CLONES void WindowFilter::columnMinOf(float *out, const float *const *in, int n, int cols) {
  switch (n) {
  case 1: std::copy_n(in[0], cols, out); return;
  case 2: return minOfRows<2>(out, in, cols);
  case 3: return minOfRows<3>(out, in, cols);
  case 4: return minOfRows<4>(out, in, cols);
  case 5: return minOfRows<5>(out, in, cols);
  case 6: return minOfRows<6>(out, in, cols);
  case 7: return minOfRows<7>(out, in, cols);
  default: break;
  }
  std::copy_n(in[0], cols, out);
  for (int i = 1; i < n; ++i) columnMin(out, in[i], cols);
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

ICI_SIMD_CLONES void WindowFilter::minFilter(cv::Mat &img, int k) {
  CV_Assert(img.type() == CV_32FC1 && k >= 1);
  if (k == 1) return;
  const int rows = img.rows, cols = img.cols, a = k / 2; // window [x − a, x − a + k − 1]
  horiz_.create(rows, cols, CV_32F);
  for (int v = 0; v < rows; ++v) rowMin(img.ptr<float>(v), horiz_.ptr<float>(v), cols, k);
  for (int v = 0; v < rows; ++v) {
    const int lo = std::max(0, v - a), hi = std::min(rows - 1, v - a + k - 1);
    rowsIn_.clear();
    for (int i = lo; i <= hi; ++i) rowsIn_.push_back(horiz_.ptr<float>(i));
    columnMinOf(img.ptr<float>(v), rowsIn_.data(), hi - lo + 1, cols); // row v's own input is in horiz_
  }
}

} // namespace ici
