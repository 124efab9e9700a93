#pragma once
// Ground truth of a simulated scan: SCAN/truth/height.tiff + SCAN/truth/truth.yaml (docs/formats.md).
// Written by ici-sim, read by ici-eval.

#include <array>
#include <filesystem>
#include <string>
#include <vector>

#include <opencv2/core.hpp>

#include "core/geometry.h"

namespace ici {

// An axis-aligned rectangle on the object, mm: [x0, y0, x1, y1] (corners in any order).
using RectMm = std::array<double, 4>;

// A height step with known depth: median(height over reference) − median(height over floor) = depthMm.
struct TruthStep {
  std::string name;
  double depthMm = 0.0;
  RectMm floorMm{};
  std::vector<RectMm> referenceMm;
};

struct Truth {
  Grid grid;                // raster geometry of height (DESIGN §3 convention)
  cv::Mat height;           // CV_32FC1 mm, NaN where undefined
  std::string scene;        // scene name, informative
  double heightMinMm = 0.0; // height_range_mm: the range the scene spans, used to size matchers
  double heightMaxMm = 0.0;
  std::vector<TruthStep> steps;
};

// Writes truthDir/height.tiff then truthDir/truth.yaml (last, atomically). Throws std::invalid_argument
// on inconsistent input.
void writeTruth(const std::filesystem::path &truthDir, const Truth &truth);
// Reads truthDir/truth.yaml and truthDir/height.tiff. Throws FormatError naming file, line and field.
Truth readTruth(const std::filesystem::path &truthDir);
// Parses truth.yaml text (no raster).
Truth parseTruthYaml(const std::string &text, const std::string &fileName);
std::string formatTruthYaml(const Truth &truth);

} // namespace ici
