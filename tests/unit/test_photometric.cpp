#include <gtest/gtest.h>

#include <cmath>

#include "core/photometric.h"

namespace {

// Four lights at 90° steps around the axis, 37° off it.
std::vector<ici::Light> fourLights() {
  std::vector<ici::Light> lights;
  for (int s = 0; s < 4; ++s) {
    const double a = s * M_PI / 2;
    lights.push_back({"L" + std::to_string(s), {0.6 * std::cos(a), 0.6 * std::sin(a), 0.8}});
  }
  return lights;
}

} // namespace

TEST(Photometric, RecoversNormalAndAlbedoWithAShadowedLight) {
  const std::vector<ici::Light> lights = fourLights();
  const cv::Vec3d n = cv::normalize(cv::Vec3d(0.2, -0.1, 1.0));
  std::vector<cv::Mat> tex;
  for (int s = 0; s < 4; ++s) {
    const auto &d = lights[static_cast<size_t>(s)].direction;
    double i = 0.7 * std::max(0.0, n[0] * d[0] + n[1] * d[1] + n[2] * d[2]);
    if (s == 2) i = 0.0; // cast shadow
    tex.emplace_back(4, 4, CV_32F, cv::Scalar(i));
  }
  auto ps = ici::photometricStereo(tex, lights, 0.15);
  const cv::Vec3f got = ps.normals.at<cv::Vec3f>(1, 1);
  EXPECT_NEAR(got[0], n[0], 1e-4);
  EXPECT_NEAR(got[1], n[1], 1e-4);
  EXPECT_NEAR(got[2], n[2], 1e-4);
  EXPECT_NEAR(ps.albedo.at<float>(1, 1), 0.7, 1e-4);
}

TEST(Photometric, ReliabilityFallsWithTheResidualAndWithoutRedundancy) {
  const std::vector<ici::Light> lights = fourLights();
  const cv::Vec3d n = cv::normalize(cv::Vec3d(0.2, -0.1, 1.0));
  // Column 0: Lambertian; column 1: one light 60 % too bright (a highlight); column 2: one light shadowed.
  std::vector<cv::Mat> tex;
  for (int s = 0; s < 4; ++s) {
    const auto &d = lights[static_cast<size_t>(s)].direction;
    const float i = static_cast<float>(0.7 * (n[0] * d[0] + n[1] * d[1] + n[2] * d[2]));
    cv::Mat t(1, 3, CV_32F, cv::Scalar(i));
    if (s == 0) t.at<float>(0, 1) = 1.6f * i;
    if (s == 2) t.at<float>(0, 2) = 0.0f;
    tex.push_back(t);
  }
  ici::PhotometricResult ps;
  ici::photometricStereo(tex, lights, 0.15, ps);
  EXPECT_NEAR(ps.reliability.at<float>(0, 0), 1.0f, 1e-4);
  EXPECT_LT(ps.reliability.at<float>(0, 1), 0.2f);
  EXPECT_NEAR(ps.reliability.at<float>(0, 2), 0.5f, 1e-4); // three lights fit any normal: no check
  // Written in place into planes of the right size and type.
  cv::Mat plane(2, 3, CV_32F, cv::Scalar(-1));
  ici::PhotometricResult rows;
  rows.reliability = plane.row(1);
  ici::photometricStereo(tex, lights, 0.15, rows);
  EXPECT_EQ(plane.at<float>(1, 0), ps.reliability.at<float>(0, 0));
  EXPECT_EQ(plane.at<float>(0, 0), -1.0f);
}
