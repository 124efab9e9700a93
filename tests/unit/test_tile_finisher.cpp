// The tile finisher's fill limit (tgv.fill_limit_px): the regulariser inpaints cells near measured ones,
// and a cell farther than the limit from every measured cell stays unknown (NaN, confidence 0). Its
// confidence: the calibration, and the normals-only band falling with the distance to a measured cell. A
// lone strong wrong match does not survive the outlier test. Lone weak matches on a plate do not shape
// where TGV starts, and one light's lone strong match is no side of the occlusion fill.

#include <gtest/gtest.h>

#include <atomic>
#include <cmath>
#include <cstring>
#include <thread>
#include <vector>

#include "core/tile_finisher.h"
#include "sim/sim_spec.h"

namespace {

constexpr int kWidth = 160;
constexpr int kRows = 150;
constexpr int kMeasuredCols = 40; // columns [0, 40) measured on every row, the rest never

struct Cell {
  float height, conf;
};

// The finisher on a small grid: kWidth columns at 20 um, tiles of 64 with a 16-cell halo, 30 iterations.
ici::FinisherSetup smallSetup() {
  ici::FinisherSetup setup;
  setup.info = ici::sim::buildSpec("ei-flat", {}, {}).scanInfo();
  setup.grid.pitchMm = 0.02;
  setup.grid.width = kWidth;
  setup.grid.direction = -1; // Y grows with j: tile rows are j rows in order
  setup.params.tgv.iterations = 30;
  setup.params.tgv.tileSize = 64;
  setup.params.tgv.halo = 16;
  setup.heightUnitMm = 0.17;
  setup.sigmaRefMm = 0.02;
  return setup;
}

// One input cell: the fused height and confidence, and light s's (the same for every light unless set).
struct Input {
  float height = NAN, conf = 0.0f;
  std::vector<float> lightHeight, lightConf; // empty: every light as the fused cell
};

// Feeds kRows rows of cells (input(j, c, lights)) to a finisher made from setup and returns every output
// cell by (j, column).
template <typename InputOf> std::vector<std::vector<Cell>> run(ici::TileFinisher &finisher, int lights, InputOf input) {
  std::vector<std::vector<Cell>> out(kRows, std::vector<Cell>(kWidth, Cell{-1e9f, -1.0f}));
  const auto sink = [&](const ici::Tile &t) {
    for (int r = 0; r < t.height.rows; ++r) {
      const int64_t j = t.tileRow * finisher.tileSide() + r;
      for (int c = 0; c < t.height.cols; ++c)
        out[static_cast<size_t>(j)][static_cast<size_t>(t.tileCol * finisher.tileSide() + c)] = {
            t.height.at<float>(r, c), t.confidence.at<float>(r, c)};
    }
  };
  ici::GridRow row;
  row.allocate(lights, kWidth);
  for (int j = 0; j < kRows; ++j) {
    row.j = j;
    for (int c = 0; c < kWidth; ++c) {
      const Input in = input(j, c, lights);
      row.height.at<float>(0, c) = in.height;
      row.conf.at<float>(0, c) = in.conf;
      for (int s = 0; s < lights; ++s) {
        const auto si = static_cast<size_t>(s);
        row.lightHeight[si].at<float>(0, c) = in.lightHeight.empty() ? in.height : in.lightHeight[si];
        row.lightConf[si].at<float>(0, c) = in.lightConf.empty() ? in.conf : in.lightConf[si];
        row.lightTex[si].at<float>(0, c) = 0.5f;
      }
    }
    finisher.addRow(row, sink);
  }
  finisher.finish(sink);
  return out;
}

// Runs the finisher over kRows rows and returns every output cell by (j, column).
// spikeMm > 0: one measured cell (kSpikeJ, kSpikeC) reads that much higher, at confidence kSpikeConf.
constexpr int kSpikeJ = kRows / 2, kSpikeC = 20;
constexpr float kSpikeConf = 0.6f;
// fork: shares the TGV solves through it (a helper thread serves it); *helped: the tiles the helper solved.
std::vector<std::vector<Cell>> finish(int fillLimitPx, std::vector<double> calRaw = {}, std::vector<double> calP = {},
                                      bool photometric = false, float spikeMm = 0.0f, ici::ForkJoin *fork = nullptr,
                                      int64_t *helped = nullptr) {
  ici::FinisherSetup setup = smallSetup();
  setup.params.photometric.enabled = photometric;
  setup.params.fillLimitPx = fillLimitPx;
  setup.params.anchorLimitPx = 0; // these tests are about the fill limit; the anchor limit has its own below
  setup.params.fusion.calibrationRaw = std::move(calRaw);
  setup.params.fusion.calibrationProbability = std::move(calP);
  ici::TileFinisher finisher(setup);
  finisher.setForkJoin(fork);
  auto out = run(finisher, static_cast<int>(setup.info.lights.size()), [&](int j, int c, int) {
    const bool measured = c < kMeasuredCols;
    const bool spike = spikeMm > 0.0f && j == kSpikeJ && c == kSpikeC;
    return Input{measured ? 0.1f + 0.001f * static_cast<float>(c) + (spike ? spikeMm : 0.0f) : NAN,
                 spike      ? kSpikeConf
                 : measured ? 0.8f
                            : 0.0f,
                 {},
                 {}};
  });
  if (helped) *helped = finisher.tilesSolvedByHelper();
  return out;
}

} // namespace

