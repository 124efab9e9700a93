#pragma once
// preview.png of a result directory (DESIGN §3): what a person opens first. Three panels side by side,
// at the grid's resolution or decimated by a whole factor: the height colour-coded (turbo) with a
// colour bar labelled in mm and a length scale bar in mm, the confidence (grey, 0 black … 1 white) and
// the texture. Cells whose height is unknown (not finite, or confidence 0) are black in the height and
// confidence panels; no known height is ever drawn black. The renderer takes plain rasters, so a partial
// (in-progress) map can be rendered as well as a whole Result. Stateless and reentrant.

#include <cmath>
#include <cstdint>
#include <filesystem>
#include <limits>
#include <vector>

#include <opencv2/core.hpp>

#include "core/result.h"

namespace ici {

inline constexpr int kPreviewPngLevel = 1; // zlib level of preview.png: cheap to write, a few times raw size

struct PreviewOptions {
  // Colour range of the height panel, mm. NaN (the default): the 0.1st and 99.9th percentiles of the known
  // heights shown, so that a few outliers do not flatten the map. Heights outside are clamped.
  double heightMinMm = std::numeric_limits<double>::quiet_NaN();
  double heightMaxMm = std::numeric_limits<double>::quiet_NaN();
  // Each panel side is at most this many pixels: the panels show every step-th cell (step a whole number).
  int maxPanelSide = 1024;
};

// Where everything is on the canvas (pixels). Panel pixel (c, r) shows grid cell (c·step, r·step).
struct PreviewLayout {
  int step = 1;             // decimation factor, >= 1
  cv::Rect heightPanel;     // ceil(w/step) x ceil(h/step)
  cv::Rect colourBar;       // right of the height panel: top = range max, bottom = range min
  cv::Rect confidencePanel; // same size as heightPanel
  cv::Rect texturePanel;    // same size as heightPanel
  cv::Size canvas;
};

// The layout for a grid of `gridSize` cells (width = columns, height = rows). Throws std::invalid_argument
// for a non-positive side or maxPanelSide.
PreviewLayout previewLayout(cv::Size gridSize, const PreviewOptions &options = {});

// Renders the preview (CV_8UC3, BGR) of rasters over one grid: height CV_32FC1 mm (NaN unknown),
// confidence CV_32FC1 [0, 1] or empty (then every finite height counts as known, the panel stays grey),
// texture CV_8UC1 or empty (panel grey). pitchMm (> 0) sizes the length scale bar. Throws
// std::invalid_argument on a wrong type or a size that differs from the height's.
cv::Mat renderPreview(const cv::Mat &height, const cv::Mat &confidence, const cv::Mat &texture, double pitchMm,
                      const PreviewOptions &options = {});
// The same for a Result (its grid's pitch); a failed one is titled FAILED. Throws on an empty height.
cv::Mat renderPreview(const Result &result, const PreviewOptions &options = {});

// PNG bytes of a rendered preview (or any CV_8UC3 BGR or CV_8UC1 image), zlib level `level` (0..9).
std::vector<uint8_t> encodePng(const cv::Mat &image, int level = kPreviewPngLevel);

// Renders `result` and writes it to `file` atomically (temporary name, rename; not fsynced: it is derived
// from rasters that are). Throws as above, std::runtime_error when the file cannot be written.
void writePreview(const std::filesystem::path &file, const Result &result, const PreviewOptions &options = {});

} // namespace ici
