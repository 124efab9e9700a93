#pragma once
// The result directory of DESIGN §3.

#include <filesystem>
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

// Writes OUT/height.tiff, confidence.tiff, texture.png, normals.tiff (if any), lights/, result.yaml.
// result.yaml is written last, so its presence marks a complete directory.
void writeResult(const std::filesystem::path &out, const Result &result);
// Reads a result directory. Throws FormatError naming the file.
Result readResult(const std::filesystem::path &dir);
// Parses result.yaml text (grid, status, failure, light names, summary; no rasters).
Result parseResultYaml(const std::string &text, const std::string &fileName);

} // namespace ici
