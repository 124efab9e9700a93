#pragma once
// The result of a scan (DESIGN §3) as plain values: the fused rasters, one pair of planes per light and
// the summary. Reading and writing a result directory live in core/io/result_io.h.

#include <map>
#include <string>
#include <vector>

#include <opencv2/core.hpp>

#include "core/geometry.h"

namespace ici {

struct LightPlanes {
  std::string name;
  cv::Mat height;     // CV_32FC1 mm, NaN unknown
  cv::Mat confidence; // CV_32FC1 [0,1]
};

struct Result {
  Grid grid;
  cv::Mat height;     // CV_32FC1, mm, NaN where unknown
  cv::Mat confidence; // CV_32FC1 in [0, 1]
  cv::Mat texture;    // CV_8UC1
  cv::Mat normals;    // CV_32FC3 (nx, ny, nz), optional (empty when not computed)
  std::vector<LightPlanes> lights;
  // Flat key → value summary statistics written under `summary:` in result.yaml (numbers as text).
  std::map<std::string, std::string> summary;
  std::string status = "ok"; // "ok" or "failed"; a failed result is never reported as good
  std::string failure;       // reason when status == "failed"
};

inline constexpr int kMaxGridSide = 1 << 16; // per side of a result raster

} // namespace ici
