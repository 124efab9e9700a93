// LightStack with and without a ForkJoin helper (the daemon lends an idle matcher to a scan with fewer
// lights than matchers): the same estimates bit for bit, and ForkJoin's own contract.

#include <gtest/gtest.h>

#include <algorithm>
#include <atomic>
#include <cmath>
#include <cstring>
#include <functional>
#include <map>
#include <stdexcept>
#include <thread>
#include <vector>

#include "core/fork_join.h"
#include "core/reconstructor.h"
#include "sim/renderer.h"
#include "sim/schedule.h"
#include "sim/sim_spec.h"

namespace {

struct Kept {
  int64_t index = 0;
  cv::Mat height, confidence, weight;
};

bool sameBits(const cv::Mat &a, const cv::Mat &b) {
  if (a.size() != b.size() || a.type() != b.type()) return false;
  for (int r = 0; r < a.rows; ++r) {
    if (std::memcmp(a.ptr(r), b.ptr(r), a.cols * a.elemSize()) != 0) return false;
  }
  return true;
}

// A helper thread polling a ForkJoin, as a lent matcher does between its own (empty) rings.
class Helper {
public:
  explicit Helper(ici::ForkJoin &fork)
      : thread_([this, &fork] {
          while (!stop_.load()) {
            if (!fork.serve()) std::this_thread::yield();
          }
        }) {}
  ~Helper() {
    stop_.store(true);
    thread_.join();
  }

private:
  std::atomic<bool> stop_{false};
  std::thread thread_;
};

} // namespace

class LightStackHelper : public ::testing::TestWithParam<bool> {};

// match.match_both_directions false (the default): the helper matches every second pair of a frame;
// true: the reverse direction of each pair.
TEST_P(LightStackHelper, AHelperThreadGivesTheSameBits) {
  // One light (the case the daemon lends a matcher to), jitter so that pair shifts vary.
  const ici::sim::SimSpec spec = ici::sim::buildSpec(
      "ei-pyramid", {}, {"sensor.width=160", "sensor.height=120", "transport.frames=40", "lights.count=1",
                         "transport.jitter=0.2"});
  const ici::sim::Schedule schedule = ici::sim::makeSchedule(spec);
  const ici::sim::Renderer renderer(spec, schedule.transportMinMm, schedule.transportMaxMm);
  const ici::ScanInfo info = spec.scanInfo();
  ici::ReconParams params;
  params.match.matchBothDirections = GetParam();
  // Whole frames: a pair matched once maps them onto each other, and a band of this small frame is matched
  // too fast for the helper to claim a job (MatchingBand covers the band).
  params.match.oversampling = 0;
  const ici::ReconSetup setup = ici::makeReconSetup(info, ici::planFromFrames(info, schedule.frames), params);
  ASSERT_GE(setup.geometry.baselines.size(), 2u) << "the cascade (predicted pairs) must be exercised";

  auto run = [&](ici::ForkJoin *fork, uint64_t &pairs) {
    ici::LightStack stack(setup.geometry, setup.params);
    stack.setForkJoin(fork);
    std::vector<Kept> kept;
    auto sink = [&](ici::FrameEstimate &e) {
      Kept k;
      k.index = e.record.index;
      e.height.copyTo(k.height);
      e.confidence.copyTo(k.confidence);
      e.weight.copyTo(k.weight);
      kept.push_back(std::move(k));
    };
    for (const auto &rec : schedule.frames) {
      const cv::Mat raw = renderer.renderFrame(rec.transportMm, rec.light, rec.index);
      stack.push(setup.plan.sequence.ordinalOf(rec.index), rec, raw, sink);
    }
    stack.flush(sink);
    pairs = stack.pairsMatched();
    return kept;
  };

  uint64_t plainPairs = 0, forkedPairs = 0;
  const std::vector<Kept> plain = run(nullptr, plainPairs);
  ici::ForkJoin fork;
  std::vector<Kept> forked;
  {
    Helper helper(fork);
    forked = run(&fork, forkedPairs);
  }
  EXPECT_GT(fork.served(), 0u) << "the helper never ran a job: the test did not exercise two threads";
  EXPECT_EQ(plainPairs, forkedPairs);
  ASSERT_EQ(plain.size(), schedule.frames.size());
  ASSERT_EQ(forked.size(), plain.size());
  int finite = 0;
  for (size_t i = 0; i < plain.size(); ++i) {
    EXPECT_EQ(plain[i].index, forked[i].index);
    EXPECT_TRUE(sameBits(plain[i].height, forked[i].height)) << "frame " << plain[i].index << ": height";
    EXPECT_TRUE(sameBits(plain[i].confidence, forked[i].confidence)) << "frame " << plain[i].index;
    EXPECT_TRUE(sameBits(plain[i].weight, forked[i].weight)) << "frame " << plain[i].index;
    finite += cv::countNonZero(plain[i].confidence > 0);
  }
  EXPECT_GT(finite, 0) << "no estimates at all: the comparison would be empty";
}

