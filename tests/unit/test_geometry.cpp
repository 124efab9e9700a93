#include <gtest/gtest.h>

#include "core/geometry.h"

using ici::Optics;

namespace {

Optics ento() { return Optics{0.022, 13.9, 159.5, 119.5}; }
Optics hyper() { return Optics{0.0007, -0.667, 159.5, 119.5}; }

} // namespace

TEST(Geometry, ProjectionRoundTrip) {
  for (const Optics &o : {ento(), hyper()}) {
    for (double h : {-0.05, 0.0, 0.03}) {
      const ici::Point2 px = o.pixelFromObject(0.3 * o.pixelPitchMm * 100, -0.2 * o.pixelPitchMm * 100, h, 0.01);
      const ici::Point2 obj = o.objectFromPixel(px.x, px.y, h, 0.01);
      EXPECT_NEAR(obj.x, 0.3 * o.pixelPitchMm * 100, 1e-12);
      EXPECT_NEAR(obj.y, -0.2 * o.pixelPitchMm * 100, 1e-12);
    }
  }
}

TEST(Geometry, DisparityMatchesProjectionDifference) {
  // The disparity is the part of the motion between two frames that the known shift ΔT/p does not explain.
  for (const Optics &o : {ento(), hyper()}) {
    const double dT = 30 * o.pixelPitchMm;
    for (double h : {-0.04 * std::abs(o.zc()), 0.05 * std::abs(o.zc())}) {
      const double v0 = o.pixelFromObject(0.1, 0.2, h, 0.0).y;
      const double v1 = o.pixelFromObject(0.1, 0.2, h, dT).y;
      const double d = v1 - v0 - dT / o.pixelPitchMm;
      EXPECT_NEAR(o.disparityFromHeight(h, dT / o.pixelPitchMm), d, 1e-9);
      EXPECT_NEAR(o.heightFromDisparity(d, dT / o.pixelPitchMm), h, 1e-9);
    }
  }
}

TEST(Geometry, HypercentricMagnifiesDeeperPoints) {
  // Zc < 0: a point below the reference plane appears larger (further from the principal point).
  const Optics o = hyper();
  EXPECT_GT(o.scale(-0.1), 1.0);
  EXPECT_LT(ento().scale(-1.0), 1.0);
}

TEST(Geometry, TelecentricHasNoParallax) {
  Optics o{0.01, std::nullopt, 10, 10};
  EXPECT_TRUE(o.telecentric());
  EXPECT_EQ(o.disparityFromHeight(1.0, 20), 0.0);
  EXPECT_TRUE(std::isnan(o.heightFromDisparity(0.5, 20)));
}

TEST(Geometry, GridCoordinates) {
  ici::Grid g{-1.0, 2.0, 0.5, 10, 8};
  EXPECT_DOUBLE_EQ(g.xOf(3), 0.5);
  EXPECT_DOUBLE_EQ(g.rowOf(g.yOf(5)), 5);
}
