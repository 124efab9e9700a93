#pragma once
// The result of a scan (DESIGN §3) as plain values: the fused rasters, one pair of planes per light and
// the summary. Reading and writing a result directory live in core/io/result_io.h.

#include <map>
#include <optional>
#include <string>
#include <string_view>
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

// The items of a summary value written as a bracketed list ("[1, 2, 4, 8]"), each without its spaces;
// nullopt for any other text. result.yaml and scan.json write a list whose items are all numbers as a list.
inline std::optional<std::vector<std::string_view>> summaryListItems(std::string_view v) {
  if (v.size() < 2 || v.front() != '[' || v.back() != ']') return std::nullopt;
  std::vector<std::string_view> items;
  for (std::string_view rest = v.substr(1, v.size() - 2); !rest.empty();) {
    const size_t comma = rest.find(',');
    std::string_view item = rest.substr(0, comma);
    while (!item.empty() && item.front() == ' ') item.remove_prefix(1);
    while (!item.empty() && item.back() == ' ') item.remove_suffix(1);
    items.push_back(item);
    rest = comma == std::string_view::npos ? std::string_view() : rest.substr(comma + 1);
  }
  return items;
}

} // namespace ici