INSTANTIATE_TEST_SUITE_P(Directions, LightStackHelper, ::testing::Values(false, true),
                         [](const ::testing::TestParamInfo<bool> &p) {
                           return p.param ? "MatchedBothWays" : "MatchedOnce";
                         });

// The matching band (issue 8): every object row is the reference of `oversampling` frames of its light,
// whatever the transport does: speed jitter, dropped frames.
class MatchingBand : public ::testing::TestWithParam<int> {};

TEST_P(MatchingBand, EveryObjectRowIsInTheBandsOfOversamplingFrames) {
  const int o = GetParam();
  const ici::sim::SimSpec spec = ici::sim::buildSpec(
      "ei-pyramid", {}, {"sensor.width=96", "sensor.height=120", "transport.frames=90", "lights.count=1",
                         "transport.jitter=0.3", "transport.drop_list=[30, 31, 52]"});
  const ici::sim::Schedule schedule = ici::sim::makeSchedule(spec);
  const ici::sim::Renderer renderer(spec, schedule.transportMinMm, schedule.transportMaxMm);
  const ici::ScanInfo info = spec.scanInfo();
  ici::ReconParams params;
  params.match.oversampling = o;
  const ici::ReconSetup setup = ici::makeReconSetup(info, ici::planFromFrames(info, schedule.frames), params);
  const ici::StackGeometry &g = setup.geometry;
  ASSERT_GT(g.overlapRows, 0);
  ici::LightStack stack(g, setup.params);
  struct Band {
    int64_t index;
    double transportMm;
    int lo, hi;
  };
  std::vector<Band> bands;
  auto sink = [&](ici::FrameEstimate &e) {
    ASSERT_EQ(e.height.rows, e.image.rows);
    ASSERT_EQ(e.height.rows, e.confidence.rows);
    bands.push_back({e.record.index, e.record.transportMm, e.firstRow, e.firstRow + e.height.rows});
  };
  for (const auto &rec : schedule.frames)
    stack.push(setup.plan.sequence.ordinalOf(rec.index), rec, renderer.renderFrame(rec.transportMm, rec.light, rec.index),
               sink);
  stack.flush(sink);
  ASSERT_EQ(bands.size(), schedule.frames.size());
  EXPECT_EQ(stack.emptyBands(), 0u);
  // Each band, without its overlap, in object rows at height 0 (Y = (v − v0)·p − T, in px): count how many
  // bands hold each object position, away from the scan's first and last frames.
  const double p = info.optics.pixelPitchMm;
  const double yFirst = (bands[o + 2].lo - info.optics.v0) - bands[o + 2].transportMm / p;
  const double yLast = (bands[bands.size() - 3].hi - info.optics.v0) - bands[bands.size() - 3].transportMm / p;
  int minCount = 1 << 20, maxCount = 0, positions = 0;
  for (double y = std::min(yFirst, yLast) + 1; y < std::max(yFirst, yLast) - 1; y += 0.1) {
    int count = 0;
    for (const Band &b : bands) {
      const double lo = b.lo + g.overlapRows - info.optics.v0 - b.transportMm / p;
      const double hi = b.hi - g.overlapRows - info.optics.v0 - b.transportMm / p;
      count += y >= lo - 1.0 && y < hi + 1.0; // a row's floor and ceil
    }
    minCount = std::min(minCount, count);
    maxCount = std::max(maxCount, count);
    ++positions;
  }
  ASSERT_GT(positions, 200);
  EXPECT_GE(minCount, o) << "an object row went unmatched (or matched by fewer frames)";
  EXPECT_LE(maxCount, o + 2) << "bands overlap by more than their edge rows";
  // The frame after a gap takes the rows of the missing frames: its band is wider than the median.
  std::vector<int> heights;
  for (const Band &b : bands) heights.push_back(b.hi - b.lo);
  std::vector<int> sorted = heights;
  std::nth_element(sorted.begin(), sorted.begin() + sorted.size() / 2, sorted.end());
  const auto after = std::find_if(bands.begin(), bands.end(), [](const Band &b) { return b.index == 32; });
  ASSERT_NE(after, bands.end());
  EXPECT_GT(after->hi - after->lo, sorted[sorted.size() / 2]) << "the band after two dropped frames is not wider";
  // Only band rows were matched: far fewer reference rows than whole frames.
  EXPECT_LT(stack.rowsMatched(), stack.pairsMatched() * static_cast<uint64_t>(info.sensor.height) / 2);
}