TEST(TileFinisherFillLimit, CellsBeyondTheLimitStayUnknown) {
  constexpr int kLimit = 10;
  const auto out = finish(kLimit);
  for (int j = 0; j < kRows; ++j) {
    for (int c = 0; c < kWidth; ++c) {
      const Cell &k = out[static_cast<size_t>(j)][static_cast<size_t>(c)];
      ASSERT_GE(k.conf, 0.0f) << "cell (" << j << ", " << c << ") was never written";
      const int distance = c - (kMeasuredCols - 1); // to the nearest measured column
      if (distance <= kLimit) {
        EXPECT_TRUE(std::isfinite(k.height)) << "cell (" << j << ", " << c << ") at " << distance;
      } else {
        EXPECT_TRUE(std::isnan(k.height)) << "cell (" << j << ", " << c << ") at " << distance;
        EXPECT_EQ(k.conf, 0.0f);
      }
      if (distance > 0 && distance <= kLimit) {
        EXPECT_EQ(k.conf, 0.0f) << "a filled cell is not measured";
      }
    }
  }
}

TEST(TileFinisherFillLimit, AllFillsEveryCell) {
  const auto out = finish(0);
  for (const auto &row : out) {
    for (const Cell &k : row) {
      EXPECT_TRUE(std::isfinite(k.height));
    }
  }
}

// The calibration maps the raw confidence through its knots; nothing measured stays 0.
TEST(TileFinisherCalibration, MapsTheRawConfidenceThroughItsKnots) {
  const auto raw = finish(10);
  const auto cal = finish(10, {0.2, 0.4}, {0.5, 0.95});
  int measured = 0;
  for (int j = 0; j < kRows; ++j) {
    for (int c = 0; c < kWidth; ++c) {
      const Cell &r = raw[static_cast<size_t>(j)][static_cast<size_t>(c)];
      const Cell &k = cal[static_cast<size_t>(j)][static_cast<size_t>(c)];
      EXPECT_EQ(std::isnan(r.height), std::isnan(k.height));
      if (!(r.conf > 0)) {
        EXPECT_EQ(k.conf, 0.0f) << "(" << j << ", " << c << ")";
        continue;
      }
      ++measured;
      const float expect = r.conf >= 0.4f ? 0.95f : r.conf <= 0.2f ? r.conf * 2.5f : 0.5f + (r.conf - 0.2f) * 2.25f;
      EXPECT_NEAR(k.conf, expect, 1e-5) << "raw " << r.conf;
    }
  }
  EXPECT_GT(measured, kRows * kMeasuredCols / 2);
}

namespace {

// The raw confidence of a cell only the normals shaped, by its distance to the measured columns (the
// middle row; photometric stereo on, the calibration off).
std::vector<float> normalsOnlyConfidence() {
  const auto out = finish(16, {}, {}, true);
  std::vector<float> conf;
  for (int c = kMeasuredCols; c < kWidth; ++c) conf.push_back(out[kRows / 2][static_cast<size_t>(c)].conf);
  return conf;
}

} // namespace

// A normals-only cell's confidence falls with its distance to the nearest stereo-measured cell (halved
// every 4 cells), so that the calibration can tell a short bridge from a long one; past the fill limit
// nothing is reported.
TEST(TileFinisherNormalsOnly, ConfidenceFallsWithTheDistanceToAMeasuredCell) {
  const auto conf = normalsOnlyConfidence(); // conf[d - 1]: d cells from the last measured column
  ASSERT_GT(conf[0], 0.0f) << "the normals shaped the first unmeasured column";
  ASSERT_LT(conf[0], 1e-6f) << "in the band below every stereo confidence";
  for (int d = 2; d <= 16; ++d) EXPECT_LE(conf[d - 1], conf[d - 2] * 1.0001f) << "distance " << d;
  EXPECT_NEAR(conf[8] / conf[0], std::exp2(-8.0f / 4.0f), 0.05f) << "9 cells against 1";
  EXPECT_EQ(conf[16], 0.0f) << "17 cells away, past the fill limit";
}

