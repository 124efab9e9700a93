#pragma once
// The pass/fail decision of one scan against a recipe's tolerances (docs/modbus.md "Recipes and the
// verdict"), computed once per scan from the assembled height and confidence rasters.
//
// The region is a rectangle in the result grid's object coordinates (mm). A cell belongs to it when its
// centre (X0 + j·q, Y0 + i·q) lies inside [x0, x1] × [y0, y1]; the region's cells that lie outside the
// grid were not measured and count as uncovered with confidence 0 (a scan too short for the part cannot
// pass a coverage check). A cell is *valid* when its height is finite and its confidence is at least
// kCoveredConfidence — the cells DESIGN §6 calls covered; heights the regulariser filled in where nothing
// was measured are not judged.
//
// Heights are compared through a robust minimum and maximum: the robustFraction and 1 − robustFraction
// quantiles of the valid heights (nearest rank), so a handful of noisy cells does not fail a good part.
// robustFraction 0 gives the true extremes.
//
// Reentrant: a pure function of its arguments. judge() allocates (one buffer of the region's valid
// heights); it runs once per scan in the output stage, never per frame.

#include <array>
#include <cstddef>
#include <optional>
#include <string>
#include <vector>

#include <opencv2/core.hpp>

#include "core/geometry.h"

namespace ici {

// Confidence at which a cell counts as covered (DESIGN §6, Modbus input 13).
inline constexpr float kCoveredConfidence = 0.1f;

struct Tolerances {
  std::optional<std::array<double, 4>> regionMm; // [x0, y0, x1, y1], x0 < x1, y0 < y1; unset = the whole grid
  std::optional<double> heightMinMm;             // robust minimum of the valid heights ≥ this
  std::optional<double> heightMaxMm;             // robust maximum of the valid heights ≤ this
  double robustFraction = 0.005;                 // of the valid heights ignored at each end, [0, 0.5)
  std::optional<double> coverageMin;             // fraction of the region's cells that are covered ≥ this
  std::optional<double> meanConfidenceMin;       // mean confidence over the region's cells ≥ this

  // Whether anything is checked: without a check there is no verdict (none).
  [[nodiscard]] bool any() const {
    return heightMinMm || heightMaxMm || coverageMin || meanConfidenceMin;
  }
};

enum class VerdictResult : uint16_t { None = 0, Pass = 1, Fail = 2 }; // values are Modbus input 14
const char *verdictName(VerdictResult v);

struct VerdictCheck {
  std::string name; // the tolerance key: height_min_mm, height_max_mm, coverage_min, mean_confidence_min
  double value = 0; // what was measured; NaN when it could not be (no valid height in the region)
  double limit = 0;
  bool ok = false;
};

struct Verdict {
  VerdictResult result = VerdictResult::None;
  std::vector<std::string> reasons; // one per failed check or why the scan could not be judged
  std::vector<VerdictCheck> checks; // in the order above, only the configured ones
  int64_t regionCells = 0;          // cells of the region, inside the grid or not
  int64_t validCells = 0;           // valid cells of the region (see above)
};

// Judges the rasters (CV_32FC1, grid.width × grid.height; height mm with NaN unknown, confidence in
// [0, 1], NaN read as 0) against the tolerances. No check configured → None. Fails with a reason when
// no cell of the region lies in the grid, or a height check finds no valid height.
[[nodiscard]] Verdict judge(const cv::Mat &height, const cv::Mat &confidence, const Grid &grid,
                            const Tolerances &tolerances);

// The verdict of a scan that did not complete: always Fail, because a part that was not measured must
// never pass (docs/modbus.md). The reason reads "scan <status>: <why>" (status failed or aborted, why
// the scan's failure).
[[nodiscard]] Verdict failedScanVerdict(const std::string &status, const std::string &why);

} // namespace ici