INSTANTIATE_TEST_SUITE_P(Oversampling, MatchingBand, ::testing::Values(1, 3));

// match.match_both_directions false with the band: each frame's band against the older frames only. Half
// the pair matches of both directions, the same band rows, nearly as many of them measured, and heights that
// agree with both directions' to within the scene's noise.
TEST(MatchingBand, EachPairMatchedOnceHalvesTheMatchingAndAgrees) {
  const ici::sim::SimSpec spec = ici::sim::buildSpec(
      "ei-pyramid", {}, {"sensor.width=96", "sensor.height=120", "transport.frames=60", "lights.count=1"});
  const ici::sim::Schedule schedule = ici::sim::makeSchedule(spec);
  const ici::sim::Renderer renderer(spec, schedule.transportMinMm, schedule.transportMaxMm);
  const ici::ScanInfo info = spec.scanInfo();
  struct Est {
    int firstRow;
    cv::Mat height;
  };
  auto run = [&](bool both, uint64_t &pairs) {
    ici::ReconParams params;
    params.match.oversampling = 2;
    params.match.matchBothDirections = both;
    const ici::ReconSetup setup = ici::makeReconSetup(info, ici::planFromFrames(info, schedule.frames), params);
    ici::LightStack stack(setup.geometry, setup.params);
    std::map<int64_t, Est> out;
    auto sink = [&](ici::FrameEstimate &e) { out[e.record.index] = {e.firstRow, e.height.clone()}; };
    for (const auto &rec : schedule.frames)
      stack.push(setup.plan.sequence.ordinalOf(rec.index), rec,
                 renderer.renderFrame(rec.transportMm, rec.light, rec.index), sink);
    stack.flush(sink);
    pairs = stack.pairsMatched();
    return out;
  };
  uint64_t bothPairs = 0, oncePairs = 0;
  const auto both = run(true, bothPairs);
  const auto once = run(false, oncePairs);
  ASSERT_GT(oncePairs, 0u);
  EXPECT_EQ(2 * oncePairs, bothPairs);
  ASSERT_EQ(once.size(), both.size());
  int finiteBoth = 0, finiteOnce = 0;
  std::vector<float> diffs;
  for (const auto &[index, b] : both) {
    const Est &o = once.at(index);
    ASSERT_EQ(o.firstRow, b.firstRow) << "frame " << index;
    ASSERT_EQ(o.height.size(), b.height.size()) << "frame " << index;
    for (int r = 0; r < b.height.rows; ++r) {
      for (int c = 0; c < b.height.cols; ++c) {
        const float hb = b.height.at<float>(r, c), ho = o.height.at<float>(r, c);
        finiteBoth += std::isfinite(hb);
        finiteOnce += std::isfinite(ho);
        if (std::isfinite(hb) && std::isfinite(ho)) diffs.push_back(std::abs(hb - ho));
      }
    }
  }
  ASSERT_GT(finiteBoth, 1000);
  float lo = INFINITY, hi = -INFINITY;
  for (const auto &[index, b] : both) {
    double mn = 0, mx = 0;
    cv::minMaxIdx(b.height, &mn, &mx, nullptr, nullptr, b.height == b.height);
    lo = std::min(lo, static_cast<float>(mn));
    hi = std::max(hi, static_cast<float>(mx));
  }
  ASSERT_GT(hi - lo, 0.1f) << "the scene's relief (mm) must be visible in the bands";
  EXPECT_GT(finiteOnce, finiteBoth * 8 / 10) << "matching once left most band rows unmeasured";
  ASSERT_FALSE(diffs.empty());
  std::nth_element(diffs.begin(), diffs.begin() + diffs.size() / 2, diffs.end());
  EXPECT_LT(diffs[diffs.size() / 2], 0.05f * (hi - lo))
      << "median height difference (mm) to both directions, relief " << hi - lo << " mm";
}

