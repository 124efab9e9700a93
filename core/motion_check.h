#pragma once
// The scan checks its own transport against its images (docs/reconstruction.md, "The transport
// check"): early in a scan, the image motion along v between two frames of one light is measured by
// phase correlation and compared with the motion the transport gives, ΔT / p at h = 0. A wrong
// encoder.counts_per_mm, a reversed axis or a camera that does not see the stage it is told about
// would otherwise give a scan "ok" with almost no coverage. Pure functions.

#include <string>

#include <opencv2/core.hpp>

namespace ici {

struct MotionMeasurement {
  double measuredPx = 0.0; // image motion along v, newer against older (+: content moved toward +v)
  double expectedPx = 0.0; // the transport's: ΔT / p
  double response = 0.0;   // phase correlation peak in [0, 1]: how sure the measurement is
  // The peak stands out enough to trust measuredPx (textured frames); otherwise nothing is concluded.
  [[nodiscard]] bool conclusive() const;
  // Disagreement beyond what parallax, jitter and blur can explain: the scan's transport is wrong.
  [[nodiscard]] bool disagrees() const;
  // Two conclusive measurements of different pairs tell the same story: the image motion is the same
  // multiple of the transport's in both (within kRelTol/2). A peak that noise made lands anywhere; the
  // motion of a part's texture repeats. The check concludes only on two that agree.
  [[nodiscard]] bool agreesWith(const MotionMeasurement &other) const;
};

// older, newer: CV_32F frames of one light (same size), rows [rowLo, rowHi) finite in both.
// expectedPx: the transport's motion between them. Allocates (scan start only).
MotionMeasurement measureMotion(const cv::Mat &older, const cv::Mat &newer, int rowLo, int rowHi, double expectedPx);

// The reason a scan is refused, with both numbers and what to check.
std::string motionDisagreement(const MotionMeasurement &m, int light, int64_t olderIndex, int64_t newerIndex,
                               double transportDeltaMm, double pixelPitchMm);

} // namespace ici
