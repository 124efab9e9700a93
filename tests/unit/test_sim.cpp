// Tests of the simulator (sim/): the rendered images must follow the DESIGN §1 projection
// (texture position, parallax / disparity, first intersection), cast shadows, the sensor model, the
// frame schedule, and write a scan that ScanReader accepts. Small sensors keep it fast.

#include <gtest/gtest.h>

#include <cmath>
#include <filesystem>
#include <fstream>
#include <set>
#include <sstream>
#include <thread>

#include <unistd.h>

#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>

#include "core/io/scan_io.h"
#include "sim/renderer.h"
#include "sim/schedule.h"
#include "sim/sim_spec.h"
#include "sim/simulate.h"
#include "tests/unit/temp_dir.h"

namespace ici::sim {
namespace {

// EI-like reduced geometry on a small sensor, noise off.
const char *kBaseYaml = R"(
name: test
sensor: {width: 128, height: 96, noise: false}
optics: {pixel_pitch_mm: 0.022, projection_center_mm: 13.8888889}
lights: {count: 4}
transport: {frames: 40, fps: 200, speed_mm_s: 10.0}
render: {supersample: 2, threads: 2}
texture: {contrast: 0.6}
scene: {type: flat}
)";

SimSpec spec(const std::vector<std::string> &overrides = {}) { return specFromYaml(kBaseYaml, overrides); }

// Hypercentric microscope geometry (Sensors 2022, reduced).
std::vector<std::string> hypercentric() {
  return {"optics.pixel_pitch_mm=0.0007", "optics.projection_center_mm=-0.6666667"};
}

std::vector<std::string> operator+(std::vector<std::string> a, const std::vector<std::string> &b) {
  a.insert(a.end(), b.begin(), b.end());
  return a;
}

// Largest difference between b and a shifted down by n whole rows (rows where both exist).
double maxDiffShifted(const cv::Mat &a, const cv::Mat &b, int n) {
  return cv::norm(a.rowRange(0, a.rows - n), b.rowRange(n, b.rows), cv::NORM_INF);
}

TEST(SimRenderer, FlatPlateAtZeroShowsTheTextureAtObjectFromPixel) {
  const SimSpec s = spec({"render.supersample=1"});
  const Renderer r(s, -0.5, 0.5);
  const double t = 0.137;
  cv::Mat img;
  r.renderRadiance(t, 1, img);
  const double lz = s.lights[1].direction[2];
  const double shade = s.render.ambient + (1.0 - s.render.ambient) * lz;
  for (int v = 0; v < img.rows; v += 7)
    for (int u = 0; u < img.cols; u += 5) {
      const Point2 o = s.optics.objectFromPixel(u, v, 0.0, t);
      ASSERT_NEAR(img.at<float>(v, u), r.radianceAt(1, o.x, o.y), 1e-6) << u << "," << v;
      // And the raster is a faithful sampling of the continuous texture (≥ 7.5 cells per wavelength).
      ASSERT_NEAR(img.at<float>(v, u), r.scene().albedoAt(o.x, o.y) * shade, 0.03 * shade) << u << "," << v;
    }
}

TEST(SimRenderer, TextureIsNotTrivial) {
  const SimSpec s = spec();
  const Renderer r(s, -0.5, 0.5);
  cv::Mat img;
  r.renderRadiance(0.0, 0, img);
  cv::Scalar mean, sd;
  cv::meanStdDev(img, mean, sd);
  EXPECT_GT(sd[0] / mean[0], 0.1); // contrast 0.6 gives a clearly textured plate
  // Fine structure is present: neighbouring pixels differ noticeably.
  cv::Mat dx;
  cv::absdiff(img.colRange(1, img.cols), img.colRange(0, img.cols - 1), dx);
  EXPECT_GT(cv::mean(dx)[0] / mean[0], 0.02);
}

struct DisparityCase {
  const char *name;
  bool hyper;
  double heightMm;
};

class SimDisparity : public ::testing::TestWithParam<DisparityCase> {};

// A plate raised to h moves by ΔT/p · Zc/(Zc − h) px between two frames: the disparity of DESIGN §1.
// With ΔT chosen so that this is exactly N rows, frame b must equal frame a moved by N rows (both
// sample the same object points), while the telecentric expectation ΔT/p is off by the disparity.
TEST_P(SimDisparity, RaisedPlateShiftsByTheModelDisparity) {
  const DisparityCase c = GetParam();
  std::vector<std::string> o{"scene.plate_height_mm=" + std::to_string(c.heightMm)};
  if (c.hyper) o = o + hypercentric();
  const SimSpec s = spec(o);
  const double p = s.optics.pixelPitchMm;
  const int rows = 24;
  const double deltaT = rows * p / s.optics.scale(c.heightMm);
  const double shiftPx = deltaT / p;
  const double disparity = s.optics.disparityFromHeight(c.heightMm, shiftPx);
  ASSERT_NEAR(shiftPx + disparity, rows, 1e-9);                  // the model, as the renderer must follow it
  EXPECT_GT(std::fabs(disparity), 0.5) << "the case must be able to fail";
  const double t0 = -12.0 * p, t1 = t0 + deltaT;
  const Renderer r(s, t0, t1 + 24 * p);
  cv::Mat a, b, wrong;
  r.renderRadiance(t0, 2, a);
  r.renderRadiance(t1, 2, b);
  double lo, hi;
  cv::minMaxLoc(a, &lo, &hi);
  EXPECT_LT(maxDiffShifted(a, b, rows), 1e-5 * hi);
  // Rendering at the telecentric transport for N rows (ΔT = N·p) gives a visibly different image.
  r.renderRadiance(t0 + rows * p, 2, wrong);
  EXPECT_GT(maxDiffShifted(a, wrong, rows), 0.05 * hi);
  EXPECT_NEAR(s.optics.heightFromDisparity(disparity, shiftPx), c.heightMm, 1e-9);

  // Pixel-exact at sub-pixel positions: without supersampling, pixel (u, v) shows the object point
  // objectFromPixel(u, v, h, T) for any T.
  const SimSpec s1 = spec(o + std::vector<std::string>{"render.supersample=1"});
  const Renderer r1(s1, t0, t1 + 24 * p);
  const double t = t0 + 0.37 * p;
  r1.renderRadiance(t, 2, b);
  for (int v = 0; v < b.rows; v += 5)
    for (int u = 0; u < b.cols; u += 7) {
      const Point2 obj = s1.optics.objectFromPixel(u, v, c.heightMm, t);
      ASSERT_NEAR(b.at<float>(v, u), r1.radianceAt(2, obj.x, obj.y), 1e-5) << u << "," << v;
    }
}

INSTANTIATE_TEST_SUITE_P(Optics, SimDisparity,
                         ::testing::Values(DisparityCase{"EntoUp", false, 0.5}, DisparityCase{"EntoDown", false, -0.4},
                                           DisparityCase{"HyperUp", true, 0.03},
                                           DisparityCase{"HyperDown", true, -0.05}),
                         [](const auto &tp) { return std::string(tp.param.name); });

TEST(SimRenderer, TelecentricHasNoParallax) {
  const SimSpec s = spec({"optics.projection_center_mm=null", "scene.plate_height_mm=0.5"});
  ASSERT_TRUE(s.optics.telecentric());
  const double p = s.optics.pixelPitchMm;
  const Renderer r(s, 0.0, 20 * p);
  cv::Mat a, b;
  r.renderRadiance(0.0, 0, a);
  r.renderRadiance(20 * p, 0, b);
  double lo, hi;
  cv::minMaxLoc(a, &lo, &hi);
  EXPECT_LT(maxDiffShifted(a, b, 20), 1e-5 * hi); // exactly ΔT/p whatever the height
  EXPECT_GT(maxDiffShifted(a, b, 19), 0.05 * hi);
}

// The ray of every pixel must meet the surface at its FIRST intersection from above, and the hit must
// project back onto the pixel. A pyramid makes rays graze and cross the surface more than once.
void checkFirstIntersection(const SimSpec &s) {
  const Renderer r(s, -0.3, 0.3);
  const double t = 0.05;
  int onFeature = 0;
  for (double v = 0; v < s.sensor.height; v += 5.5)
    for (double u = 0; u < s.sensor.width; u += 4.25) {
      const Renderer::Hit hit = r.intersect(u, v, t);
      const Point2 px = s.optics.pixelFromObject(hit.xMm, hit.yMm, hit.hMm, t);
      ASSERT_NEAR(px.x, u, 1e-6) << u << "," << v;
      ASSERT_NEAR(px.y, v, 1e-6) << u << "," << v;
      ASSERT_NEAR(hit.hMm, r.rasterHeightAt(hit.xMm, hit.yMm), 2e-4 * (r.maxHeightMm() - r.minHeightMm()));
      if (hit.hMm > r.minHeightMm() + 0.01) ++onFeature;
      // Nothing above the hit along the ray.
      const double zc = s.optics.zc();
      for (int k = 1; k <= 200; ++k) {
        const double z = hit.hMm + (r.maxHeightMm() - hit.hMm) * k / 200.0 + 1e-6;
        const double f = s.optics.telecentric() ? 1.0 : (zc - z) / zc;
        const double x = (u - s.optics.u0) * s.optics.pixelPitchMm * f;
        const double y = (v - s.optics.v0) * s.optics.pixelPitchMm * f - t;
        ASSERT_GT(z, r.rasterHeightAt(x, y) - 1e-6) << "ray of " << u << "," << v << " crosses the surface at " << z
                                                    << " above its hit at " << hit.hMm;
      }
    }
  EXPECT_GT(onFeature, 50);
}

TEST(SimRenderer, FirstIntersectionEntocentric) {
  // A steep pyramid (slope 1) near the image edge so rays cross its faces obliquely.
  checkFirstIntersection(spec({"scene.type=pyramid", "scene.height_mm=0.6", "scene.size_mm=1.2",
                               "scene.center_mm=[0.6, 0.2]", "render.supersample=1"}));
}

TEST(SimRenderer, FirstIntersectionHypercentric) {
  checkFirstIntersection(spec(hypercentric() + std::vector<std::string>{
                                                   "scene.type=steps", "scene.features=[{height_mm: -0.05, rect_mm: "
                                                                       "[-0.02, -0.01, 0.01, 0.02]}]",
                                                   "render.supersample=1"}));
}

TEST(SimRenderer, HypercentricTrenchHidesTheOuterFloorStrip) {
  // A trench right of the axis: rays followed upward from its floor drift away from the axis, so the
  // floor next to the outer (+X) wall cannot be seen from above and the inner one can.
  const SimSpec s = spec(hypercentric() + std::vector<std::string>{
                                              "scene.type=steps",
                                              "scene.features=[{height_mm: -0.05, rect_mm: [0.01, -0.03, 0.03, 0.03]}]"});
  const Renderer r(s, -0.01, 0.01);
  double maxHitX = -1;
  double minHitX = 1;
  for (double u = s.optics.u0; u < s.sensor.width; u += 0.25) {
    const Renderer::Hit h = r.intersect(u, s.optics.v0, 0.0);
    if (h.hMm < -0.049) maxHitX = std::max(maxHitX, h.xMm), minHitX = std::min(minHitX, h.xMm);
  }
  const double hidden = 0.03 * 0.05 / 0.6666667; // |x| · depth / |Zc| at the outer wall
  EXPECT_NEAR(maxHitX, 0.03 - hidden, 3 * r.raster().pitchMm);
  EXPECT_NEAR(minHitX, 0.01, 3 * r.raster().pitchMm);
}

TEST(SimRenderer, CastShadowBehindAStepForAGrazingLight) {
  // A 0.2 mm block lit from −Y at 20° elevation: its shadow falls on +Y, h / tan 20° = 0.55 mm long.
  const std::vector<std::string> o{"lights={directions: [[0, -0.9397, 0.3420]]}", "scene.type=steps",
                                   "scene.features=[{height_mm: 0.2, rect_mm: [-0.5, -0.5, 0.5, 0.0]}]"};
  const SimSpec s = spec(o);
  const SimSpec noShadow = spec(o + std::vector<std::string>{"render.shadows=false"});
  const Renderer r(s, -0.2, 0.2);
  const Renderer r0(noShadow, -0.2, 0.2);
  const double lz = 0.3420 / std::hypot(0.9397, 0.3420);
  const double litRatio = 1.0;
  const double shadowRatio = s.render.ambient / (s.render.ambient + (1.0 - s.render.ambient) * lz);
  auto ratio = [&](double x, double y) { return r.radianceAt(0, x, y) / r0.radianceAt(0, x, y); };
  for (double x : {-0.3, 0.0, 0.3}) {
    EXPECT_NEAR(ratio(x, 0.1), shadowRatio, 1e-3) << x;  // in the shadow
    EXPECT_NEAR(ratio(x, 0.45), shadowRatio, 1e-3) << x; // still in it (ends at 0.55)
    EXPECT_NEAR(ratio(x, 0.7), litRatio, 1e-3) << x;     // past its end
    EXPECT_NEAR(ratio(x, -0.7), litRatio, 1e-3) << x;    // the lit side
    EXPECT_NEAR(ratio(x, -0.25), litRatio, 1e-3) << x;   // on top of the block
  }
  // And the rendered image shows it: pixels seeing the shadow are darker than those seeing the lit plate.
  cv::Mat img;
  r.renderRadiance(0.0, 0, img);
  const Point2 inShadow = s.optics.pixelFromObject(0.0, 0.25, 0.0, 0.0);
  const Point2 lit = s.optics.pixelFromObject(0.0, -0.8, 0.0, 0.0);
  const cv::Rect a(static_cast<int>(inShadow.x) - 4, static_cast<int>(inShadow.y) - 2, 8, 4);
  const cv::Rect b(static_cast<int>(lit.x) - 4, static_cast<int>(lit.y) - 2, 8, 4);
  EXPECT_LT(cv::mean(img(a))[0], 0.6 * cv::mean(img(b))[0]);
}

TEST(SimSensor, DeterministicForASeedAndIndependentOfThreads) {
  const SimSpec s = spec({"sensor.noise=true", "scene.type=pyramid", "scene.size_mm=1.0"});
  const Renderer r(s, -0.2, 0.2);
  const cv::Mat a = r.renderFrame(0.01, 1, 7, 1);
  const cv::Mat b = r.renderFrame(0.01, 1, 7, 2);
  const cv::Mat c = r.renderFrame(0.01, 1, 7, 3);
  EXPECT_EQ(cv::norm(a, b, cv::NORM_INF), 0.0);
  EXPECT_EQ(cv::norm(a, c, cv::NORM_INF), 0.0);
  EXPECT_GT(cv::norm(a, r.renderFrame(0.01, 1, 8), cv::NORM_L1), 0.0); // another frame, other noise
  const Renderer other(spec({"sensor.noise=true", "scene.type=pyramid", "scene.size_mm=1.0", "seed=2"}), -0.2, 0.2);
  EXPECT_GT(cv::norm(a, other.renderFrame(0.01, 1, 7), cv::NORM_L1), 0.0);
  const Renderer again(s, -0.2, 0.2);
  EXPECT_EQ(cv::norm(a, again.renderFrame(0.01, 1, 7), cv::NORM_INF), 0.0);
}

TEST(SimSensor, ConcurrentConstUseGivesTheSameFrames) {
  // The daemon may render from one thread while another reads the renderer: const use is thread-safe.
  const SimSpec s = spec({"sensor.noise=true", "scene.type=sphere", "scene.height_mm=0.3", "scene.size_mm=1.2"});
  const Renderer r(s, -0.2, 0.2);
  std::vector<cv::Mat> expected;
  for (int k = 0; k < 6; ++k) expected.push_back(r.renderFrame(-0.1 + 0.03 * k, k % 4, k, 1));
  std::vector<cv::Mat> got(12);
  std::vector<std::thread> pool;
  for (int t = 0; t < 2; ++t)
    pool.emplace_back([&, t] {
      for (int k = 0; k < 6; ++k) got[t * 6 + k] = r.renderFrame(-0.1 + 0.03 * k, k % 4, k, 2);
    });
  for (auto &th : pool) th.join();
  for (int i = 0; i < 12; ++i) EXPECT_EQ(cv::norm(got[i], expected[i % 6], cv::NORM_INF), 0.0) << i;
}

TEST(SimSensor, NoiseHasTheModelledVariance) {
  // Uniform albedo, vertical light: every pixel has the same signal, so the spread is the noise alone.
  const SimSpec s = spec({"sensor.noise=true", "sensor.bits=16", "texture.contrast=0", "lights={directions: [[0, 0, 1]]}",
                          "sensor.full_well_e=20000", "sensor.read_noise_e=30"});
  const Renderer r(s, -0.1, 0.1);
  const cv::Mat img = r.renderFrame(0.0, 0, 3);
  cv::Scalar mean, sd;
  cv::meanStdDev(img, mean, sd);
  const double gain = 65535.0 / 20000.0;
  const double electrons = s.texture.mean * 20000.0;
  EXPECT_NEAR(mean[0], electrons * gain, 0.01 * electrons * gain);
  EXPECT_NEAR(sd[0], std::sqrt(electrons + 30.0 * 30.0) * gain, 0.08 * std::sqrt(electrons + 900.0) * gain);
}

TEST(SimSensor, SixteenBitUsesTheFullRangeAndMatchesEightBit) {
  const std::vector<std::string> o{"texture.mean=0.85", "texture.contrast=0.2", "lights={directions: [[0, 0, 1]]}"};
  const SimSpec s16 = spec(o + std::vector<std::string>{"sensor.bits=16"});
  const SimSpec s8 = spec(o);
  const Renderer r16(s16, -0.1, 0.1), r8(s8, -0.1, 0.1);
  const cv::Mat a = r16.renderFrame(0.0, 0, 0);
  const cv::Mat b = r8.renderFrame(0.0, 0, 0);
  ASSERT_EQ(a.type(), CV_16UC1);
  ASSERT_EQ(b.type(), CV_8UC1);
  double lo, hi;
  cv::minMaxLoc(a, &lo, &hi);
  EXPECT_GT(hi, 0.9 * 65535.0);
  cv::Mat a8;
  a.convertTo(a8, CV_64F, 255.0 / 65535.0);
  cv::Mat b64;
  b.convertTo(b64, CV_64F);
  EXPECT_LE(cv::norm(a8, b64, cv::NORM_INF), 0.51);
  // Over-exposure clips instead of wrapping.
  const Renderer bright(spec(o + std::vector<std::string>{"sensor.bits=16", "sensor.exposure=3"}), -0.1, 0.1);
  cv::minMaxLoc(bright.renderFrame(0.0, 0, 0), &lo, &hi);
  EXPECT_EQ(hi, 65535.0);
  EXPECT_GT(lo, 30000.0);
}

TEST(SimSchedule, DroppedFramesLeaveGapsAndLightFollowsTheIndex) {
  const SimSpec s = spec({"transport.frames=200", "transport.drop=0.1", "transport.drop_list=[5, 6]",
                          "transport.jitter=0.15"});
  const Schedule sc = makeSchedule(s);
  ASSERT_EQ(sc.frames.size() + sc.dropped.size(), 200u);
  EXPECT_GT(sc.dropped.size(), 8u);
  EXPECT_LT(sc.dropped.size(), 40u);
  std::set<int64_t> present;
  for (const auto &f : sc.frames) present.insert(f.index);
  EXPECT_FALSE(present.count(5));
  EXPECT_FALSE(present.count(6));
  for (size_t i = 0; i < sc.frames.size(); ++i) {
    const FrameRecord &f = sc.frames[i];
    EXPECT_EQ(f.light, f.index % 4);
    EXPECT_EQ(f.timestampNs, std::llround(f.index * 1e9 / 200.0));
    if (i > 0) {
      EXPECT_GT(f.index, sc.frames[i - 1].index);
      EXPECT_GT(f.transportMm, sc.frames[i - 1].transportMm);
    }
  }
  // Jitter: per-index steps vary within ±15 % of the nominal, and do vary.
  const Schedule all = makeSchedule(spec({"transport.frames=200", "transport.jitter=0.15"}));
  ASSERT_EQ(all.frames.size(), 200u);
  double lo = 1e9, hi = -1e9;
  for (size_t i = 1; i < all.frames.size(); ++i) {
    const double step = (all.frames[i].transportMm - all.frames[i - 1].transportMm) / s.transport.stepMm();
    lo = std::min(lo, step), hi = std::max(hi, step);
  }
  EXPECT_GE(lo, 0.85 - 1e-9);
  EXPECT_LE(hi, 1.15 + 1e-9);
  EXPECT_GT(hi - lo, 0.1);
  // Centred: the middle of the scan is at T = 0.
  EXPECT_NEAR(all.transportMinMm + all.transportMaxMm, 0.0, 1e-9);
}

TEST(SimSpec, RejectsUnknownKeysAndBadValues) {
  EXPECT_THROW(spec({"scene.heigth_mm=0.3"}), SpecError);
  EXPECT_THROW(spec({"sensor.bits=12"}), SpecError);
  EXPECT_THROW(spec({"scene.type=cube"}), SpecError);
  EXPECT_THROW(spec({"transport.jitter=1.5"}), SpecError);
  EXPECT_THROW(spec({"lights.count=9"}), SpecError);
  try {
    (void)spec({"render.supersampel=3"});
    FAIL() << "no error";
  } catch (const SpecError &e) {
    EXPECT_NE(std::string(e.what()).find("render.supersampel"), std::string::npos) << e.what();
  }
  EXPECT_EQ(spec({"render.supersample=3"}).render.supersample, 3);
}

TEST(SimSpec, PresetsPutAllFeaturesInsideTheMiddleThird) {
  std::vector<std::pair<std::string, int>> cases;
  for (const auto &[name, description] : presetList()) {
    if (name.find("-full") != std::string::npos) continue;
    cases.emplace_back(name, 1);
    // The photo presets place the part by the seed: the tuning seed, held-out seeds and a few more.
    if (name.rfind("photo-", 0) == 0)
      for (int seed : {2, 3, 4, 5, 101, 102, 103, 104, 105}) cases.emplace_back(name, seed);
  }
  for (const auto &[name, seed] : cases) {
    const SimSpec s = buildSpec(name, {}, {"seed=" + std::to_string(seed)});
    EXPECT_EQ(s.sensor.width, 320) << name;
    EXPECT_GE(s.transport.frames, 140) << name;
    EXPECT_LE(s.transport.frames, 180) << name;
    const double pxPerFrame = s.transport.stepMm() / s.optics.pixelPitchMm;
    EXPECT_GT(pxPerFrame, 1.5) << name;
    EXPECT_LT(pxPerFrame, 3.0) << name;
    const Scene scene(s.scene, s.texture, s.featureRegion, s.optics.pixelPitchMm, s.seed);
    const RectMm &fr = s.featureRegion;
    EXPECT_NEAR(fr.x1 - fr.x0, s.sensor.width / 3.0 * s.optics.pixelPitchMm, 1e-9);
    // Outside the feature region there is plate only.
    const double p = s.optics.pixelPitchMm;
    int outside = 0;
    for (double y = fr.y0 - 150 * p; y <= fr.y1 + 150 * p; y += 0.7 * p)
      for (double x = fr.x0 - 100 * p; x <= fr.x1 + 100 * p; x += 0.7 * p) {
        if (fr.contains(x, y)) continue;
        ++outside;
        ASSERT_NEAR(scene.heightAt(x, y), scene.plateAt(x, y), 1e-12) << name << " at " << x << "," << y;
      }
    EXPECT_GT(outside, 1000);
    for (const auto &st : stepTruth(s)) {
      EXPECT_GT(st.floor.x1 - st.floor.x0, 4 * p) << name << " " << st.name;
      for (const RectMm &ref : st.reference) {
        EXPECT_TRUE(fr.contains(ref.x0, ref.y0) && fr.contains(ref.x1, ref.y1)) << name << " " << st.name;
      }
    }
  }
  EXPECT_THROW(buildSpec("no-such-preset", {}, {}), SpecError);
  const SimSpec full = buildSpec("ei-pyramid-full", {}, {});
  EXPECT_EQ(full.sensor.width, 2320);
  EXPECT_NEAR(*full.optics.projectionCenterMm, 100.0, 1e-9);
  EXPECT_NEAR(*buildSpec("ei-pyramid", {}, {}).optics.projectionCenterMm, 100.0 * 240.0 / 1728.0, 1e-6);
  EXPECT_NEAR(*buildSpec("sensors-trenches", {}, {}).optics.projectionCenterMm, -4.8 * 240.0 / 1728.0, 1e-6);
}

// Photographic texture: drawn and placed by the seed, deterministic, textureless rectangles uniform.
TEST(SimScene, PhotoTextureIsSeededDeterministicAndKeepsUniformAreas) {
  const std::vector<std::string> photo{"texture.source=photo", "texture.mean=0.5", "texture.contrast=1"};
  const SimSpec a = spec(photo);
  ASSERT_FALSE(a.texture.photo.empty());
  EXPECT_NE(a.resolvedYaml.find("photo: " + a.texture.photo), std::string::npos) << a.resolvedYaml;
  auto sceneOf = [](const SimSpec &s) {
    return Scene(s.scene, s.texture, s.featureRegion, s.optics.pixelPitchMm, s.seed);
  };
  auto albedo = [&](const SimSpec &s) {
    const Scene sc = sceneOf(s);
    std::vector<double> v;
    for (double y = -2.0; y <= 2.0; y += 0.037)
      for (double x = -1.5; x <= 1.5; x += 0.041) v.push_back(sc.albedoAt(x, y));
    return v;
  };
  const std::vector<double> a1 = albedo(a), a2 = albedo(a);
  EXPECT_EQ(a1, a2);
  double mean = 0.0, sq = 0.0;
  for (double v : a1) mean += v / a1.size();
  for (double v : a1) sq += (v - mean) * (v - mean) / a1.size();
  EXPECT_GT(std::sqrt(sq), 0.05) << a.texture.photo; // a photo, not a flat image
  // Another seed: another photo or another placement.
  const SimSpec b = spec(photo + std::vector<std::string>{"seed=5"});
  EXPECT_NE(albedo(b), a1);

  // A uniform image: albedo mean·gain everywhere, gain in [0.8, 1.2]. A textureless rectangle on a real
  // photo with the same seed has that same albedo, and only there.
  const ici::test::TempDir tmp("ici_sim_photo");
  const std::string flat = (tmp.path() / "flat.png").string();
  ASSERT_TRUE(cv::imwrite(flat, cv::Mat(40, 50, CV_8UC1, cv::Scalar(77))));
  const Scene uniform = sceneOf(spec(photo + std::vector<std::string>{"texture.photo=" + flat}));
  const double level = uniform.albedoAt(0.3, -0.2);
  EXPECT_GE(level, 0.5 * 0.8 - 1e-9);
  EXPECT_LE(level, 0.5 * 1.2 + 1e-9);
  for (double x = -3.0; x <= 3.0; x += 0.173) EXPECT_NEAR(uniform.albedoAt(x, 0.9 * x - 1.0), level, 1e-6) << x;
  const SimSpec banded = spec(photo + std::vector<std::string>{"texture.textureless_px=[[-20, 10, 20, 30]]"});
  ASSERT_EQ(banded.texture.textureless.size(), 1u);
  EXPECT_NEAR(banded.texture.textureless[0].y1, 30 * 0.022, 1e-12);
  const Scene band = sceneOf(banded);
  int differs = 0;
  for (double x = -0.4; x <= 0.4; x += 0.02) {
    EXPECT_DOUBLE_EQ(band.albedoAt(x, 0.4), level) << x;       // inside: |x| <= 0.44, y 0.22..0.66 mm
    differs += std::abs(band.albedoAt(x, 1.0) - level) > 1e-3; // outside: the photo
  }
  EXPECT_GT(differs, 10);

  // Bad input names the key.
  try {
    (void)sceneOf(spec(photo + std::vector<std::string>{"texture.photo=/nonexistent/x.jpg"}));
    FAIL() << "no error";
  } catch (const SpecError &e) {
    EXPECT_NE(std::string(e.what()).find("texture.photo"), std::string::npos) << e.what();
  }
  EXPECT_THROW(spec({"texture.source=wallpaper"}), SpecError);
  EXPECT_THROW(spec({"texture.textureless_px=[[1, 2, 0, 3]]"}), SpecError);
}

// scene.placement_jitter_px: the seed moves the centre and every feature by the same bounded shift.
TEST(SimSpec, PlacementJitterMovesTheWholePartBySeed) {
  const std::vector<std::string> part{"scene.type=pyramid",
                                      "scene.features=[{name: t, height_mm: -0.05, rect_mm: [0.1, 0.1, 0.3, 0.5]}]"};
  const SimSpec still = spec(part);
  std::set<std::pair<double, double>> shifts;
  for (int seed : {1, 2, 3}) {
    const SimSpec s =
        spec(part + std::vector<std::string>{"scene.placement_jitter_px=6", "seed=" + std::to_string(seed)});
    const double dx = s.scene.centerMm.x - still.scene.centerMm.x, dy = s.scene.centerMm.y - still.scene.centerMm.y;
    EXPECT_LE(std::abs(dx), 6 * 0.022 + 1e-12);
    EXPECT_LE(std::abs(dy), 6 * 0.022 + 1e-12);
    ASSERT_EQ(s.scene.steps.size(), 1u);
    EXPECT_NEAR(s.scene.steps[0].rect.x0 - still.scene.steps[0].rect.x0, dx, 1e-12);
    EXPECT_NEAR(s.scene.steps[0].rect.y1 - still.scene.steps[0].rect.y1, dy, 1e-12);
    const SimSpec again =
        spec(part + std::vector<std::string>{"scene.placement_jitter_px=6", "seed=" + std::to_string(seed)});
    EXPECT_EQ(again.scene.centerMm.x, s.scene.centerMm.x);
    shifts.insert({dx, dy});
  }
  EXPECT_EQ(shifts.size(), 3u);
}

TEST(SimTruth, StepRectanglesLieOnFloorAndPlate) {
  const SimSpec s = buildSpec("sensors-trenches", {}, {});
  const Scene scene(s.scene, s.texture, s.featureRegion, s.optics.pixelPitchMm, s.seed);
  const auto steps = stepTruth(s);
  ASSERT_EQ(steps.size(), 3u);
  std::set<long> depthsUm;
  for (const auto &st : steps) {
    depthsUm.insert(std::lround(st.depthMm * 1000));
    for (double fx : {0.0, 0.5, 1.0})
      for (double fy : {0.0, 0.5, 1.0}) {
        const double x = st.floor.x0 + fx * (st.floor.x1 - st.floor.x0);
        const double y = st.floor.y0 + fy * (st.floor.y1 - st.floor.y0);
        EXPECT_NEAR(scene.plateAt(x, y) - scene.heightAt(x, y), st.depthMm, 1e-12) << st.name;
        for (const auto &ref : st.reference) {
          const double rx = ref.x0 + fx * (ref.x1 - ref.x0), ry = ref.y0 + fy * (ref.y1 - ref.y0);
          EXPECT_NEAR(scene.heightAt(rx, ry), scene.plateAt(rx, ry), 1e-12) << st.name;
        }
      }
  }
  EXPECT_EQ(depthsUm, (std::set<long>{25, 50, 100}));
}

TEST(SimScan, WritesAScanThatScanReaderAccepts) {
  const auto dir = std::filesystem::temp_directory_path() / ("ici_sim_test_" + std::to_string(::getpid()));
  std::filesystem::remove_all(dir);
  const SimSpec s = spec({"transport.frames=12", "transport.drop_list=[3]", "sensor.noise=true", "scene.type=pyramid",
                          "scene.size_mm=1.0"});
  const SimSummary sum = simulateScan(s, dir);
  EXPECT_EQ(sum.framesWritten, 11);
  EXPECT_EQ(sum.framesDropped, 1);

  const ScanReader reader(dir);
  ASSERT_EQ(reader.frames().size(), 11u);
  EXPECT_EQ(reader.info().lights.size(), 4u);
  EXPECT_EQ(reader.info().sensor.width, 128);
  EXPECT_NEAR(*reader.info().optics.projectionCenterMm, *s.optics.projectionCenterMm, 1e-9);
  for (const auto &f : reader.frames()) {
    EXPECT_NE(f.index, 3);
    EXPECT_EQ(f.light, f.index % 4);
  }
  // A stored frame is exactly what the renderer produces for that index on its own.
  const FrameRecord &f = reader.frames()[5];
  const Schedule sc = makeSchedule(s);
  const Renderer r(s, sc.transportMinMm, sc.transportMaxMm);
  EXPECT_EQ(cv::norm(reader.readFrame(f), r.renderFrame(f.transportMm, f.light, f.index), cv::NORM_INF), 0.0);

  const cv::Mat h = readImage(dir / "truth" / "height.tiff");
  const cv::Mat a = readImage(dir / "truth" / "albedo.tiff");
  ASSERT_EQ(h.type(), CV_32FC1);
  ASSERT_EQ(a.type(), CV_32FC1);
  EXPECT_EQ(h.cols, 128);
  const int expectedRows = 96 + static_cast<int>(std::ceil((sc.transportMaxMm - sc.transportMinMm) / 0.022));
  EXPECT_EQ(h.rows, expectedRows);
  double lo, hi;
  cv::minMaxLoc(h, &lo, &hi);
  EXPECT_NEAR(hi, 0.4, 0.02);
  EXPECT_NEAR(lo, 0.0, 1e-9);
  std::ifstream ty(dir / "truth" / "truth.yaml");
  std::stringstream ss;
  ss << ty.rdbuf();
  EXPECT_NE(ss.str().find("grid: {origin_mm: ["), std::string::npos);
  EXPECT_NE(ss.str().find("size: [128, " + std::to_string(expectedRows) + "]"), std::string::npos);
  std::ifstream sy(dir / "scan.yaml");
  std::stringstream ys;
  ys << sy.rdbuf();
  EXPECT_NE(ys.str().find("simulation:"), std::string::npos);
  std::filesystem::remove_all(dir);
}

} // namespace
} // namespace ici::sim
