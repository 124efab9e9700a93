// Integrator: where a sample lands. Each sample is splatted bilinearly into the four grid cells around
// the object point it saw (DESIGN §1's objectFromPixel at its own height and its frame's transport,
// then StreamGrid's column and row); add() computes that projection per row and column, and this test
// checks it against the projection itself, sample by sample, for entocentric and telecentric optics and
// both transport directions.

#include <gtest/gtest.h>

#include <cmath>
#include <set>
#include <utility>

#include <opencv2/imgproc.hpp>

#include "core/integrator.h"

namespace {

struct Case {
  const char *name;
  bool telecentric;
  int direction;
};

class IntegratorPlacement : public ::testing::TestWithParam<Case> {};

TEST_P(IntegratorPlacement, EachSampleLandsInTheFourCellsAroundItsObjectPoint) {
  const Case k = GetParam();
  ici::Optics optics;
  optics.pixelPitchMm = 0.022;
  if (!k.telecentric) optics.projectionCenterMm = 40.0;
  optics.u0 = 15.5;
  optics.v0 = 11.5;
  ici::StreamGrid grid;
  grid.pitchMm = 0.02; // not the pixel pitch, so the column and row scales are not 1
  grid.width = 48;
  grid.x0Mm = -0.45;
  grid.direction = k.direction;
  grid.yStartMm = k.direction > 0 ? 0.40 : -0.40;
  const int bandRows = 64;

  // One sample at a time, each on its own: (u, v, h, transport).
  struct Sample {
    int u, v;
    float h;
    double transportMm;
  };
  const Sample samples[] = {{3, 2, 0.0f, 0.0}, {17, 9, 0.8f, 0.013}, {30, 20, -0.6f, -0.031}, {8, 15, 1.7f, 0.05}};
  for (const Sample &s : samples) {
    ici::Integrator integrator(optics, grid, bandRows, 1, ici::FusionParams{}, 0.01);
    ici::FrameEstimate e;
    e.record.transportMm = s.transportMm;
    e.image = cv::Mat(24, 32, CV_32F, cv::Scalar(0.5));
    e.height = cv::Mat(24, 32, CV_32F, cv::Scalar(NAN));
    e.confidence = cv::Mat(24, 32, CV_32F, cv::Scalar(0.0));
    e.weight = cv::Mat(24, 32, CV_32F, cv::Scalar(0.0));
    e.height.at<float>(s.v, s.u) = s.h;
    e.confidence.at<float>(s.v, s.u) = 0.9f;
    e.weight.at<float>(s.v, s.u) = 4.0f;
    integrator.add(0, e);

    const ici::Point2 obj = optics.objectFromPixel(s.u, s.v, s.h, s.transportMm);
    const double fc = grid.colOf(obj.x), fr = grid.rowOf(obj.y);
    ASSERT_GE(fr, 0.0) << k.name;
    ASSERT_LT(fr + 2, bandRows) << k.name;
    const int c0 = static_cast<int>(std::floor(fc));
    const auto r0 = static_cast<int64_t>(std::floor(fr));
    // Away from a cell edge, so the expected corners do not hinge on rounding.
    ASSERT_GT(std::min(fc - c0, 1.0 - (fc - c0)), 1e-6) << k.name;
    ASSERT_GT(std::min(fr - r0, 1.0 - (fr - r0)), 1e-6) << k.name;
    EXPECT_EQ(integrator.rowsReached(), r0 + 2) << k.name;

    std::set<std::pair<int64_t, int>> cells; // the cells that received the sample
    ici::GridRow row;
    row.allocate(1, grid.width);
    while (integrator.firstOpenRow() < r0 + 2) {
      integrator.closeRow(row);
      for (int c = 0; c < grid.width; ++c) {
        const float h = row.lightHeight[0].at<float>(0, c);
        if (std::isfinite(h)) {
          cells.insert({row.j, c});
          EXPECT_NEAR(h, s.h, 1e-6) << k.name;
        }
      }
    }
    const std::set<std::pair<int64_t, int>> expected = {{r0, c0}, {r0, c0 + 1}, {r0 + 1, c0}, {r0 + 1, c0 + 1}};
    EXPECT_EQ(cells, expected) << k.name << ": sample (" << s.u << ", " << s.v << ") h " << s.h << " at column "
                               << fc << ", row " << fr;
  }
}

INSTANTIATE_TEST_SUITE_P(Optics, IntegratorPlacement,
                         ::testing::Values(Case{"entocentric, Y falls with j", false, 1},
                                           Case{"entocentric, Y grows with j", false, -1},
                                           Case{"telecentric, Y falls with j", true, 1},
                                           Case{"telecentric, Y grows with j", true, -1}));

// The confidence of a cell does not count the frames that measured it (issue 8): a cell that one frame
// covers fully and measures well gets the confidence that five frames agreeing with it give it. (A cell
// at the footprint's edge, which each view covers only in part, gathers evidence up to one view's worth.)
TEST(IntegratorConfidence, DoesNotGrowWithTheNumberOfViews) {
  ici::Optics optics;
  optics.pixelPitchMm = 0.02;
  optics.projectionCenterMm = 40.0;
  optics.u0 = 15.5;
  optics.v0 = 11.5;
  ici::StreamGrid grid;
  grid.pitchMm = 0.02;
  grid.width = 48;
  grid.x0Mm = -0.45;
  grid.direction = 1;
  grid.yStartMm = 0.40;
  auto confidenceAfter = [&](int views) {
    ici::Integrator integrator(optics, grid, 64, 1, ici::FusionParams{}, 0.01);
    ici::FrameEstimate e;
    e.image = cv::Mat(24, 32, CV_32F, cv::Scalar(0.5));
    e.height = cv::Mat(24, 32, CV_32F, cv::Scalar(0.05));
    e.confidence = cv::Mat(24, 32, CV_32F, cv::Scalar(0.8));
    e.weight = cv::Mat(24, 32, CV_32F, cv::Scalar(4.0));
    for (int k = 0; k < views; ++k) integrator.add(0, e);
    ici::GridRow row;
    row.allocate(1, grid.width);
    cv::Mat conf(0, grid.width, CV_32F);
    while (integrator.firstOpenRow() < integrator.rowsReached()) {
      integrator.closeRow(row);
      conf.push_back(row.conf);
    }
    return conf;
  };
  const cv::Mat one = confidenceAfter(1), five = confidenceAfter(5);
  ASSERT_EQ(one.size(), five.size());
  // Interior cells: every cell within 2 of them was measured, so one view covers them fully.
  cv::Mat seen = one > 0.0f, interior;
  cv::erode(seen, interior, cv::Mat::ones(5, 5, CV_8U), cv::Point(-1, -1), 1, cv::BORDER_CONSTANT, 0);
  int compared = 0;
  for (int j = 0; j < one.rows; ++j) {
    for (int c = 0; c < one.cols; ++c) {
      if (!interior.at<uint8_t>(j, c)) continue;
      EXPECT_NEAR(one.at<float>(j, c), five.at<float>(j, c), 1e-4) << "cell (" << j << ", " << c << ")";
      EXPECT_GT(one.at<float>(j, c), 0.75f) << "one good view must make a measured cell";
      ++compared;
    }
  }
  EXPECT_GT(compared, 200);
}

} // namespace
