#pragma once
// Integration of per-frame height estimates into the object grid (DESIGN §4.4): each estimate is placed
// at the object point it saw, using its own height (parallax-compensated), into per-light accumulators.
// Accumulators keep sums, never frames. Thread-bound: owned by the fuse+integrate stage.

#include <vector>

#include <opencv2/core.hpp>

#include "core/geometry.h"
#include "core/light_stack.h"
#include "core/recon_params.h"

namespace ici {

struct LightMaps {
  cv::Mat height;     // CV_32F mm, NaN unknown
  cv::Mat confidence; // CV_32F [0, 1]
  cv::Mat texture;    // CV_32F mean normalised intensity, NaN unseen
  cv::Mat mass;       // CV_32F accumulated confidence (how much evidence)
};

struct FusedMaps {
  cv::Mat height;     // CV_32F mm, NaN unknown
  cv::Mat confidence; // CV_32F [0, 1]
};

class Integrator {
public:
  Integrator(const Optics &optics, const Grid &grid, int lightCount, const FusionParams &params, double sigmaRefMm);

  void add(int light, const FrameEstimate &estimate);

  // Per-light maps: the S-deep tensor of DESIGN §3.
  [[nodiscard]] std::vector<LightMaps> lightMaps() const;
  // Fuses the lights; disagreement between lights (shadow, occlusion) lowers the confidence.
  [[nodiscard]] FusedMaps fuse(const std::vector<LightMaps> &lights) const;

  [[nodiscard]] const Grid &grid() const { return grid_; }

private:
  struct Acc {
    cv::Mat w, wh, wh2, w2, wc, mass, tex, texW;
  };
  Optics optics_;
  Grid grid_;
  FusionParams params_;
  double sigmaRefMm_;
  std::vector<Acc> acc_;
};

} // namespace ici
