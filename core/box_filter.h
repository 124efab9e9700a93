#pragma once
// Window filters for the matcher that allocate nothing once warm: cv::boxFilter and cv::erode build a
// filter engine (and its buffers) on every call, thousands of times per frame. Both are separable and
// computed with running sums/minima over reused rows. Thread-bound: one instance per matcher.

#include <cstdint>
#include <vector>

#include <opencv2/core.hpp>

namespace ici {

// cv::BORDER_REFLECT index of position i in [0, n) (fedcba|abcdefgh|hgfedcb), reflected as often as needed.
int reflectIndex(int i, int n);

class WindowFilter {
public:
  // dst = mean of src over a side × side window centred on each pixel, borders reflected
  // (cv::BORDER_REFLECT: fedcba|abcdefgh|hgfedcb). src, dst: CV_32FC1; dst (re)allocated only when
  // its size differs; dst may not alias src.
  void boxMean(const cv::Mat &src, cv::Mat &dst, int side);
  // In place: each pixel becomes the minimum over a k × k window whose anchor is at (k/2, k/2)
  // (cv::erode with a rectangle, pixels outside the image ignored).
  void minFilter(cv::Mat &img, int k);

  // The row kernels of the two filters, for callers that stream an image row by row (the matcher's
  // integer search streams the minimum). boxMean and minFilter are built from them, so a streamed result
  // equals theirs bit for bit.
  // Horizontal pass of boxMean on n rows (up to 4 advance side by side): dst[j][u] = Σ src[j][u + i] over
  // |i| ≤ r, borders reflected, as one running sum in double per row, rounded to float.
  void rowSums(const float *const *src, float *const *dst, int n, int cols, int r);
  // Horizontal pass of minFilter: dst[u] = min of src over [u − k/2, u − k/2 + k − 1] ∩ [0, cols), folded
  // in increasing index order. dst may not alias src.
  static void rowMin(const float *src, float *dst, int cols, int k);
  // Vertical pass of boxMean, one row: colSum[u] += add[u] − sub[u] in double (no step when add is null:
  // the first row, whose sums the caller starts), then mean[u] = colSum[u] · norm rounded to float.
  static void columnMean(double *colSum, const float *add, const float *sub, float *mean, int cols, double norm);
  // Vertical pass of minFilter, one row: out[u] = std::min(out[u], h[u]).
  static void columnMin(float *out, const float *h, int cols);
  // The whole vertical pass in one: out[u] = the minimum over in[0..n)[u], folded in order.
  static void columnMinOf(float *out, const float *const *in, int n, int cols);

private:
  cv::Mat horiz_;             // horizontal pass
  std::vector<double> colSum_; // vertical running sums
  std::vector<int> reflect_;  // reflected index table
  std::vector<int> rowReflect_; // rowSums' reflected column table, for rowReflectCols_ and rowReflectR_
  int rowReflectCols_ = -1, rowReflectR_ = -1;
  std::vector<const float *> rowsIn_; // minFilter: the rows of one vertical pass
};

} // namespace ici
