#pragma once
// Parameters of the reconstruction (DESIGN §4). Every default is chosen so that it works for both papers'
// set-ups without tuning: lengths are expressed relative to the field of view or to the height unit that
// the optics imply (see heightUnitMm), never as absolute millimetres. config/recon_config.cpp loads them.

#include <optional>
#include <string>
#include <utility>
#include <vector>

#include "core/tgv.h"

namespace ici {

struct MatchParams {
  // Baselines as fractions of the field of view along v; converted to same-light frame counts at scan
  // start from the nominal transport step. Ascending: the first searches the full range (cascade root).
  std::vector<double> baselinesFov{0.04, 0.08, 0.16, 0.32};
  std::vector<int> windows{3, 5, 9}; // square window sides, one feature channel each (odd)
  // How many frames of each light are the reference for each object point (Sensors 2022's
  // oversampling): each frame is matched only over a band of rows that carries its share. 0 = full: every
  // frame over all its rows (each point then the reference of every frame of its light that sees it).
  int oversampling = 4;
  double searchPx = 3.0; // half disparity range at the smallest baseline when heightRangeMm unset
  std::optional<std::pair<double, double>> heightRangeMm; // [min, max] mm; overrides searchPx and depthZc
  // Without heightRangeMm the root searches ±searchPx at the smallest baseline and, besides, every height
  // within ±depthZc · |Zc| of the focal plane (coarse to fine where that is wider; docs/reconstruction.md,
  // "The search range"). 0: ±searchPx alone.
  double depthZc = 0.35;
  bool shiftableWindows = true; // integer search takes the best window containing each pixel
  int cascadeRadiusPx = 2;      // search radius around the cascade prediction for larger baselines
  // The transport check (core/motion_check.h): "fail" refuses a scan whose transport disagrees with
  // its images, "warn" logs the disagreement and goes on, "off" does not measure.
  std::string transportCheck = "fail";
  // Lucas–Kanade sub-pixel iterations per channel. 2: a third iteration cost a third more refinement and
  // measured no better on the photographic presets (docs/reconstruction.md, "Matching one pair").
  int refineIterations = 2;
  // Match the newer frame of each pair against the older one as well (twice the matching). false: each
  // pair is matched once, older against newer, and the result mapped onto the newer frame's pixels
  // (DESIGN §4.2: (k, k+b) and (k+b, k) are one pair): half the matching, RMSE up to 2 % higher at depth
  // edges (docs/reconstruction.md), so not the default.
  bool matchBothDirections = true;
  double agreePx = 0.15;              // channels disagreeing by this (px) lose ~40% of their confidence
  double minDistinctiveness = 0.02;   // (c2 − c1)/c2 below this → confidence 0
  double distinctivenessRange = 0.08; // ... and full confidence this far above it
};

struct FusionParams {
  double minConfidence = 0.02; // per-pixel estimates below this are not integrated
  double sigmaUnits = 0.12;    // σ_ref = sigmaUnits · heightUnit: the spread that halves confidence-ish
  // Usable evidence per view of a cell (its samples' mean confidence, lowered where a view covers only part
  // of it) at which the coverage factor of its confidence reaches 1 − 1/e.
  double weightSaturation = 0.1;
  // The output confidence is calibrated: the raw confidence c (the model above, lowered where TGV moved
  // the height) becomes the probability that the height is within ici-eval's tolerance, by linear
  // interpolation through the knots (calibrationRaw ascending, calibrationProbability non-decreasing,
  // (0, 0) implied; above the last knot its probability). c = 0 (nothing measured) stays 0. Fitted by
  // scripts/fit-confidence.py on the tuning presets (docs/reconstruction.md, "The calibrated confidence").
  // Both empty: the raw confidence.
  std::vector<double> calibrationRaw{1e-12,     8.048e-08, 8.07e-08,  9.678e-08, 9.682e-08, 6.715e-07, 6.753e-07,
                                     1.548e-05, 1.551e-05, 7.766e-05, 7.819e-05, 0.0001025, 0.002603,  0.009453,
                                     0.009466,  0.02073,   0.02078,   0.02995,   0.05722,   0.08272,   0.1043,
                                     0.1091,    0.1375,    0.1508,    0.1732,    0.2181,    0.2747,    0.2877,
                                     0.5489,    0.6019,    0.8707,    0.9118,    0.985};
  std::vector<double> calibrationProbability{0.309, 0.309, 0.437, 0.437, 0.818, 0.818, 0.822, 0.822, 0.823,
                                             0.823, 0.825, 0.825, 0.846, 0.846, 0.847, 0.847, 0.847, 0.847,
                                             0.881, 0.881, 0.898, 0.898, 0.936, 0.936, 0.957, 0.957, 0.974,
                                             0.974, 0.992, 0.992, 0.999, 0.999, 0.999};
};

struct GridParams {
  std::optional<double> pitchMm; // object grid pitch q; default = the optics' pixel pitch p
};

struct PhotometricParams {
  bool enabled = true;
  double shadowFraction = 0.15; // a light is used at a cell when its texture ≥ this fraction of the brightest
};

struct ReconParams {
  MatchParams match;
  FusionParams fusion;
  GridParams grid;
  bool tgvEnabled = true;
  TgvParams tgv{.alpha0 = 2.0f,
                .alpha1 = 1.0f,
                .lambda = 40.0f,
                .iterations = 300,
                .tileSize = 256,
                .halo = 32,
                .tolerance = 0.0f,
                .normalWeight = 100.0f};
  // Grid cells: a cell farther than this from every measured cell (finite fused height) stays unknown
  // (NaN, confidence 0) instead of taking TGV's inpainted height; 0 = TGV fills every cell.
  int fillLimitPx = 16;
  // Grid cells: a cell farther than this from every anchored cell stays unknown (NaN, confidence 0),
  // with or without TGV. Anchored: two lights (one in a one-light scan) measured the cell with raw
  // confidence >= 0.1 each and agree on its height within one height unit, and so do 4 of its 8
  // neighbours (core/tile_finisher.cpp). Matches on the sensor's noise alone (a part without texture)
  // never make such a patch, so a part nothing anchors comes out unknown instead of as confident noise.
  // 0 = no limit.
  int anchorLimitPx = 64;
  // Grid cells on each side that the normals' outlier test (core/normal_guide.h) searches for the
  // neighbours a weak match or an occlusion fill must agree with; 0 = no test. Only with the normal term.
  int normalOutlierRadiusPx = 16;
  // Raw confidence (before fusion.calibration_*) of a cell whose height the normal term shaped where
  // stereo measured (next to) nothing, times the guide's weight there (the normals' reliability × 1 −
  // the stereo confidence). Far below the stereo confidences, so a refitted calibration ranks it apart.
  double normalsOnlyConfidence = 1e-7;
  PhotometricParams photometric;
};

} // namespace ici
