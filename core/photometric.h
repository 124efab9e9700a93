#pragma once
// Photometric stereo (DESIGN §4.5): from the S registered textures and the known light directions,
// albedo and normals per object-grid cell under a Lambertian model, excluding shadowed lights.
// Stateless; reentrant.

#include <vector>

#include <opencv2/core.hpp>

#include "core/scan.h"

namespace ici {

struct PhotometricResult {
  cv::Mat albedo;  // CV_32F, NaN where fewer than 3 lit lights
  cv::Mat normals; // CV_32FC3 (nx, ny, nz) unit, object axes (X, Y, up); NaN where unknown
  // CV_32F in [0, 1], 0 where the normal is unknown: how far the Lambertian fit is to be trusted,
  // exp(−½ (rms residual / albedo / 0.05)²), halved where only 3 lights were lit (no redundancy).
  cv::Mat reliability;
};

// textures[s]: CV_32F per light (NaN = unseen). A light is used at a cell when its intensity is at
// least shadowFraction of the brightest light there (cast and attached shadows excluded).
PhotometricResult photometricStereo(const std::vector<cv::Mat> &textures, const std::vector<Light> &lights,
                                    double shadowFraction);
// The same into out's planes, which are (re)allocated only if they do not already have the textures'
// size and type (so headers onto rows of larger planes are written in place).
void photometricStereo(const std::vector<cv::Mat> &textures, const std::vector<Light> &lights, double shadowFraction,
                       PhotometricResult &out);

} // namespace ici
