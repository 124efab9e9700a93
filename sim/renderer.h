#pragma once
// The simulated camera: renders ONE frame at a time from (transport position, light index) by casting
// each pixel's ray (DESIGN §1 projection) into the scene's height field, so parallax, occlusion and
// magnification are those of the model, never an image shift.
//
// Construction precomputes, once per scene, the height field and one radiance map per light on a fine
// object raster (R_s = ρ·(ambient + (1 − ambient)·max(0, n·l_s)·V_s), V_s a cast-shadow test): lights are
// directional and fixed in the world and the object is rigid, so R_s is fixed on the object.
//
// Thread safety: after construction a Renderer is immutable; every const method may be called from
// any number of threads at once. renderFrame()/renderRadiance() themselves split rows over `threads`
// std::threads; their results do not depend on the thread count.

#include <cstdint>
#include <memory>
#include <vector>

#include <opencv2/core.hpp>

#include "core/geometry.h"
#include "sim/scene.h"
#include "sim/sim_spec.h"

namespace ici::sim {

class Renderer {
public:
  // Covers every frame whose transport lies in [transportMinMm, transportMaxMm]. Throws SpecError.
  Renderer(const SimSpec &spec, double transportMinMm, double transportMaxMm);

  [[nodiscard]] const SimSpec &spec() const { return spec_; }
  [[nodiscard]] const Scene &scene() const { return scene_; }
  [[nodiscard]] const Grid &raster() const { return raster_; } // the fine object raster
  [[nodiscard]] double minHeightMm() const { return zMinMm_; }
  [[nodiscard]] double maxHeightMm() const { return zMaxMm_; }

  // Radiance before the sensor, in [0, 1]: CV_32FC1 of the sensor size (reallocated only if needed).
  // threads <= 0: spec().render.threads.
  void renderRadiance(double transportMm, int light, cv::Mat &out, int threads = 0) const;
  // The sensor image (CV_8UC1 or CV_16UC1 per spec().sensor.bitDepth). Noise depends only on
  // (seed, frameIndex, pixel), so a frame is reproducible on its own.
  void renderFrame(double transportMm, int light, int64_t frameIndex, cv::Mat &out, int threads = 0) const;
  [[nodiscard]] cv::Mat renderFrame(double transportMm, int light, int64_t frameIndex, int threads = 0) const;
  // Rows firstRow, firstRow + rowStep, ... of that sensor image, into an `out` the caller has created as
  // renderFrame() would (frameType(), sensor size): a caller with its own long-lived threads splits a
  // frame this way and allocates nothing per frame. Equal to the same rows of renderFrame().
  void renderFrameRows(double transportMm, int light, int64_t frameIndex, cv::Mat &out, int firstRow,
                       int rowStep) const;
  [[nodiscard]] int frameType() const { return spec_.sensor.bitDepth == 16 ? CV_16UC1 : CV_8UC1; }

  // Where the ray of pixel (u, v) first meets the surface, coming down from above, at transport T.
  struct Hit {
    double xMm = 0.0; // object coordinates
    double yMm = 0.0;
    double hMm = 0.0;
  };
  [[nodiscard]] Hit intersect(double u, double v, double transportMm) const;

  // The precomputed rasters, sampled bilinearly (clamped at the border).
  [[nodiscard]] double rasterHeightAt(double xMm, double yMm) const { return sample(height_, xMm, yMm); }
  [[nodiscard]] double radianceAt(int light, double xMm, double yMm) const {
    return sample(radiance_[static_cast<size_t>(light)], xMm, yMm);
  }

private:
  static constexpr int kBlock = 8; // cells per side of a block of the max-height pyramid

  [[nodiscard]] double sample(const std::vector<float> &map, double xMm, double yMm) const;
  [[nodiscard]] double blockMaxAt(double xMm, double yMm) const; // max height over the 3×3 blocks around
  [[nodiscard]] double pixelRadiance(int u, int v, double transportMm, int light) const;
  void buildRasters();
  void buildRadiance(int light, const std::vector<float> &albedo);
  template <typename Fn> void parallelRows(int rows, int threads, Fn &&fn) const;

  SimSpec spec_;
  Scene scene_;
  Grid raster_;
  std::vector<float> height_;                // raster_.width × raster_.height, mm
  std::vector<std::vector<float>> radiance_; // per light
  std::vector<float> blockMax_;              // per block, dilated by one block
  int blocksX_ = 0;
  int blocksY_ = 0;
  double zMinMm_ = 0.0;
  double zMaxMm_ = 0.0;
  double transportMinMm_ = 0.0;
  double transportMaxMm_ = 0.0;
  std::vector<Point2> subpixel_; // supersample offsets, px
};

} // namespace ici::sim
