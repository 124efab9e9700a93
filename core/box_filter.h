#pragma once
// Window filters for the matcher that allocate nothing once warm: cv::boxFilter and cv::erode build a
// filter engine (and its buffers) on every call, thousands of times per frame. Both are separable and
// computed pass by pass over reused rows. Thread-bound: one instance per matcher.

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
  // boxMean one row at a time, for callers that consume the rows as they come (the matcher's
  // refinement): startBoxMean, then nextBoxMean once per row of src, top to bottom, each writing
  // src.cols means. The same values as boxMean, bit for bit (boxMean is built from them). startBoxMean
  // reads source rows 0 .. side/2 and the call for row v rows up to v + side/2 (every row, near the
  // bottom), so a caller may fill src as it goes: a row may be written until it is first read and must
  // not change after. src must stay valid until the last row; another startBoxMean (or boxMean) starts
  // over.
  void startBoxMean(const cv::Mat &src, int side);
  void nextBoxMean(float *mean);
  // In place: each pixel becomes the minimum over a k × k window whose anchor is at (k/2, k/2)
  // (cv::erode with a rectangle, pixels outside the image ignored). img: CV_16UC1, or CV_32SC1 read as
  // unsigned (the matcher's window keys).
  void minFilter(cv::Mat &img, int k);

  // Its two passes, for callers that stream an image row by row (the matcher's integer search): minFilter
  // is built from them. Horizontal: dst[u] = min of src over [u − k/2, u − k/2 + k − 1] ∩ [0, cols); dst
  // may not alias src. Vertical: out[u] = min over in[0..n)[u].
  static void rowMin(const uint16_t *src, uint16_t *dst, int cols, int k);
  static void rowMin(const uint32_t *src, uint32_t *dst, int cols, int k);
  // rowMin on a padded row: src[−k/2, 0) and src[cols, cols + k − 1 − k/2) readable and holding the
  // largest value, so no window is clipped and the loop runs over whole vectors from column 0 (with dst
  // aligned, every store is).
  static void rowMinPadded(const uint16_t *src, uint16_t *dst, int cols, int k);
  static void rowMinPadded(const uint32_t *src, uint32_t *dst, int cols, int k);
  static void columnMin(uint16_t *out, const uint16_t *const *in, int n, int cols);
  static void columnMin(uint32_t *out, const uint32_t *const *in, int n, int cols);

private:
  // boxMean's passes. Horizontal, one row: dst[u] = Σ src[u + i] over |i| ≤ r, borders reflected, each
  // window summed afresh in float (no running sum, so no drift along the row).
  void rowSums(const float *src, float *dst, int cols, int r);
  // Vertical, one row: colSum[u] += add[u] − sub[u] in double (no step when add is null: the first row,
  // whose sums the caller starts), then mean[u] = colSum[u] · norm rounded to float.
  static void columnMean(double *colSum, const float *add, const float *sub, float *mean, int cols, double norm);

  // The box mean in progress: its source, radius, next row and 1 / side².
  struct BoxStream {
    cv::Mat src;
    int r = 0;
    int next = 0;
    double norm = 1.0;
  };
  // The row of the box mean's source at reflected position i (−r − 1 ≤ i ≤ rows + r).
  [[nodiscard]] int reflectedRow(int i) const { return reflect_[static_cast<size_t>(i + box_.r + 1)]; }
  // The horizontal sums of source row `row`, from the ring (made there if it does not hold them).
  const float *horizontal(int row);

  BoxStream box_;
  cv::Mat horiz_;             // minFilter: horizontal pass
  std::vector<float> ring_;    // boxMean: horizontal sums of the last side + 1 rows
  std::vector<int> ringTag_;   // ... the source row each ring slot holds (−1: none)
  std::vector<double> colSum_; // vertical running sums
  std::vector<int> reflect_;  // reflected index table
  std::vector<int> rowReflect_; // rowSums' reflected column table, for rowReflectCols_ and rowReflectR_
  std::vector<float> padded_;   // rowSums: one row with its reflected borders
  int rowReflectCols_ = -1, rowReflectR_ = -1;
  std::vector<const uint16_t *> rows16_; // minFilter: the rows of one vertical pass
  std::vector<const uint32_t *> rows32_;
};

} // namespace ici
