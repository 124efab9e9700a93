#pragma once
// A whole simulated scan: the schedule, the renderer, ici-scan/1 output via ici::ScanWriter and the
// ground truth for ici-eval (SCAN/truth/height.tiff, albedo.tiff, truth.yaml). Thread-bound.

#include <cstdint>
#include <filesystem>
#include <functional>
#include <string>
#include <vector>

#include <opencv2/core.hpp>

#include "core/geometry.h"
#include "sim/scene.h"
#include "sim/schedule.h"
#include "sim/sim_spec.h"

namespace ici::sim {

// A step or trench as ici-eval measures it: depth = median(reference) − median(floor) of the height.
struct StepTruth {
  std::string name;
  double depthMm = 0.0;          // > 0 for a trench, < 0 for a raised step
  RectMm floor;                  // inside the feature, shrunk away from the walls (and from parallax-hidden strips)
  std::vector<RectMm> reference; // plate beside the feature, clear of its walls
};

struct Truth {
  Grid grid;      // pitch p, covering the object region that any frame sees at h = 0
  cv::Mat height; // CV_32FC1, mm
  cv::Mat albedo; // CV_32FC1
  double minHeightMm = 0.0;
  double maxHeightMm = 0.0;
  std::vector<StepTruth> steps;
};

[[nodiscard]] std::vector<StepTruth> stepTruth(const SimSpec &spec);
[[nodiscard]] Truth makeTruth(const SimSpec &spec, const Scene &scene, const Schedule &schedule);
void writeTruth(const std::filesystem::path &scanDir, const SimSpec &spec, const Truth &truth);
// The `simulation:` block appended to scan.yaml.
[[nodiscard]] std::string simulationYaml(const SimSpec &spec, const Schedule &schedule);

struct SimSummary {
  int64_t framesWritten = 0;
  int64_t framesDropped = 0;
  double precomputeSeconds = 0.0;
  double renderSeconds = 0.0; // rendering + encoding + writing the frames
  double totalSeconds = 0.0;
};

// Renders the scan into `out` (created; existing frames are overwritten). progress(done, total) is
// called after each frame when set. pngLevel: the frames' zlib level (0 = uncompressed), -1 = OpenCV's default.
SimSummary simulateScan(const SimSpec &spec, const std::filesystem::path &out,
                        const std::function<void(int64_t, int64_t)> &progress = {}, int pngLevel = -1);

} // namespace ici::sim
