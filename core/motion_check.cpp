#include "core/motion_check.h"

#include <algorithm>
#include <cmath>

#include <fmt/format.h>
#include <opencv2/imgproc.hpp>

namespace ici {

namespace {

constexpr double kMinResponse = 0.05; // below: texture too weak or too periodic for one clear peak
constexpr double kAbsTolPx = 3.0;     // sub-pixel noise and blur; parallax and jitter scale with the motion
constexpr double kRelTol = 0.5;       // a wrong counts_per_mm is off by factors, not by per cent
constexpr double kMinMotionPx = 0.5;  // the transport's motion below which nothing is concluded
constexpr int kMaxCols = 768;         // the middle columns suffice, and keep the FFT small
constexpr double kMinContrast = 0.004; // std of the normalised intensity: about one grey level
// What does not move with the object is smooth: the frame's mean under the Hanning window (whose spectrum
// then correlates with itself at 0 px), the lights' shading across the field, vignetting. The part's
// texture is not. Only what a Gaussian of this σ (px) does not keep is correlated: on a part without
// texture the static part would otherwise give a repeatable peak at 0 px and refuse a correct transport.
constexpr double kHighPassSigmaPx = 6.0;

} // namespace

// A transport that stands still is the encoder's to judge (frozen, stopped: docs/encoder.md), with a
// more specific reason than this check could give.
bool MotionMeasurement::conclusive() const {
  return std::isfinite(measuredPx) && response >= kMinResponse && std::abs(expectedPx) >= kMinMotionPx;
}

bool MotionMeasurement::agreesWith(const MotionMeasurement &other) const {
  if (!conclusive() || !other.conclusive()) return false;
  return std::abs(measuredPx / expectedPx - other.measuredPx / other.expectedPx) <= 0.5 * kRelTol;
}

bool MotionMeasurement::disagrees() const {
  return conclusive() && std::abs(measuredPx - expectedPx) > std::max(kAbsTolPx, kRelTol * std::abs(expectedPx));
}

MotionMeasurement measureMotion(const cv::Mat &older, const cv::Mat &newer, int rowLo, int rowHi, double expectedPx) {
  CV_Assert(older.type() == CV_32F && newer.type() == CV_32F && older.size() == newer.size());
  MotionMeasurement m;
  m.expectedPx = expectedPx;
  m.measuredPx = NAN;
  rowLo = std::clamp(rowLo, 0, older.rows);
  rowHi = std::clamp(rowHi, rowLo, older.rows);
  const int cols = std::min(kMaxCols, older.cols);
  const int c0 = (older.cols - cols) / 2;
  // Phase correlation finds shifts up to half the window: a window this small tells nothing.
  if (rowHi - rowLo < 16 || cols < 16) return m;
  const cv::Rect roi(c0, rowLo, cols, rowHi - rowLo);
  cv::Mat a, b, window;
  older(roi).copyTo(a);
  newer(roi).copyTo(b);
  cv::patchNaNs(a, 0.0);
  cv::patchNaNs(b, 0.0);
  for (cv::Mat *img : {&a, &b}) {
    cv::Mat smooth;
    cv::GaussianBlur(*img, smooth, cv::Size(), kHighPassSigmaPx, kHighPassSigmaPx, cv::BORDER_REFLECT);
    *img -= smooth;
  }
  // A flat frame has no motion to see; its correlation peak would be noise.
  cv::Scalar meanA, sdA, meanB, sdB;
  cv::meanStdDev(a, meanA, sdA);
  cv::meanStdDev(b, meanB, sdB);
  if (sdA[0] < kMinContrast || sdB[0] < kMinContrast) return m;
  cv::createHanningWindow(window, a.size(), CV_32F);
  double response = 0.0;
  const cv::Point2d shift = cv::phaseCorrelate(a, b, window, &response);
  m.response = response;
  m.measuredPx = shift.y;
  return m;
}

std::string motionDisagreement(const MotionMeasurement &m, int light, int64_t olderIndex, int64_t newerIndex,
                               double transportDeltaMm, double pixelPitchMm) {
  return fmt::format("the transport disagrees with the images: between frames {} and {} (light {}) the image moved "
                     "{:.1f} px along v, the transport says {:.1f} px ({:.4f} mm at {:.4f} mm/px); check "
                     "encoder.counts_per_mm, the transport axis' direction and that the camera sees the stage "
                     "it is told about",
                     olderIndex, newerIndex, light, m.measuredPx, m.expectedPx, transportDeltaMm, pixelPitchMm);
}

} // namespace ici
