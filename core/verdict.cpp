#include "core/verdict.h"

#include <algorithm>
#include <cmath>
#include <limits>

#include <fmt/format.h>

namespace ici {

namespace {

// Index range [first, last] of the cells whose centres lie in [loMm, hiMm] along one axis; may reach
// outside the grid (first > last when the range holds no centre). A centre exactly on an edge belongs
// to the region; the tolerance absorbs the rounding of mm → cell.
struct Span {
  int64_t first = 0, last = -1;
  [[nodiscard]] int64_t count() const { return std::max<int64_t>(0, last - first + 1); }
};

Span spanOf(double loCell, double hiCell) {
  constexpr double kEdge = 1e-9;
  constexpr double kFar = 1e12; // far beyond kMaxGridSide, well inside int64
  return {static_cast<int64_t>(std::ceil(std::clamp(loCell - kEdge, -kFar, kFar))),
          static_cast<int64_t>(std::floor(std::clamp(hiCell + kEdge, -kFar, kFar)))};
}

} // namespace

const char *verdictName(VerdictResult v) {
  switch (v) {
  case VerdictResult::None: return "none";
  case VerdictResult::Pass: return "pass";
  case VerdictResult::Fail: return "fail";
  }
  return "none";
}

Verdict judge(const cv::Mat &height, const cv::Mat &confidence, const Grid &grid, const Tolerances &t) {
  Verdict v;
  if (!t.any()) return v;

  Span cols{0, grid.width - 1}, rows{0, grid.height - 1};
  if (t.regionMm && grid.pitchMm > 0) {
    const auto &r = *t.regionMm;
    cols = spanOf(grid.colOf(r[0]), grid.colOf(r[2]));
    rows = spanOf(grid.rowOf(r[1]), grid.rowOf(r[3]));
  }
  v.regionCells = cols.count() * rows.count();
  // The part of the region inside the grid (and inside the rasters, should they be smaller).
  const int width = std::min({grid.width, height.cols, confidence.cols});
  const int heightRows = std::min({grid.height, height.rows, confidence.rows});
  const int64_t c0 = std::max<int64_t>(cols.first, 0), c1 = std::min<int64_t>(cols.last, width - 1);
  const int64_t r0 = std::max<int64_t>(rows.first, 0), r1 = std::min<int64_t>(rows.last, heightRows - 1);

  // One pass over the region: confidence sum, covered cells, valid heights.
  double sumConf = 0;
  int64_t covered = 0;
  std::vector<float> valid;
  if (c0 <= c1 && r0 <= r1) valid.reserve(static_cast<size_t>((c1 - c0 + 1) * (r1 - r0 + 1)));
  for (int64_t r = r0; r <= r1 && c0 <= c1; ++r) {
    const float *h = height.ptr<float>(static_cast<int>(r));
    const float *k = confidence.ptr<float>(static_cast<int>(r));
    for (int64_t c = c0; c <= c1; ++c) {
      const float conf = std::isfinite(k[c]) ? k[c] : 0.0f;
      sumConf += conf;
      if (conf < kCoveredConfidence) continue;
      ++covered;
      if (std::isfinite(h[c])) valid.push_back(h[c]);
    }
  }
  v.validCells = static_cast<int64_t>(valid.size());

  // A region without a cell in the grid was not measured at all: no check may pass it.
  if (c0 > c1 || r0 > r1) {
    v.result = VerdictResult::Fail;
    v.reasons.push_back(t.regionMm ? fmt::format("region_mm [{}, {}, {}, {}] holds no cell of the result grid",
                                                 (*t.regionMm)[0], (*t.regionMm)[1], (*t.regionMm)[2],
                                                 (*t.regionMm)[3])
                                   : std::string("the result grid is empty"));
    return v;
  }

  double robustMin = std::numeric_limits<double>::quiet_NaN(), robustMax = robustMin;
  if (!valid.empty() && (t.heightMinMm || t.heightMaxMm)) {
    const size_t n = valid.size();
    const auto low = static_cast<size_t>(std::lround(std::clamp(t.robustFraction, 0.0, 0.5) * double(n - 1)));
    const size_t high = n - 1 - std::min(low, n - 1);
    std::nth_element(valid.begin(), valid.begin() + static_cast<std::ptrdiff_t>(low), valid.end());
    robustMin = valid[low];
    std::nth_element(valid.begin(), valid.begin() + static_cast<std::ptrdiff_t>(high), valid.end());
    robustMax = valid[high];
  }

  const auto cells = static_cast<double>(v.regionCells);
  auto check = [&](const char *name, double value, double limit, bool ok, const std::string &failure) {
    v.checks.push_back({name, value, limit, ok});
    if (!ok) v.reasons.push_back(failure);
  };
  if (t.heightMinMm) {
    const double lim = *t.heightMinMm;
    check("height_min_mm", robustMin, lim, robustMin >= lim, // false for NaN
          std::isnan(robustMin) ? "height_min_mm: no valid height in the region"
                                : fmt::format("height_min_mm: robust minimum {:.4f} mm < {:.4f} mm", robustMin, lim));
  }
  if (t.heightMaxMm) {
    const double lim = *t.heightMaxMm;
    check("height_max_mm", robustMax, lim, robustMax <= lim,
          std::isnan(robustMax) ? "height_max_mm: no valid height in the region"
                                : fmt::format("height_max_mm: robust maximum {:.4f} mm > {:.4f} mm", robustMax, lim));
  }
  if (t.coverageMin) {
    const double value = static_cast<double>(covered) / cells, lim = *t.coverageMin;
    check("coverage_min", value, lim, value >= lim, fmt::format("coverage_min: coverage {:.4f} < {:.4f}", value, lim));
  }
  if (t.meanConfidenceMin) {
    const double value = sumConf / cells, lim = *t.meanConfidenceMin;
    check("mean_confidence_min", value, lim, value >= lim,
          fmt::format("mean_confidence_min: mean confidence {:.4f} < {:.4f}", value, lim));
  }
  v.result = v.reasons.empty() ? VerdictResult::Pass : VerdictResult::Fail;
  return v;
}

Verdict failedScanVerdict(const std::string &status, const std::string &why) {
  Verdict v;
  v.result = VerdictResult::Fail;
  v.reasons.push_back("scan " + status + ": " + why);
  return v;
}

} // namespace ici