TEST(MatchingBandPlan, RefusesAnOversamplingTheFieldOfViewCannotHold) {
  const ici::sim::SimSpec spec = ici::sim::buildSpec("ei-pyramid", {}, {"transport.frames=40"});
  const ici::sim::Schedule schedule = ici::sim::makeSchedule(spec);
  const ici::ScanInfo info = spec.scanInfo();
  ici::ReconParams params;
  params.match.oversampling = 64;
  try {
    (void)ici::makeReconSetup(info, ici::planFromFrames(info, schedule.frames), params);
    FAIL() << "an oversampling of 64 same-light steps on a 240-row sensor was accepted";
  } catch (const ici::ReconError &e) {
    const std::string what = e.what();
    EXPECT_NE(what.find("match.oversampling 64"), std::string::npos) << what;
    EXPECT_NE(what.find("240 rows"), std::string::npos) << what;
  }
}

TEST(MatchingBandPlan, RowsNoBandOrPartnerReadsAreLeftOut) {
  const ici::sim::SimSpec spec = ici::sim::buildSpec("ei-pyramid", {}, {"transport.frames=40"});
  const ici::sim::Schedule schedule = ici::sim::makeSchedule(spec);
  const ici::ScanInfo info = spec.scanInfo();
  ici::ReconParams params;
  params.match.oversampling = 1;
  params.match.baselinesFov = {0.04, 0.08};
  const ici::ReconSetup band = ici::makeReconSetup(info, ici::planFromFrames(info, schedule.frames), params);
  EXPECT_GT(band.geometry.readLo, 0);
  EXPECT_LT(band.geometry.readHi, info.sensor.height);
  EXPECT_LE(band.geometry.readLo, band.geometry.sampleLo);
  EXPECT_GE(band.geometry.readHi, band.geometry.sampleHi);
  params.match.oversampling = 0;
  const ici::ReconSetup full = ici::makeReconSetup(info, ici::planFromFrames(info, schedule.frames), params);
  EXPECT_EQ(full.geometry.sampleLo, 0);
  EXPECT_EQ(full.geometry.sampleHi, info.sensor.height - 1);
}

TEST(ForkJoin, RunsBothJobsWithoutAHelper) {
  ici::ForkJoin fork;
  int here = 0, there = 0;
  fork.run([&] { ++here; }, [&] { ++there; });
  EXPECT_EQ(here, 1);
  EXPECT_EQ(there, 1);
  EXPECT_EQ(fork.served(), 0u);
  EXPECT_FALSE(fork.serve()) << "nothing is posted between runs";
}

TEST(ForkJoin, RethrowsEitherJobsException) {
  ici::ForkJoin fork;
  EXPECT_THROW(fork.run([] {}, [] { throw std::runtime_error("there"); }), std::runtime_error);
  EXPECT_THROW(fork.run([] { throw std::logic_error("here"); }, [] {}), std::logic_error);
  {
    Helper helper(fork);
    for (int i = 0; i < 200; ++i) {
      int there = 0;
      EXPECT_THROW(fork.run(
                       [] {
                         std::this_thread::sleep_for(std::chrono::microseconds(50));
                         throw std::logic_error("here");
                       },
                       [&] { ++there; }),
                   std::logic_error);
      EXPECT_EQ(there, 1) << "the other job still ran to its end";
    }
    EXPECT_GT(fork.served(), 0u);
  }
  // Usable again after exceptions.
  int n = 0;
  fork.run([&] { ++n; }, [&] { ++n; });
  EXPECT_EQ(n, 2);
}

