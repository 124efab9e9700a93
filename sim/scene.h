#pragma once
// The simulated object: a height field H(X, Y) and an albedo ρ(X, Y) on the moving object, as
// continuous functions of object coordinates (mm). Immutable after construction; thread-safe.

#include <cstdint>
#include <string>
#include <vector>

#include <opencv2/core.hpp>

#include "sim/noise.h"
#include "sim/sim_spec.h"

namespace ici::sim {

class Scene {
public:
  // Throws SpecError (e.g. an unreadable height-map image).
  Scene(const SceneSpec &scene, const TextureSpec &texture, const RectMm &featureRegion, double pixelPitchMm,
        uint64_t seed);

  [[nodiscard]] double heightAt(double xMm, double yMm) const; // mm, + toward the camera
  [[nodiscard]] double albedoAt(double xMm, double yMm) const; // in (0, 1]
  [[nodiscard]] double plateAt(double xMm, double yMm) const;  // the plate without features
  [[nodiscard]] const SceneSpec &spec() const { return scene_; }

private:
  [[nodiscard]] double featureAt(double xMm, double yMm) const; // height above the plate
  [[nodiscard]] double photoAt(double xMm, double yMm) const;   // photo gray in [0, 1], mirrored tiling
  void loadPhoto(uint64_t seed);

  enum class Kind { kFlat, kPyramid, kSteps, kSphere, kRelief, kHeightmap };

  SceneSpec scene_;
  Kind kind_ = Kind::kFlat;
  std::vector<double> octaveAmplitude_; // albedo noise, finest octave first
  double octaveNorm_ = 1.0;
  TextureSpec texture_;
  RectMm region_;
  double pitchMm_;
  GradientNoise albedoNoise_;
  GradientNoise reliefNoise_;
  cv::Mat heightmap_; // CV_32FC1 in [0, 1] (type heightmap)
  double heightmapPitchMm_ = 0.0;
  double sphereRadiusMm_ = 0.0;
  // texture.source photo: the gray image and its placement on the object, drawn from the seed.
  cv::Mat photo_; // CV_32FC1 in [0, 1]
  double photoMean_ = 1.0;
  double photoGain_ = 1.0;
  double photoPitchMm_ = 1.0; // object mm per image pixel
  double photoCos_ = 1.0, photoSin_ = 0.0;
  double photoOffsetX_ = 0.0, photoOffsetY_ = 0.0; // image pixels
};

} // namespace ici::sim
