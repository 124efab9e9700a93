#include "core/box_filter.h"

#include <algorithm>

#include "core/simd_clones.h"

namespace ici {

int reflectIndex(int i, int n) {
  if (n == 1) return 0;
  while (i < 0 || i >= n) i = i < 0 ? -i - 1 : 2 * n - i - 1;
  return i;
}

namespace {
// dst[u] = Σ_{|j| ≤ R} s[u + j] over a padded row (s valid on [−R, cols + R)), in float: each window
// summed afresh, so nothing accumulates along the row, and the taps unrolled so the loop vectorises.
template <int R>
inline __attribute__((always_inline)) void tapSums(const float *__restrict s, float *__restrict dst, int cols) {
  for (int u = 0; u < cols; ++u) {
    float acc = s[u - R];
    for (int j = -R + 1; j <= R; ++j) acc += s[u + j];
    dst[u] = acc;
  }
}

// The same for any radius r over n windows (s valid on [−r, n + r)): unrolled up to 7, the taps in the
// same order beyond.
inline __attribute__((always_inline)) void windowSums(const float *__restrict s, float *__restrict dst, int n, int r) {
  switch (r) {
  case 0: std::copy_n(s, n, dst); break;
  case 1: tapSums<1>(s, dst, n); break;
  case 2: tapSums<2>(s, dst, n); break;
  case 3: tapSums<3>(s, dst, n); break;
  case 4: tapSums<4>(s, dst, n); break;
  case 5: tapSums<5>(s, dst, n); break;
  case 6: tapSums<6>(s, dst, n); break;
  case 7: tapSums<7>(s, dst, n); break;
  default:
    std::copy_n(s - r, n, dst);
    for (int i = -r + 1; i <= r; ++i)
      for (int u = 0; u < n; ++u) dst[u] += s[u + i];
  }
}
} // namespace

ICI_SIMD_CLONES void WindowFilter::rowSums(const float *src, float *dst, int cols, int r) {
  if (cols != rowReflectCols_ || r != rowReflectR_) {
    // Reflected column indices for positions -r - 1 .. cols + r.
    rowReflect_.resize(static_cast<size_t>(cols + 2 * r + 2));
    for (int i = -r - 1; i <= cols + r; ++i) rowReflect_[static_cast<size_t>(i + r + 1)] = reflectIndex(i, cols);
    rowReflectCols_ = cols;
    rowReflectR_ = r;
  }
  const int *table = rowReflect_.data() + r + 1;
  constexpr int kEdgeR = 7; // radii whose border windows fit a short buffer
  if (r <= kEdgeR && cols >= 2 * r) {
    // The interior windows straight from the row; each border's from a short copy with its reflection.
    // The same taps in the same order as over the whole padded row.
    float edge[3 * kEdgeR];
    windowSums(src + r, dst + r, cols - 2 * r, r);
    // Columns −r .. 2r − 1 for the first r windows.
    for (int i = -r; i < 2 * r; ++i) edge[i + r] = src[table[i]];
    windowSums(edge + r, dst, r, r);
    // Columns cols − 2r .. cols + r − 1 for the last r windows.
    for (int i = 0; i < 3 * r; ++i) edge[i] = src[table[cols - 2 * r + i]];
    windowSums(edge + r, dst + cols - r, r, r);
    return;
  }
  padded_.resize(static_cast<size_t>(cols + 2 * r));
  float *pad = padded_.data() + r;
  // The row with its reflected borders, then every window's sum.
  std::copy_n(src, cols, pad);
  for (int i = 1; i <= r; ++i) {
    pad[-i] = src[table[-i]];
    pad[cols - 1 + i] = src[table[cols - 1 + i]];
  }
  windowSums(pad, dst, cols, r);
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

void WindowFilter::boxMean(const cv::Mat &src, cv::Mat &dst, int side) {
  CV_Assert(src.data != dst.data);
  dst.create(src.rows, src.cols, CV_32F);
  startBoxMean(src, side);
  for (int v = 0; v < src.rows; ++v) nextBoxMean(dst.ptr<float>(v));
}

const float *WindowFilter::horizontal(int row) {
  // The horizontal sums (rowSums) of the rows the vertical pass needs, made as it needs them into a ring
  // of side + 1 rows tagged with their source row, so they are read back from cache. A row the ring no
  // longer holds (a reflected row near the bottom) is made again. The two rows one step reads never
  // share a slot: they are 2r + 1 rows apart inside the image and 1 to 2r apart where one is reflected
  // (checked in nextBoxMean).
  const auto ringRows = static_cast<size_t>(2 * box_.r + 2);
  const auto slot = static_cast<size_t>(row) % ringRows;
  float *h = ring_.data() + slot * static_cast<size_t>(box_.src.cols);
  if (ringTag_[slot] != row) {
    rowSums(box_.src.ptr<float>(row), h, box_.src.cols, box_.r);
    ringTag_[slot] = row;
  }
  return h;
}

void WindowFilter::startBoxMean(const cv::Mat &src, int side) {
  CV_Assert(src.type() == CV_32FC1 && side >= 1 && side % 2 == 1);
  const int rows = src.rows, cols = src.cols, r = side / 2;
  box_ = BoxStream{.src = src, .r = r, .next = 0, .norm = 1.0 / (static_cast<double>(side) * side)};
  reflect_.resize(static_cast<size_t>(rows + 2 * r + 2));
  for (int i = -r - 1; i <= rows + r; ++i) reflect_[static_cast<size_t>(i + r + 1)] = reflectIndex(i, rows);
  const auto len = static_cast<size_t>(cols);
  ring_.resize(len * static_cast<size_t>(side + 1));
  ringTag_.assign(static_cast<size_t>(side + 1), -1);
  // Vertical running sums per column, over reflected row indices −r − 1 .. rows + r.
  colSum_.assign(len, 0.0);
  for (int i = -r; i <= r; ++i) {
    const float *h = horizontal(reflectedRow(i));
    for (size_t u = 0; u < len; ++u) colSum_[u] += h[u];
  }
}

ICI_SIMD_CLONES void WindowFilter::nextBoxMean(float *mean) {
  const int v = box_.next++, r = box_.r;
  CV_Assert(v < box_.src.rows);
  const float *sub = nullptr, *add = nullptr;
  if (v > 0) {
    const int out = reflectedRow(v - r - 1);
    sub = horizontal(out);
    add = horizontal(reflectedRow(v + r));
    CV_Assert(ringTag_[static_cast<size_t>(out) % static_cast<size_t>(2 * r + 2)] == out);
  }
  columnMean(colSum_.data(), add, sub, mean, box_.src.cols, box_.norm);
}

namespace {
// The k × k minimum's passes on unsigned integers (a minimum is exact in any order: any grouping gives
// the same result). Interior columns tap by tap over the row, the taps unrolled where k is small, so the
// loops vectorise; border columns one by one.
template <class T, int K>
inline __attribute__((always_inline)) void minTaps(T *__restrict dst, const T *__restrict s, int n) {
  for (int u = 0; u < n; ++u) {
    T m = s[u];
    for (int i = 1; i < K; ++i) m = std::min(m, s[u + i]);
    dst[u] = m;
  }
}
// dst[u] = min of s[u .. u + k − 1], u in [0, n).
template <class T> inline __attribute__((always_inline)) void minTapsAny(T *dst, const T *s, int n, int k) {
  switch (n > 0 ? k : 0) {
  case 0: break;
  case 1: std::copy_n(s, n, dst); break;
  case 2: minTaps<T, 2>(dst, s, n); break;
  case 3: minTaps<T, 3>(dst, s, n); break;
  case 4: minTaps<T, 4>(dst, s, n); break;
  case 5: minTaps<T, 5>(dst, s, n); break;
  case 6: minTaps<T, 6>(dst, s, n); break;
  case 7: minTaps<T, 7>(dst, s, n); break;
  default:
    std::copy_n(s, n, dst);
    for (int i = 1; i < k; ++i)
      for (int u = 0; u < n; ++u) dst[u] = std::min(dst[u], s[u + i]);
  }
}
template <class T> inline __attribute__((always_inline)) void rowMinAny(const T *s, T *h, int cols, int k) {
  const int a = k / 2; // window [x − a, x − a + k − 1]
  const int uLo = std::min(a, cols), uHi = std::max(uLo, cols - k + a + 1);
  auto border = [&](int u) {
    const int lo = std::max(0, u - a), hi = std::min(cols - 1, u - a + k - 1);
    T m = s[lo];
    for (int i = lo + 1; i <= hi; ++i) m = std::min(m, s[i]);
    h[u] = m;
  };
  for (int u = 0; u < uLo; ++u) border(u);
  minTapsAny(h + uLo, s + uLo - a, uHi - uLo, k);
  for (int u = uHi; u < cols; ++u) border(u);
}
template <class T, int N>
inline __attribute__((always_inline)) void minRows(T *__restrict out, const T *const *in, int cols) {
  const T *__restrict r[N];
  for (int i = 0; i < N; ++i) r[i] = in[i];
  for (int u = 0; u < cols; ++u) {
    T m = r[0][u];
    for (int i = 1; i < N; ++i) m = std::min(m, r[i][u]);
    out[u] = m;
  }
}
template <class T> inline __attribute__((always_inline)) void columnMinAny(T *out, const T *const *in, int n, int cols) {
  switch (n) {
  case 1: std::copy_n(in[0], cols, out); return;
  case 2: return minRows<T, 2>(out, in, cols);
  case 3: return minRows<T, 3>(out, in, cols);
  case 4: return minRows<T, 4>(out, in, cols);
  case 5: return minRows<T, 5>(out, in, cols);
  case 6: return minRows<T, 6>(out, in, cols);
  case 7: return minRows<T, 7>(out, in, cols);
  default: break;
  }
  std::copy_n(in[0], cols, out);
  for (int i = 1; i < n; ++i)
    for (int u = 0; u < cols; ++u) out[u] = std::min(out[u], in[i][u]);
}
template <class T> void minFilterOf(cv::Mat &img, int k, cv::Mat &horiz, std::vector<const T *> &rowsIn) {
  const int rows = img.rows, cols = img.cols, a = k / 2;
  horiz.create(rows, cols, img.type());
  for (int v = 0; v < rows; ++v) WindowFilter::rowMin(img.ptr<T>(v), horiz.ptr<T>(v), cols, k);
  for (int v = 0; v < rows; ++v) {
    const int lo = std::max(0, v - a), hi = std::min(rows - 1, v - a + k - 1);
    rowsIn.clear();
    for (int i = lo; i <= hi; ++i) rowsIn.push_back(horiz.ptr<T>(i));
    WindowFilter::columnMin(img.ptr<T>(v), rowsIn.data(), hi - lo + 1, cols);
  }
}
} // namespace

ICI_SIMD_CLONES void WindowFilter::rowMin(const uint16_t *s, uint16_t *h, int cols, int k) { rowMinAny(s, h, cols, k); }
ICI_SIMD_CLONES void WindowFilter::rowMin(const uint32_t *s, uint32_t *h, int cols, int k) { rowMinAny(s, h, cols, k); }
ICI_SIMD_CLONES void WindowFilter::rowMinPadded(const uint16_t *s, uint16_t *h, int cols, int k) {
  minTapsAny(h, s - k / 2, cols, k);
}
ICI_SIMD_CLONES void WindowFilter::rowMinPadded(const uint32_t *s, uint32_t *h, int cols, int k) {
  minTapsAny(h, s - k / 2, cols, k);
}
ICI_SIMD_CLONES void WindowFilter::columnMin(uint16_t *out, const uint16_t *const *in, int n, int cols) {
  columnMinAny(out, in, n, cols);
}
ICI_SIMD_CLONES void WindowFilter::columnMin(uint32_t *out, const uint32_t *const *in, int n, int cols) {
  columnMinAny(out, in, n, cols);
}

void WindowFilter::minFilter(cv::Mat &img, int k) {
  CV_Assert((img.type() == CV_16UC1 || img.type() == CV_32SC1) && k >= 1);
  if (k == 1) return;
  if (img.type() == CV_16UC1)
    minFilterOf<uint16_t>(img, k, horiz_, rows16_);
  else
    minFilterOf<uint32_t>(img, k, horiz_, rows32_);
}

} // namespace ici
