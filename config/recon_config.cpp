#include "config/recon_config.h"

#include <algorithm>

namespace ici::config {

void declareRecon(Schema &s, ReconParams *p, const std::string &prefix) {
  const std::string k = prefix.empty() ? "" : prefix + ".";
  s.numbers(k + "match.baselines_fov", &p->match.baselinesFov, 0.005, 0.8, 1, 8,
            "baselines as fractions of the field of view along v, ascending; each becomes a distinct whole number "
            "of same-light frames at scan start (the nearest, or one more than the previous). The first is the "
            "cascade root and searches the full height range");
  s.integers(k + "match.windows", &p->match.windows, 3, 41, 1, 5,
             "square window sides (odd), one feature channel each");
  s.integerOr(k + "match.oversampling", &p->match.oversampling, 1, 64, "full", 0,
              "frames of each light whose band holds each object point as the reference: each frame is matched "
              "only over the band of rows that carries its share; full matches every row of every frame "
              "(docs/reconstruction.md, \"The matching band\")");
  s.text(k + "match.transport_check", &p->match.transportCheck, {"fail", "warn", "off"},
         "early in a scan, compare each light's image motion with the transport's: fail refuses a scan whose "
         "transport disagrees (wrong counts_per_mm, reversed axis, a camera not on the stage), warn only logs "
         "it, off does not measure (docs/reconstruction.md, \"The transport check\")");
  s.number(k + "match.search_px", &p->match.searchPx, 0.5, 32,
           "half disparity range searched at the smallest baseline when height_range_mm is null");
  s.optionalRange(k + "match.height_range_mm", &p->match.heightRangeMm,
                  "heights searched [min, max] in mm (+ toward the camera); null derives it from search_px and "
                  "depth_zc");
  s.number(k + "match.depth_zc", &p->match.depthZc, 0, 0.9,
           "when height_range_mm is null, heights within +-depth_zc * abs(Zc) of the focal plane are searched too "
           "(coarse to fine where that is wider than +-search_px; docs/reconstruction.md, \"The search range\"); "
           "0 = search_px alone");
  s.boolean(k + "match.shiftable_windows", &p->match.shiftableWindows,
            "integer search takes, per pixel, the best window that contains it (less fattening at edges)");
  s.integer(k + "match.cascade_radius_px", &p->match.cascadeRadiusPx, 1, 16,
            "search radius around the disparity that smaller baselines predict");
  s.integer(k + "match.refine_iterations", &p->match.refineIterations, 0, 10,
            "Lucas-Kanade sub-pixel refinement iterations per channel");
  s.boolean(k + "match.match_both_directions", &p->match.matchBothDirections,
            "match each pair twice, older against newer and newer against older; false matches it once: with "
            "the band, the newer frame's band against the older frames; with oversampling full, older against "
            "newer, mapped onto the newer frame. Half the matching, less accurate (docs/reconstruction.md)");
  s.number(k + "match.min_distinctiveness", &p->match.minDistinctiveness, 0, 1,
           "cost-curve distinctiveness (c2 - c1) / c2 below which a match gets no confidence");
  s.number(k + "match.agree_px", &p->match.agreePx, 0.01, 10,
           "disagreement between channels (px) at which their fused confidence drops by 1/sqrt(e): windows "
           "of different size disagree where the surface changes within the larger one");
  s.number(k + "match.distinctiveness_range", &p->match.distinctivenessRange, 1e-3, 1,
           "distinctiveness above min_distinctiveness at which a match gets full confidence");
  s.number(k + "fusion.min_confidence", &p->fusion.minConfidence, 0, 1,
           "per-frame estimates below this confidence are not integrated");
  s.number(k + "fusion.sigma_units", &p->fusion.sigmaUnits, 0.001, 10,
           "height scale of the confidence model, in height units (1 px disparity at a baseline of 1/3 of the "
           "field of view)");
  s.number(k + "fusion.weight_saturation", &p->fusion.weightSaturation, 0.01, 1000,
           "usable evidence per view of a grid cell (its samples' mean confidence, lower where a view covers "
           "only part of it) at which the cell's coverage factor reaches 1 - 1/e; it does not count views");
  s.numbers(k + "fusion.calibration_raw", &p->fusion.calibrationRaw, 0, 1, 0, 64,
            "knots of the confidence calibration: raw confidences, ascending (docs/reconstruction.md, \"The "
            "calibrated confidence\"); [] with calibration_probability [] = the raw confidence");
  s.numbers(k + "fusion.calibration_probability", &p->fusion.calibrationProbability, 0, 1, 0, 64,
            "the probability of a height within ici-eval's tolerance at each calibration_raw knot, non-decreasing");
  s.optionalNumber(k + "grid.pitch_mm", &p->grid.pitchMm, 1e-6, 10,
                   "object grid pitch in mm; null = the optics' pixel pitch");
  s.boolean(k + "tgv.enabled", &p->tgvEnabled, "regularise the fused height map with TGV2");
  s.number(k + "tgv.alpha0", &p->tgv.alpha0, 0, 1e6, "weight of the second-order term |E(w)|");
  s.number(k + "tgv.alpha1", &p->tgv.alpha1, 0, 1e6, "weight of the first-order term |grad u - w|");
  s.number(k + "tgv.lambda", &p->tgv.lambda, 0, 1e9,
           "data weight multiplying the per-cell confidence (heights in height units)");
  s.integer(k + "tgv.iterations", &p->tgv.iterations, 0, 100000,
            "primal-dual iterations per tile: the cap, or the count when gap_tolerance is 0");
  s.number(k + "tgv.gap_tolerance", &p->tgv.tolerance, 0, 1000,
           "end a tile's iterations once its relative primal-dual gap is at most this; 0 = always run iterations");
  s.integer(k + "tgv.tile_px", &p->tgv.tileSize, 16, 4096, "tile side in grid cells");
  s.integer(k + "tgv.halo_px", &p->tgv.halo, 0, 512, "overlap on each side of a tile");
  s.number(k + "tgv.normal_weight", &p->tgv.normalWeight, 0, 1e9,
           "weight of the photometric normals' term (ties TGV's gradient field to them where stereo is weak; 0 = off)");
  s.integer(k + "tgv.normal_outlier_radius_px", &p->normalOutlierRadiusPx, 0, 256,
            "cells on each side in which a weak match or an occlusion fill must agree with the neighbours and the "
            "normals' shape, or lose its data (with the normal term; 0 = no test)");
  s.number(k + "tgv.normals_only_confidence", &p->normalsOnlyConfidence, 0, 1,
           "raw confidence (before the calibration) of a cell that only the normal term shaped, times the normals' "
           "reliability there, halved every 4 cells from the nearest measured cell; 0 = such cells keep confidence 0");
  s.integerOr(k + "tgv.fill_limit_px", &p->fillLimitPx, 1, 512, "all", 0,
              "a cell farther than this many grid cells from every measured cell stays unknown (NaN, confidence "
              "0) instead of taking the regulariser's inpainted height; all = fill every cell");
  s.integerOr(k + "tgv.anchor_limit_px", &p->anchorLimitPx, 1, 4096, "off", 0,
              "a cell farther than this many grid cells from every anchored cell (two lights measured it alike, "
              "raw confidence >= 0.1 each, within one height unit, and so 4 of its 8 neighbours) stays unknown "
              "(NaN, confidence 0); off = no limit");
  s.boolean(k + "photometric.enabled", &p->photometric.enabled, "compute albedo and normals (needs >= 3 lights)");
  s.number(k + "photometric.shadow_fraction", &p->photometric.shadowFraction, 0, 1,
           "a light is used at a cell when its intensity is at least this fraction of the brightest light there");
}

ReconParams loadReconConfig(const std::optional<std::string> &path, const std::vector<std::string> &overrides) {
  ReconParams p;
  Schema s;
  declareRecon(s, &p);
  YAML::Node root = path ? loadYamlFile(*path) : YAML::Node(YAML::NodeType::Map);
  s.load(root, path.value_or("(defaults)"));
  if (!overrides.empty()) {
    YAML::Node o(YAML::NodeType::Map);
    applyOverrides(o, overrides);
    s.load(o, "--set");
  }
  validateRecon(p);
  return p;
}

void validateRecon(const ReconParams &p) {
  for (int w : p.match.windows) {
    if (w % 2 == 0) throw ConfigError("match.windows: window side " + std::to_string(w) + " must be odd");
  }
  const auto &raw = p.fusion.calibrationRaw, &prob = p.fusion.calibrationProbability;
  if (raw.size() != prob.size())
    throw ConfigError("fusion.calibration_raw and fusion.calibration_probability: " + std::to_string(raw.size()) +
                      " and " + std::to_string(prob.size()) + " knots; they must have as many");
  if (!raw.empty() && !(raw[0] > 0))
    throw ConfigError("fusion.calibration_raw: knots must be > 0 (a raw confidence of 0 always stays 0)");
  for (size_t i = 1; i < raw.size(); ++i) {
    if (!(raw[i] > raw[i - 1])) throw ConfigError("fusion.calibration_raw: must be strictly ascending");
    if (prob[i] < prob[i - 1]) throw ConfigError("fusion.calibration_probability: must not decrease");
  }
  if (!std::is_sorted(p.match.baselinesFov.begin(), p.match.baselinesFov.end()))
    throw ConfigError("match.baselines_fov: must be ascending (the first is the cascade root)");
}

} // namespace ici::config
