#include "sim/scene.h"

#include <algorithm>
#include <cmath>
#include <filesystem>

#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>

namespace ici::sim {
namespace {

double smoothstep(double e0, double e1, double x) {
  const double t = std::clamp((x - e0) / (e1 - e0), 0.0, 1.0);
  return t * t * (3.0 - 2.0 * t);
}

// 1 well inside the rectangle, falling smoothly to 0 at its border over `taper` mm.
double window(const RectMm &r, double taper, double x, double y) {
  const double dx = std::min(x - r.x0, r.x1 - x);
  const double dy = std::min(y - r.y0, r.y1 - y);
  return smoothstep(0.0, taper, dx) * smoothstep(0.0, taper, dy);
}

} // namespace

Scene::Scene(const SceneSpec &scene, const TextureSpec &texture, const RectMm &featureRegion, double pixelPitchMm,
             uint64_t seed)
    : scene_(scene), texture_(texture), region_(featureRegion), pitchMm_(pixelPitchMm),
      albedoNoise_(hashOf(seed, 0xA1BED0)), reliefNoise_(hashOf(seed, 0x4E11EF)) {
  static const std::pair<const char *, Kind> kKinds[] = {{"flat", Kind::kFlat},     {"pyramid", Kind::kPyramid},
                                                         {"steps", Kind::kSteps},   {"sphere", Kind::kSphere},
                                                         {"relief", Kind::kRelief}, {"heightmap", Kind::kHeightmap}};
  bool known = false;
  for (const auto &[name, kind] : kKinds)
    if (scene_.type == name) kind_ = kind, known = true;
  if (!known) throw SpecError("scene.type: '" + scene_.type + "' unknown");
  // Equal weight per octave: a multi-scale texture whose finest octave (the one that pins a match to
  // sub-pixel precision) is as strong as the coarse ones (which keep the match unambiguous).
  double norm2 = 0.0;
  for (int i = 0; i < texture_.octaves; ++i) {
    octaveAmplitude_.push_back(1.0);
    norm2 += 1.0;
  }
  octaveNorm_ = 1.0 / (std::sqrt(norm2) * kGradientNoiseStd); // ≈ unit variance
  if (kind_ == Kind::kHeightmap) {
    cv::Mat img = cv::imread(scene_.heightmapFile, cv::IMREAD_UNCHANGED);
    if (img.empty()) throw SpecError("scene.file: cannot read image '" + scene_.heightmapFile + "'");
    if (img.channels() == 3)
      cv::cvtColor(img, img, cv::COLOR_BGR2GRAY);
    else if (img.channels() == 4)
      cv::cvtColor(img, img, cv::COLOR_BGRA2GRAY);
    const double full = img.depth() == CV_8U ? 255.0 : img.depth() == CV_16U ? 65535.0 : 1.0;
    img.convertTo(heightmap_, CV_32F, 1.0 / full);
    heightmapPitchMm_ = scene_.heightmapPitchMm > 0.0 ? scene_.heightmapPitchMm
                                                      : std::min((region_.x1 - region_.x0) / heightmap_.cols,
                                                                 (region_.y1 - region_.y0) / heightmap_.rows);
  }
  if (texture_.source == "photo") loadPhoto(seed);
  if (kind_ == Kind::kSphere) {
    const double a = scene_.sizeMm / 2.0;
    const double h = scene_.heightMm;
    if (!(h > 0.0) || h > a) throw SpecError("scene.height_mm: a sphere cap needs 0 < height <= size_mm / 2");
    sphereRadiusMm_ = (a * a + h * h) / (2.0 * h);
  }
}

void Scene::loadPhoto(uint64_t seed) {
  const std::filesystem::path name(texture_.photo);
  const std::filesystem::path file = name.is_absolute() ? name : std::filesystem::path(texture_.photoDir) / name;
  cv::Mat img = cv::imread(file.string(), cv::IMREAD_GRAYSCALE);
  if (img.empty())
    throw SpecError("texture.photo: cannot read image '" + file.string() +
                    "' (the default photos are Debian's opencv-doc samples: apt-get install opencv-doc)");
  if (img.cols < 2 || img.rows < 2) throw SpecError("texture.photo: image '" + file.string() + "' is too small");
  img.convertTo(photo_, CV_32F, 1.0 / 255.0);
  photoMean_ = std::max(cv::mean(photo_)[0], 1e-3);
  // Placement from the seed: gain 0.8..1.2, scale ×0.8..1.25, any rotation, any offset.
  auto u = [&](uint64_t k) { return uniformOf(hashOf(seed, 0x9407011, k)); };
  photoGain_ = 0.8 + 0.4 * u(1);
  photoPitchMm_ = texture_.photoScalePx * std::pow(1.25, 2.0 * u(2) - 1.0) * pitchMm_;
  const double theta = 6.283185307179586 * u(3);
  photoCos_ = std::cos(theta);
  photoSin_ = std::sin(theta);
  photoOffsetX_ = u(4) * photo_.cols;
  photoOffsetY_ = u(5) * photo_.rows;
}

double Scene::photoAt(double xMm, double yMm) const {
  // Rotated and scaled into image pixels, then mirrored at the image borders (no seams) to tile the plane.
  const double ix = (photoCos_ * xMm + photoSin_ * yMm) / photoPitchMm_ + photoOffsetX_;
  const double iy = (-photoSin_ * xMm + photoCos_ * yMm) / photoPitchMm_ + photoOffsetY_;
  auto mirror = [](double c, int n) {
    const double period = 2.0 * (n - 1);
    double m = std::fmod(c, period);
    if (m < 0.0) m += period;
    return m > n - 1 ? period - m : m;
  };
  const double jx = mirror(ix, photo_.cols);
  const double jy = mirror(iy, photo_.rows);
  const int j0 = std::min(static_cast<int>(jx), photo_.cols - 2);
  const int i0 = std::min(static_cast<int>(jy), photo_.rows - 2);
  const double fx = jx - j0, fy = jy - i0;
  const float *r0 = photo_.ptr<float>(i0);
  const float *r1 = photo_.ptr<float>(i0 + 1);
  const double a = r0[j0] * (1.0 - fx) + r0[j0 + 1] * fx;
  const double b = r1[j0] * (1.0 - fx) + r1[j0 + 1] * fx;
  return a * (1.0 - fy) + b * fy;
}

double Scene::plateAt(double xMm, double yMm) const {
  return scene_.plateHeightMm + scene_.plateTiltX * xMm + scene_.plateTiltY * yMm;
}

double Scene::featureAt(double x, double y) const {
  const double cx = x - scene_.centerMm.x;
  const double cy = y - scene_.centerMm.y;
  double h = 0.0;
  if (kind_ == Kind::kPyramid) {
    const double r = std::max(std::fabs(cx), std::fabs(cy)) / (scene_.sizeMm / 2.0);
    h = scene_.heightMm * std::max(0.0, 1.0 - r);
  } else if (kind_ == Kind::kSphere) {
    const double r2 = cx * cx + cy * cy;
    const double r = sphereRadiusMm_;
    if (r2 < r * r) h = std::max(0.0, std::sqrt(r * r - r2) - (r - scene_.heightMm));
  } else if (kind_ == Kind::kRelief) {
    // Band-limited raised shapes: soft-thresholded smooth noise gives blobs with smooth flanks.
    const double lambda = scene_.wavelengthPx * pitchMm_;
    const double n = reliefNoise_.at(x / lambda, y / lambda);
    h = scene_.heightMm * smoothstep(-0.4, 0.4, n) * window(region_, lambda, x, y);
  } else if (kind_ == Kind::kHeightmap) {
    const double q = heightmapPitchMm_;
    const double j = cx / q + (heightmap_.cols - 1) / 2.0;
    const double i = cy / q + (heightmap_.rows - 1) / 2.0;
    if (j >= -0.5 && i >= -0.5 && j <= heightmap_.cols - 0.5 && i <= heightmap_.rows - 0.5) {
      double g = 0.0;
      if (scene_.heightmapSmooth) {
        const double jj = std::clamp(j, 0.0, heightmap_.cols - 1.0);
        const double ii = std::clamp(i, 0.0, heightmap_.rows - 1.0);
        const int j0 = std::min(static_cast<int>(jj), heightmap_.cols - 2 < 0 ? 0 : heightmap_.cols - 2);
        const int i0 = std::min(static_cast<int>(ii), heightmap_.rows - 2 < 0 ? 0 : heightmap_.rows - 2);
        const int j1 = std::min(j0 + 1, heightmap_.cols - 1);
        const int i1 = std::min(i0 + 1, heightmap_.rows - 1);
        const double fj = jj - j0;
        const double fi = ii - i0;
        const double a = heightmap_.at<float>(i0, j0) * (1 - fj) + heightmap_.at<float>(i0, j1) * fj;
        const double b = heightmap_.at<float>(i1, j0) * (1 - fj) + heightmap_.at<float>(i1, j1) * fj;
        g = a * (1 - fi) + b * fi;
      } else {
        g = heightmap_.at<float>(std::clamp(static_cast<int>(std::lround(i)), 0, heightmap_.rows - 1),
                                 std::clamp(static_cast<int>(std::lround(j)), 0, heightmap_.cols - 1));
      }
      h = scene_.heightmapOffsetMm + scene_.heightMm * g;
    }
  }
  // Steps and trenches (type steps, or features added to any scene); a later one wins where they overlap.
  for (const auto &s : scene_.steps)
    if (s.rect.contains(x, y)) h = s.heightMm;
  return h;
}

double Scene::heightAt(double xMm, double yMm) const { return plateAt(xMm, yMm) + featureAt(xMm, yMm); }

double Scene::albedoAt(double xMm, double yMm) const {
  for (const auto &r : texture_.textureless)
    if (r.contains(xMm, yMm)) return std::clamp(texture_.mean * photoGain_, 0.005, 1.0);
  if (!photo_.empty()) {
    // The photo as it is (contrast 1) keeps its dark, smooth and uniform areas; contrast < 1 flattens it.
    const double rel = photoAt(xMm, yMm) / photoMean_ - 1.0;
    return std::clamp(texture_.mean * photoGain_ * (1.0 + texture_.contrast * rel), 0.005, 1.0);
  }
  double n = 0.0;
  double lambda = texture_.finestPx * pitchMm_; // octave i: finest · 2^i
  for (size_t i = 0; i < octaveAmplitude_.size(); ++i, lambda *= 2.0) {
    // Offsets decorrelate the octaves (they share one lattice hash).
    n += octaveAmplitude_[i] * albedoNoise_.at(xMm / lambda + 17.31 * i, yMm / lambda - 9.73 * i);
  }
  const double t = std::tanh(0.6 * n * octaveNorm_); // bounded in (−1, 1)
  return std::clamp(texture_.mean * (1.0 + texture_.contrast * t), 0.005, 1.0);
}

} // namespace ici::sim