// A lone wrong match loses its data to the outlier test even when its confidence is high (a smooth
// photographic area: one light's match, no other sample there to disagree), so TGV does not keep it as a
// spike; its neighbours' height is what the cell reports.
TEST(TileFinisherOutliers, ALoneStrongWrongMatchIsOverruledByItsNeighbours) {
  constexpr float kSpikeMm = 1.5f;
  const auto out = finish(16, {}, {}, true, kSpikeMm);
  const float expect = 0.1f + 0.001f * static_cast<float>(kSpikeC);
  const Cell &k = out[kSpikeJ][kSpikeC];
  EXPECT_NEAR(k.height, expect, 0.02f) << "the spike of " << kSpikeMm << " mm at confidence " << kSpikeConf << " stood";
  const Cell &n = out[kSpikeJ][kSpikeC + 3];
  EXPECT_NEAR(n.height, expect + 0.003f, 0.02f) << "a neighbour took the spike";
}

// The daemon lends its idle matchers to TGV (core/tile_finisher.h): tiles a helper thread solves are the
// same bits as tiles solved on the finisher's own thread.
TEST(TileFinisherForkJoin, AHelperSolvesTilesToTheSameBits) {
  const auto alone = finish(16, {}, {}, true);
  ici::ForkJoin fork;
  std::atomic<bool> stop{false};
  std::thread helper([&] {
    while (!stop.load(std::memory_order_relaxed))
      if (!fork.serve()) std::this_thread::yield();
  });
  // The helper spins on the fork; on a busy machine it may still miss a tile row, so try a few scans.
  int64_t helped = 0;
  std::vector<std::vector<Cell>> shared;
  for (int attempt = 0; attempt < 5 && helped == 0; ++attempt) shared = finish(16, {}, {}, true, 0.0f, &fork, &helped);
  stop = true;
  helper.join();
  EXPECT_GT(helped, 0) << "the helper never solved a tile";
  for (int j = 0; j < kRows; ++j)
    for (int c = 0; c < kWidth; ++c) {
      const Cell &a = alone[static_cast<size_t>(j)][static_cast<size_t>(c)];
      const Cell &b = shared[static_cast<size_t>(j)][static_cast<size_t>(c)];
      ASSERT_EQ(std::memcmp(&a, &b, sizeof a), 0)
          << "cell (" << j << ", " << c << "): " << a.height << " vs " << b.height;
    }
}

// The anchor limit (tgv.anchor_limit_px): a height stands only within the limit of a patch where two
// lights measured the surface alike. Columns [0, 40) are such a patch; elsewhere every light measured the
// cell with confidence 0.5 but each at its own height (1 mm apart, as matches on the sensor's noise do),
// except one lone cell where two lights agree by chance.
namespace {
constexpr int kLoneJ = 75, kLoneC = 130;

std::vector<std::vector<Cell>> finishDisagreeing(int anchorLimitPx, int64_t *unanchored) {
  ici::FinisherSetup setup = smallSetup();
  setup.params.fillLimitPx = 0;
  setup.params.anchorLimitPx = anchorLimitPx;
  setup.params.fusion.calibrationRaw = {};
  setup.params.fusion.calibrationProbability = {};
  ici::TileFinisher finisher(setup);
  auto out = run(finisher, static_cast<int>(setup.info.lights.size()), [](int j, int c, int lights) {
    const bool patch = c < kMeasuredCols;
    Input in{patch ? 0.1f : 0.1f + 0.5f * static_cast<float>(lights - 1), patch ? 0.8f : 0.05f, {}, {}};
    for (int s = 0; s < lights; ++s) {
      const bool lone = j == kLoneJ && c == kLoneC && s < 2;
      in.lightHeight.push_back(patch || lone ? 0.1f : 0.1f + 1.0f * static_cast<float>(s));
      in.lightConf.push_back(patch ? 0.8f : 0.5f);
    }
    return in;
  });
  *unanchored = finisher.unanchoredCells();
  return out;
}
} // namespace