namespace {

// A forward estimate from a disparity field f(v, u), with the given confidence and σ everywhere.
ici::PairEstimate fieldEstimate(int rows, int cols, const std::function<float(int, int)> &f) {
  ici::PairEstimate e;
  e.disparity.create(rows, cols, CV_32F);
  e.confidence = cv::Mat(rows, cols, CV_32F, cv::Scalar(0.8));
  e.sigmaPx = cv::Mat(rows, cols, CV_32F, cv::Scalar(0.05));
  for (int v = 0; v < rows; ++v)
    for (int u = 0; u < cols; ++u) e.disparity.at<float>(v, u) = f(v, u);
  return e;
}

} // namespace

// The reverse direction of a pair matched once: target row w gets −f(v*) where v* + s + f(v*) = w.
TEST(MirrorEstimate, MapsAPlaneOntoTheTargetsRows) {
  const int rows = 80, cols = 12;
  const double s = 7.3;
  auto f = [](double v, int u) { return 0.4 + 0.01 * v + 0.002 * u; };
  const ici::PairEstimate fwd = fieldEstimate(rows, cols, [&](int v, int u) { return static_cast<float>(f(v, u)); });
  ici::PairEstimate rev;
  ici::mirrorEstimate(fwd, s, 100.0, rev);
  int checked = 0;
  for (int u = 0; u < cols; ++u) {
    for (int w = 0; w < rows; ++w) {
      const double vStar = (w - s - 0.4 - 0.002 * u) / 1.01;
      const float d = rev.disparity.at<float>(w, u);
      if (vStar < 0.0 || vStar > rows - 1) { // no reference pixel sees this row
        EXPECT_TRUE(std::isnan(d)) << "row " << w << " col " << u;
        EXPECT_EQ(rev.confidence.at<float>(w, u), 0.0f);
        continue;
      }
      ASSERT_FALSE(std::isnan(d)) << "row " << w << " col " << u;
      EXPECT_NEAR(d, -f(vStar, u), 1e-5) << "row " << w << " col " << u;
      EXPECT_NEAR(rev.confidence.at<float>(w, u), 0.8f, 1e-6);
      EXPECT_NEAR(rev.sigmaPx.at<float>(w, u), 0.05f, 1e-6);
      ++checked;
    }
  }
  EXPECT_GT(checked, cols * (rows - 12));
}

// Where a step down in f folds the reference's image back (an occlusion), the target sees the nearer
// surface: the larger height, which is the larger d when s·Zc > 0 and the smaller one otherwise. A
// step up opens a gap (rows the reference does not see): no estimate there.
TEST(MirrorEstimate, KeepsTheNearerSurfaceAndLeavesGapsOpen) {
  const int rows = 100, cols = 3;
  const double s = 5.0;
  const ici::PairEstimate down = fieldEstimate(rows, cols, [](int v, int) { return v < 50 ? 3.0f : 0.0f; });
  // Rows 47..49 map to 55..57 (d = 3), rows 50..52 to 55..57 too (d = 0).
  for (const double zc : {100.0, -100.0}) {
    ici::PairEstimate rev;
    ici::mirrorEstimate(down, s, zc, rev);
    const float nearer = zc > 0 ? -3.0f : 0.0f;
    for (int w = 55; w <= 57; ++w) EXPECT_EQ(rev.disparity.at<float>(w, 1), nearer) << "Zc " << zc << " row " << w;
    EXPECT_EQ(rev.disparity.at<float>(54, 1), -3.0f);
    EXPECT_EQ(rev.disparity.at<float>(58, 1), 0.0f);
  }
  const ici::PairEstimate up = fieldEstimate(rows, cols, [](int v, int) { return v < 50 ? 0.0f : 3.0f; });
  ici::PairEstimate rev;
  ici::mirrorEstimate(up, s, 100.0, rev); // row 49 maps to 54, row 50 to 58
  EXPECT_EQ(rev.disparity.at<float>(54, 1), 0.0f);
  for (int w = 55; w <= 57; ++w) {
    EXPECT_TRUE(std::isnan(rev.disparity.at<float>(w, 1))) << "row " << w;
    EXPECT_EQ(rev.confidence.at<float>(w, 1), 0.0f);
  }
  EXPECT_EQ(rev.disparity.at<float>(58, 1), -3.0f);
}
