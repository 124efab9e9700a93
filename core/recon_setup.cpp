#include "core/recon_setup.h"

#include <algorithm>
#include <cmath>

#include <fmt/format.h>

#include "core/result.h"

namespace ici {

ScanPlan planFromFrames(const ScanInfo &info, const std::vector<FrameRecord> &frames) {
  if (frames.size() < 2) throw ReconError("scan has fewer than 2 frames: nothing to match");
  std::string why;
  auto seq = LightSequence::infer(frames, static_cast<int>(info.lights.size()), &why);
  if (!seq) throw ReconError(why);
  ScanPlan plan{*seq, 0.0, frames.front().transportMm};
  std::vector<double> steps;
  for (size_t i = 1; i < frames.size(); ++i) {
    const auto gap = static_cast<double>(frames[i].index - frames[i - 1].index);
    if (gap > 0) steps.push_back((frames[i].transportMm - frames[i - 1].transportMm) / gap);
  }
  if (steps.empty()) throw ReconError("frame indices never increase: no transport step");
  std::nth_element(steps.begin(), steps.begin() + static_cast<std::ptrdiff_t>(steps.size() / 2), steps.end());
  plan.frameStepMm = steps[steps.size() / 2];
  return plan;
}

double heightUnitMm(const ScanInfo &info) {
  const double third = info.sensor.height / 3.0;
  return std::abs(info.optics.heightFromDisparity(1.0, third));
}

std::pair<double, double> sampleHeights(const StackGeometry &g) {
  const double span = g.hMaxMm - g.hMinMm;
  return {std::min(0.0, g.hMinMm - 0.5 * span), std::max(0.0, g.hMaxMm + 0.5 * span)};
}

std::vector<int> baselineOrdinals(const std::vector<double> &fractions, double fovOrdinals) {
  // Each configured baseline is the nearest whole number of same-light frames, but at least one more than
  // the one before it (the list is ascending): fractions that round to one ordinal, as they do when many
  // lights space same-light frames widely, move up instead of merging, so a scan matches as many baselines
  // (and as many pairs per frame) as configured whatever the number of lights. A baseline must leave
  // overlap between the two frames (under 0.8 of the field of view); those that do not are dropped.
  std::vector<int> ords;
  for (double f : fractions) {
    int b = std::max(1, static_cast<int>(std::lround(f * fovOrdinals)));
    if (!ords.empty()) b = std::max(b, ords.back() + 1);
    if (b >= 0.8 * fovOrdinals) break;
    ords.push_back(b);
  }
  if (ords.empty()) ords.push_back(1);
  return ords;
}

namespace {

// The matching band (docs/reconstruction.md, "The matching band"): where it sits, how far beyond it the
// matching reads, and whether the field of view holds it. ordinalPx: the nominal same-light step.
void placeBands(ReconSetup &s, double ordinalPx) {
  StackGeometry &g = s.geometry;
  const MatchParams &m = s.params.match;
  const Optics &optics = s.info.optics;
  const int rows = s.info.sensor.height;
  g.oversampling = m.oversampling;
  const int dir = s.plan.frameStepMm > 0 ? 1 : -1;
  g.stepMm = dir * ordinalPx * optics.pixelPitchMm;
  g.sampleLo = 0;
  g.sampleHi = rows - 1;
  if (g.full()) return;
  const double bandPx = g.oversampling * ordinalPx; // nominal band height
  // Context: the rows beyond the band that its edge rows' windows read (the largest window's half side,
  // and one more for the gradient). Wider context (up to the shiftable windows' full reach) measured the
  // same accuracy (docs/reconstruction.md) at a quarter more rows per band.
  g.contextRows = *std::max_element(m.windows.begin(), m.windows.end()) / 2 + 1;
  // The band sits in the middle of the sensor, which leaves the partners of both directions the same room
  // on either side; its upstream edge is fixed, its other edge follows the transport.
  const double centre = rows / 2.0;
  g.bandEdgePx = centre - dir * bandPx / 2.0;
  // Overlap: a band's edges are where the object points at height 0 cross; a point at height h crosses
  // |v − v0|·|h|/|Zc − h| rows away, plus a row for the bilinear splat. The searched range can reach
  // heights no part has (a wide search at a short baseline), so heights count up to half the projection
  // centre's distance, and the overlap is at most 8 rows.
  const double zc = std::abs(optics.zc());
  const double hAbs = std::min({std::max(std::abs(g.hMinMm), std::abs(g.hMaxMm)), 0.5 * zc});
  const double farRows = std::abs(centre - optics.v0) + bandPx;
  g.overlapRows = 1 + static_cast<int>(std::min(7.0, std::ceil(farRows * hAbs / (zc - hAbs))));
  if (bandPx + 2.0 * (g.overlapRows + g.contextRows) > rows)
    throw ReconError(fmt::format(
        "match.oversampling {}: each object point must be in the band of {} frames of its light, which at "
        "the scan's step of {:.1f} px per same-light frame needs {:.0f} of the field of view's {} rows (plus "
        "{} rows of overlap and context): lower match.oversampling, or the transport step (speed ÷ frame rate ÷ "
        "lights)",
        g.oversampling, g.oversampling, ordinalPx, bandPx, rows, 2 * (g.overlapRows + g.contextRows)));
  // Rows read: the band (up to twice its nominal height: a dropped frame or a slow step), its context, and
  // the partners' rows at up to 1.25 × the nominal baseline and the largest disparity searched. Rows
  // outside are never converted; a partner row there counts as no partner.
  const double bandMaxPx = 2.0 * bandPx;
  const double shiftPx = 1.25 * g.baselines.back() * ordinalPx;
  const double dPx = std::max(std::abs(optics.disparityFromHeight(g.hMinMm, shiftPx)),
                              std::abs(optics.disparityFromHeight(g.hMaxMm, shiftPx)));
  // Padding: context, overlap, the chunk's rounding (LightStack: up to 8 rows), the shift and the searched
  // disparities, the Lanczos taps (4 rows).
  const double pad = g.contextRows + g.overlapRows + 16 + shiftPx + dPx + m.cascadeRadiusPx + 4;
  const double lo = dir > 0 ? g.bandEdgePx : g.bandEdgePx - bandMaxPx;
  const double hi = dir > 0 ? g.bandEdgePx + bandMaxPx : g.bandEdgePx;
  g.readLo = std::clamp(static_cast<int>(std::floor(lo - pad)), 0, rows);
  g.readHi = std::clamp(static_cast<int>(std::ceil(hi + pad)), g.readLo, rows);
  // Rows that carry estimates: the band at up to twice its nominal height. The grid and the integrator's
  // open rows follow from them (a larger band is still integrated: FrameIntegrator closes rows first).
  g.sampleLo = std::clamp(static_cast<int>(std::floor(lo)) - g.overlapRows, 0, rows - 1);
  g.sampleHi = std::clamp(static_cast<int>(std::ceil(hi)) + g.overlapRows, g.sampleLo, rows - 1);
}

} // namespace

ReconSetup makeReconSetup(const ScanInfo &info, const ScanPlan &plan, const ReconParams &params) {
  ReconSetup s{info, plan, params, {}, 0.0, {}, 0};
  const Optics &optics = info.optics;
  if (optics.telecentric())
    throw ReconError("telecentric optics (projection_center_mm: null): there is no parallax, so matching "
                     "cannot measure height");
  if (!(optics.pixelPitchMm > 0)) throw ReconError("pixel pitch must be positive");
  if (info.sensor.width < 8 || info.sensor.height < 8) throw ReconError("sensor smaller than 8x8 px");
  const double stepPx = plan.frameStepMm / optics.pixelPitchMm;
  if (!(std::abs(stepPx) >= 0.05)) throw ReconError("transport does not move between frames: no baseline");

  const int lightCount = static_cast<int>(info.lights.size());
  // Baselines: fractions of the field of view → same-light frame counts (ordinals).
  int minPerPeriod = plan.sequence.period();
  for (int l = 0; l < lightCount; ++l) {
    if (plan.sequence.perPeriod(l) > 0) minPerPeriod = std::min(minPerPeriod, plan.sequence.perPeriod(l));
  }
  const double ordinalPx = std::abs(stepPx) * plan.sequence.period() / std::max(minPerPeriod, 1);
  StackGeometry &g = s.geometry;
  g.optics = optics;
  g.baselines = baselineOrdinals(params.match.baselinesFov, info.sensor.height / ordinalPx);

  s.heightUnitMm = heightUnitMm(info);
  g.sigmaRefMm = params.fusion.sigmaUnits * s.heightUnitMm;
  if (params.match.heightRangeMm) {
    g.hMinMm = params.match.heightRangeMm->first;
    g.hMaxMm = params.match.heightRangeMm->second;
  } else {
    const double s0 = g.baselines.front() * ordinalPx;
    const double a = optics.heightFromDisparity(params.match.searchPx, s0);
    const double b = optics.heightFromDisparity(-params.match.searchPx, s0);
    g.hMinMm = std::min(a, b);
    g.hMaxMm = std::max(a, b);
  }
  if (!(g.hMaxMm > g.hMinMm)) throw ReconError("empty height range");
  // The root searches the depth the optics image too: ±depth_zc · |Zc| (docs/reconstruction.md, "The
  // search range"), coarse to fine.
  const double depth = params.match.heightRangeMm ? 0.0 : params.match.depthZc * std::abs(optics.zc());
  g.rootMinMm = std::min(g.hMinMm, -depth);
  g.rootMaxMm = std::max(g.hMaxMm, depth);
  placeBands(s, ordinalPx);

  // Object grid: every point a frame's band region (all rows when full) can see at any sample height, plus
  // a margin; row 0 is the first row to leave it (the one the first frame sees farthest downstream).
  const double q = params.grid.pitchMm.value_or(optics.pixelPitchMm);
  const double margin = 2 * q;
  const auto [hLo, hHi] = sampleHeights(g);
  double xMin = INFINITY, xMax = -INFINITY, yMin = INFINITY, yMax = -INFINITY;
  for (double h : {hLo, hHi}) {
    for (double u : {0.0, info.sensor.width - 1.0}) {
      for (double v : {0.0 + g.sampleLo, 0.0 + g.sampleHi}) {
        const Point2 p = optics.objectFromPixel(u, v, h, plan.transportStartMm);
        xMin = std::min(xMin, p.x);
        xMax = std::max(xMax, p.x);
        yMin = std::min(yMin, p.y);
        yMax = std::max(yMax, p.y);
      }
    }
  }
  StreamGrid &grid = s.grid;
  grid.pitchMm = q;
  grid.direction = plan.frameStepMm > 0 ? 1 : -1;
  grid.x0Mm = xMin - margin;
  grid.width = static_cast<int>(std::ceil((xMax + margin - grid.x0Mm) / q)) + 1;
  grid.yStartMm = grid.direction > 0 ? yMax + margin : yMin - margin;
  if (grid.width > kMaxGridSide) throw ReconError(fmt::format("object grid {} cells wide: pitch too fine", grid.width));

  // The band holds what one frame reaches plus the rows that the stacks' lag keeps open: a frame is
  // integrated only after its largest-baseline partner arrived, and the lights take turns.
  const double viewRows = (yMax - yMin) / q;
  const double lagFrames = (g.baselines.back() + 2.0) * plan.sequence.period() + plan.sequence.period();
  const double lagRows = lagFrames * std::abs(plan.frameStepMm) / q;
  s.integratorBandRows = static_cast<int>(std::ceil(viewRows + lagRows)) + 16;
  return s;
}

} // namespace ici