TEST(TileFinisherAnchorLimit, HeightsFarFromWhereTwoLightsAgreeStayUnknown) {
  constexpr int kLimit = 20;
  int64_t unanchored = -1;
  const auto out = finishDisagreeing(kLimit, &unanchored);
  int64_t expectUnknown = 0;
  for (int j = 0; j < kRows; ++j) {
    for (int c = 0; c < kWidth; ++c) {
      const Cell &k = out[static_cast<size_t>(j)][static_cast<size_t>(c)];
      ASSERT_GE(k.conf, 0.0f) << "cell (" << j << ", " << c << ") was never written";
      // Within a cell of the limit the patch's edge decides (its corner cells have fewer neighbours).
      const int distance = c - (kMeasuredCols - 1);
      if (distance <= kLimit - 1) {
        EXPECT_TRUE(std::isfinite(k.height)) << "cell (" << j << ", " << c << ") at " << distance;
      } else if (distance > kLimit + 1) {
        ++expectUnknown;
        EXPECT_TRUE(std::isnan(k.height))
            << "cell (" << j << ", " << c << ") at " << distance << ": the lone agreement must not anchor it";
        EXPECT_EQ(k.conf, 0.0f);
      }
    }
  }
  EXPECT_GE(unanchored, expectUnknown);
  EXPECT_LE(unanchored, expectUnknown + 3 * kRows);
}

TEST(TileFinisherAnchorLimit, OffKeepsEveryHeight) {
  int64_t unanchored = -1;
  const auto out = finishDisagreeing(0, &unanchored);
  EXPECT_EQ(unanchored, 0);
  for (const auto &row : out)
    for (const Cell &k : row) EXPECT_TRUE(std::isfinite(k.height));
}

// A flat plate without usable texture beside a well-measured patch (columns [0, 40), every light alike, at
// 0.1 mm): on the plate each light's matcher lands at a random height, a millimetre either way, mostly
// with a confidence of a few thousandths and now and then one at 0.3, alone. The normals say flat (every
// light sees the same brightness). TGV must start from the patch and the normals, not from the lone
// matches: before, its start took each at its value, and lines of occlusion fill ran between any two
// lone matches at 0.3 that differed, so the plate came out as their bumps (docs/reconstruction.md,
// "Where TGV starts").
namespace {
float scatter(int j, int c, int s) { // deterministic, uniform in [-1, 1)
  uint32_t h = static_cast<uint32_t>(j) * 73856093u ^ static_cast<uint32_t>(c) * 19349663u ^
               static_cast<uint32_t>(s + 1) * 83492791u;
  h ^= h >> 13;
  h *= 0x5bd1e995u;
  h ^= h >> 15;
  return static_cast<float>(h & 0xffffu) / 32768.0f - 1.0f;
}
} // namespace

TEST(TileFinisherStart, APlateOfLoneMatchesBesideAPatchFollowsThePatchAndTheNormals) {
  ici::FinisherSetup setup = smallSetup();
  setup.params.photometric.enabled = true;
  setup.params.fusion.calibrationRaw = {};
  setup.params.fusion.calibrationProbability = {};
  ici::TileFinisher finisher(setup);
  const auto out = run(finisher, static_cast<int>(setup.info.lights.size()), [](int j, int c, int lights) {
    if (c < kMeasuredCols) return Input{0.1f, 0.8f, {}, {}};
    Input in{NAN, 0.0f, std::vector<float>(static_cast<size_t>(lights), NAN),
             std::vector<float>(static_cast<size_t>(lights), 0.0f)};
    const int s = (j + 3 * c) % lights; // the one light that matched here, if any
    if (scatter(j, c, 7) > -0.4f) {     // 70 % of the cells
      const bool strong = scatter(j, c, 8) > 0.96f;
      in.height = in.lightHeight[static_cast<size_t>(s)] = 0.1f + scatter(j, c, s);
      in.conf = in.lightConf[static_cast<size_t>(s)] = strong ? 0.3f : 0.005f;
    }
    return in;
  });
  double sum2 = 0.0;
  int n = 0;
  for (int j = 20; j < kRows - 20; ++j)
    for (int c = kMeasuredCols + 1; c < kMeasuredCols + 40; ++c) {
      const Cell &k = out[static_cast<size_t>(j)][static_cast<size_t>(c)];
      ASSERT_TRUE(std::isfinite(k.height)) << "cell (" << j << ", " << c << ")";
      sum2 += (k.height - 0.1) * (k.height - 0.1);
      ++n;
    }
  const double rmsUm = 1e3 * std::sqrt(sum2 / n);
  // 41 um; without the start's certainty 126 um, without the fill's anchored sides 316, without both 230.
  EXPECT_LT(rmsUm, 60.0) << "the plate's 40 columns beside the patch, rms from flat (the lone matches: ~580 um)";
}

