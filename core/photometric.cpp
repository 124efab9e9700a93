#include "core/photometric.h"

#include <algorithm>
#include <array>
#include <cmath>

#include <Eigen/Dense>

namespace ici {

namespace {
constexpr double kResidualScale = 0.05; // rms residual ÷ albedo at which the reliability is e^(−½)
} // namespace

PhotometricResult photometricStereo(const std::vector<cv::Mat> &textures, const std::vector<Light> &lights,
                                    double shadowFraction) {
  PhotometricResult out;
  photometricStereo(textures, lights, shadowFraction, out);
  return out;
}

void photometricStereo(const std::vector<cv::Mat> &textures, const std::vector<Light> &lights, double shadowFraction,
                       PhotometricResult &out) {
  if (textures.empty()) return;
  const int rows = textures[0].rows;
  const int cols = textures[0].cols;
  // A scan has at most kMaxLights lights (core/scan.h); more textures than that are not used.
  const int nl = static_cast<int>(std::min({textures.size(), lights.size(), static_cast<size_t>(kMaxLights)}));
  out.albedo.create(rows, cols, CV_32F);
  out.normals.create(rows, cols, CV_32FC3);
  out.reliability.create(rows, cols, CV_32F);
  out.albedo.setTo(cv::Scalar(NAN));
  out.normals.setTo(cv::Scalar(NAN, NAN, NAN));
  out.reliability.setTo(cv::Scalar(0));
  if (nl < 3) return;
  std::array<Eigen::Vector3d, kMaxLights> dir; // on the stack: called once per grid row, nothing allocated
  for (int s = 0; s < nl; ++s) {
    const auto &d = lights[static_cast<size_t>(s)].direction;
    dir[static_cast<size_t>(s)] = Eigen::Vector3d(d[0], d[1], d[2]).normalized();
  }
  for (int r = 0; r < rows; ++r) {
    for (int c = 0; c < cols; ++c) {
      double brightest = 0;
      for (int s = 0; s < nl; ++s) {
        const float t = textures[static_cast<size_t>(s)].ptr<float>(r)[c];
        if (std::isfinite(t)) brightest = std::max(brightest, static_cast<double>(t));
      }
      if (!(brightest > 0)) continue;
      Eigen::Matrix3d ata = Eigen::Matrix3d::Zero();
      Eigen::Vector3d atb = Eigen::Vector3d::Zero();
      int used = 0;
      for (int s = 0; s < nl; ++s) {
        const float t = textures[static_cast<size_t>(s)].ptr<float>(r)[c];
        if (!std::isfinite(t) || t < shadowFraction * brightest) continue;
        const Eigen::Vector3d &l = dir[static_cast<size_t>(s)];
        ata += l * l.transpose();
        atb += l * t;
        ++used;
      }
      if (used < 3) continue;
      Eigen::LDLT<Eigen::Matrix3d> ldlt(ata);
      if (ldlt.info() != Eigen::Success || std::abs(ata.determinant()) < 1e-9) continue;
      const Eigen::Vector3d g = ldlt.solve(atb);
      const double rho = g.norm();
      if (!(rho > 0) || g.z() <= 0) continue;
      const Eigen::Vector3d n = g / rho;
      double sse = 0;
      for (int s = 0; s < nl; ++s) {
        const float t = textures[static_cast<size_t>(s)].ptr<float>(r)[c];
        if (!std::isfinite(t) || t < shadowFraction * brightest) continue;
        const double e = t - dir[static_cast<size_t>(s)].dot(g);
        sse += e * e;
      }
      const double rel = std::sqrt(sse / used) / rho / kResidualScale;
      out.reliability.ptr<float>(r)[c] = static_cast<float>(std::exp(-0.5 * rel * rel) * (used > 3 ? 1.0 : 0.5));
      out.albedo.ptr<float>(r)[c] = static_cast<float>(rho);
      out.normals.ptr<cv::Vec3f>(r)[c] =
          cv::Vec3f(static_cast<float>(n.x()), static_cast<float>(n.y()), static_cast<float>(n.z()));
    }
  }
}

} // namespace ici