// A pit whose floor only weak matches reach, in hypercentric optics off the axis: beside the wall its rays
// lean toward, a strip of the floor is hidden from every view (no datum at all). The strip takes the
// floor's height instead of TGV's bowl up to the rim.
TEST(TileFinisherHiddenStrip, APitFloorThatOnlyWeakMatchesReachFillsTheStripItsWallHides) {
  constexpr int kFloor0 = 60, kFloor1 = 100, kVisible1 = 76; // floor [60, 100); seen up to 76
  constexpr float kRimMm = 0.1f, kFloorMm = -0.5f;
  ici::FinisherSetup setup = smallSetup();
  setup.info.optics.projectionCenterMm = -3.0; // hypercentric; the right wall at X = 2 mm hides
  // |X·(hf − hu)/(Zc − hf)| = 2 × 0.6 / 2.5 = 0.48 mm = 24 cells of floor, [76, 100)
  setup.params.fusion.calibrationRaw = {};
  setup.params.fusion.calibrationProbability = {};
  ici::TileFinisher finisher(setup);
  const auto out = run(finisher, static_cast<int>(setup.info.lights.size()), [&](int j, int c, int) {
    if (c < kFloor0 || c >= kFloor1) return Input{kRimMm, 0.8f, {}, {}};
    if (c >= kVisible1) return Input{};
    return Input{kFloorMm + 0.004f * scatter(j, c, 0), 0.005f, {}, {}};
  });
  double worst = 0.0;
  for (int j = 20; j < kRows - 20; ++j)
    for (int c = kVisible1; c < kFloor1 - 2; ++c) {
      const Cell &k = out[static_cast<size_t>(j)][static_cast<size_t>(c)];
      ASSERT_TRUE(std::isfinite(k.height)) << "cell (" << j << ", " << c << ")";
      worst = std::max(worst, std::abs(static_cast<double>(k.height) - kFloorMm));
    }
  // Without the strip's fill TGV bridges it from the rim: up to 0.6 mm off.
  EXPECT_LT(worst, 0.05) << "mm, the hidden strip's largest distance from the floor";
}

// The patch of TileFinisherStart (columns [0, 40), every light at 0.1 mm), and beyond it a plate without
// texture that nothing measured, but for one light's strong wrong match, 4 mm too low, on a few rows of
// column 43. A run of unmeasured cells between it and the patch looks like a hole beside a step: were the
// lone match a side of the occlusion fill, the run would start TGV 4 mm down, as a pit's floor, and the
// iterations would leave a pit there (photo-relief at two refinement iterations: a blob of −4 mm at
// confidence 0.82). A height that no second light measured is no side; the plate follows the patch.
TEST(TileFinisherOcclusionFill, OneLightsLoneMatchIsNoSide) {
  constexpr int kLoneC = kMeasuredCols + 3, kLoneJ0 = 70, kLoneJ1 = 76;
  constexpr float kPlateMm = 0.1f, kLoneMm = -4.0f;
  ici::FinisherSetup setup = smallSetup();
  setup.params.photometric.enabled = true;
  setup.params.fusion.calibrationRaw = {};
  setup.params.fusion.calibrationProbability = {};
  ici::TileFinisher finisher(setup);
  const auto out = run(finisher, static_cast<int>(setup.info.lights.size()), [&](int j, int c, int lights) {
    if (c < kMeasuredCols) return Input{kPlateMm, 0.8f, {}, {}};
    Input in{NAN, 0.0f, std::vector<float>(static_cast<size_t>(lights), NAN),
             std::vector<float>(static_cast<size_t>(lights), 0.0f)};
    if (c == kLoneC && j >= kLoneJ0 && j < kLoneJ1) {
      in.height = in.lightHeight[0] = kLoneMm;
      in.conf = in.lightConf[0] = 0.3f;
    }
    return in;
  });
  double worst = 0.0;
  for (int j = kLoneJ0 - 4; j < kLoneJ1 + 4; ++j)
    for (int c = kMeasuredCols; c < kLoneC; ++c) {
      const Cell &k = out[static_cast<size_t>(j)][static_cast<size_t>(c)];
      ASSERT_TRUE(std::isfinite(k.height)) << "cell (" << j << ", " << c << ")";
      worst = std::max(worst, std::abs(static_cast<double>(k.height) - kPlateMm));
    }
  EXPECT_LT(worst, 0.1) << "mm, the cells between the patch and the lone match: their largest distance from "
                           "the plate";
}
