#include "core/reconstructor.h"

#include <algorithm>
#include <cmath>
#include <set>

#include <opencv2/imgproc.hpp>
#include <fmt/ranges.h>
#include <spdlog/spdlog.h>

#include "core/photometric.h"
#include "core/tgv.h"

namespace ici {

ScanPlan planFromFrames(const ScanInfo &info, const std::vector<FrameRecord> &frames) {
  if (frames.size() < 2) throw ReconError("scan has fewer than 2 frames: nothing to match");
  std::string why;
  auto seq = LightSequence::infer(frames, static_cast<int>(info.lights.size()), &why);
  if (!seq) throw ReconError(why);
  ScanPlan plan{*seq, 0.0, frames.front().transportMm, frames.front().transportMm};
  std::vector<double> steps;
  for (size_t i = 1; i < frames.size(); ++i) {
    const auto gap = static_cast<double>(frames[i].index - frames[i - 1].index);
    if (gap > 0) steps.push_back((frames[i].transportMm - frames[i - 1].transportMm) / gap);
  }
  for (const auto &f : frames) {
    plan.transportMinMm = std::min(plan.transportMinMm, f.transportMm);
    plan.transportMaxMm = std::max(plan.transportMaxMm, f.transportMm);
  }
  std::nth_element(steps.begin(), steps.begin() + static_cast<std::ptrdiff_t>(steps.size() / 2), steps.end());
  plan.frameStepMm = steps[steps.size() / 2];
  return plan;
}

double heightUnitMm(const ScanInfo &info) {
  const double third = info.sensor.height / 3.0;
  return std::abs(info.optics.heightFromDisparity(1.0, third));
}

namespace {

// Cells no view measured beside a height discontinuity are, almost always, the farther surface hidden
// by the nearer one, or cells whose windows straddled the edge. TGV alone would bridge such a hole with a
// ramp; instead each such cell gets a weak datum from one side, wherever the measured cells on opposite
// sides of the hole differ by more than `jump`. Holes with consistent borders are left to the
// regulariser. Heights here are in height units (`unitMm` converts back to mm).
//
// Along u the transport never changes the view, so a strip of floor beside a wall is hidden in every
// frame. Its width follows from the optics: a floor point at X, height hf, seen past an edge at height
// hu moves by ΔX = X·(hf − hu)/(Zc − hf) while its ray rises to hu; when that motion points at the
// wall, |ΔX| of floor is hidden. A run of unmeasured cells along u is therefore split as
// [lower-side straddle][hidden strip][upper-side straddle], the two straddle zones equal, and filled
// with the lower value up to the wall and the upper value after it. Along v and the diagonals (where
// other frames see the strip) the lower value is used: the occluded surface is the farther one.
void occlusionFill(cv::Mat &f, cv::Mat &w, double jump, const Optics &optics, const Grid &grid, double unitMm) {
  constexpr int kRadius = 12;          // cells searched on each side
  constexpr float kKnown = 0.2f;      // confidence that counts as measured
  constexpr float kFillWeight = 0.02f; // weak: the regulariser may still move it
  const int rows = f.rows;
  const int cols = f.cols;
  const cv::Mat f0 = f.clone();
  const cv::Mat w0 = w.clone();
  cv::Mat filled(rows, cols, CV_8U, cv::Scalar(0));
  auto known = [&](int r, int c) { return w0.ptr<float>(r)[c] >= kKnown && std::isfinite(f0.ptr<float>(r)[c]); };
  auto put = [&](int r, int c, float v) {
    f.ptr<float>(r)[c] = v;
    w.ptr<float>(r)[c] = kFillWeight;
    filled.ptr<uchar>(r)[c] = 1;
  };

  // 1. Runs along u, split by the visibility model.
  const double zc = optics.zc();
  for (int r = 0; r < rows; ++r) {
    int c = 0;
    while (c < cols) {
      if (known(r, c)) {
        ++c;
        continue;
      }
      const int c0 = c;
      while (c < cols && !known(r, c)) ++c;
      const int c1 = c - 1; // unmeasured run [c0, c1]
      const int n = c1 - c0 + 1;
      if (c0 == 0 || c1 == cols - 1 || n > kRadius) continue;
      const float left = f0.ptr<float>(r)[c0 - 1];
      const float right = f0.ptr<float>(r)[c1 + 1];
      if (!(std::abs(left - right) > jump)) continue;
      const bool lowerLeft = left < right;
      const double hf = std::min(left, right) * unitMm;
      const double hu = std::max(left, right) * unitMm;
      const double xWall = grid.xOf(0.5 * (c0 + c1));
      const double dx = xWall * (hf - hu) / (zc - hf); // motion of the floor point's ray, mm along X
      // Hidden only when the ray moves from the lower side toward the upper side.
      const bool towardUpper = lowerLeft ? dx > 0 : dx < 0;
      const int hidden = towardUpper ? std::min(n, static_cast<int>(std::lround(std::abs(dx) / grid.pitchMm))) : 0;
      const int straddle = (n - hidden) / 2;
      const int lowerCells = hidden + straddle + ((n - hidden) % 2); // an odd cell goes to the lower side
      for (int k = 0; k < n; ++k) {
        const bool lower = k < lowerCells;
        const int cc = lowerLeft ? c0 + k : c1 - k;
        put(r, cc, lower ? std::min(left, right) : std::max(left, right));
      }
    }
  }

  // 2. Remaining holes: the lower side along v or a diagonal.
  auto nearest = [&](int r, int c, int dr, int dc, float &value) {
    for (int k = 1; k <= kRadius; ++k) {
      const int rr = r + k * dr;
      const int cc = c + k * dc;
      if (rr < 0 || cc < 0 || rr >= rows || cc >= cols) return false;
      if (known(rr, cc)) {
        value = f0.ptr<float>(rr)[cc];
        return true;
      }
    }
    return false;
  };
  constexpr int kAxes[3][2] = {{1, 0}, {1, 1}, {1, -1}};
  for (int r = 0; r < rows; ++r) {
    for (int c = 0; c < cols; ++c) {
      if (known(r, c) || filled.ptr<uchar>(r)[c]) continue;
      float fill = INFINITY;
      for (const auto &a : kAxes) {
        float lo, hi;
        if (nearest(r, c, a[0], a[1], lo) && nearest(r, c, -a[0], -a[1], hi) && std::abs(lo - hi) > jump)
          fill = std::min({fill, lo, hi});
      }
      if (std::isfinite(fill)) put(r, c, fill);
    }
  }
}

} // namespace

Reconstructor::Reconstructor(const ScanInfo &info, const ScanPlan &plan, const ReconParams &params)
    : info_(info), plan_(plan), params_(params) {
  const Optics &optics = info.optics;
  if (optics.telecentric())
    throw ReconError("telecentric optics (projection_center_mm: null): there is no parallax, so matching "
                     "cannot measure height");
  if (!(optics.pixelPitchMm > 0)) throw ReconError("pixel pitch must be positive");
  const double stepPx = plan.frameStepMm / optics.pixelPitchMm;
  if (std::abs(stepPx) < 0.05) throw ReconError("transport does not move between frames: no baseline");

  const int lightCount = static_cast<int>(info.lights.size());
  // Baselines: fractions of the field of view → same-light frame counts (ordinals).
  int minPerPeriod = plan.sequence.period();
  for (int s = 0; s < lightCount; ++s) {
    if (plan.sequence.perPeriod(s) > 0) minPerPeriod = std::min(minPerPeriod, plan.sequence.perPeriod(s));
  }
  const double ordinalPx = std::abs(stepPx) * plan.sequence.period() / std::max(minPerPeriod, 1);
  std::set<int> ords;
  for (double f : params.match.baselinesFov) {
    const int b = std::max(1, static_cast<int>(std::lround(f * info.sensor.height / ordinalPx)));
    // A baseline must leave overlap between the two frames.
    if (b * ordinalPx < 0.8 * info.sensor.height) ords.insert(b);
  }
  if (ords.empty()) ords.insert(1);
  geometry_.optics = optics;
  geometry_.baselines.assign(ords.begin(), ords.end());

  heightUnitMm_ = heightUnitMm(info);
  geometry_.sigmaRefMm = params.fusion.sigmaUnits * heightUnitMm_;
  if (params.match.heightRangeMm) {
    geometry_.hMinMm = params.match.heightRangeMm->first;
    geometry_.hMaxMm = params.match.heightRangeMm->second;
  } else {
    const double s0 = geometry_.baselines.front() * ordinalPx;
    const double a = optics.heightFromDisparity(params.match.searchPx, s0);
    const double b = optics.heightFromDisparity(-params.match.searchPx, s0);
    geometry_.hMinMm = std::min(a, b);
    geometry_.hMaxMm = std::max(a, b);
  }
  if (!(geometry_.hMaxMm > geometry_.hMinMm)) throw ReconError("empty height range");
  stats_.baselines = geometry_.baselines;
  stats_.hMinMm = geometry_.hMinMm;
  stats_.hMaxMm = geometry_.hMaxMm;

  for (int s = 0; s < lightCount; ++s) stacks_.push_back(std::make_unique<LightStack>(geometry_, params_));

  // Object grid: every point any frame can see at h = 0, plus a margin.
  const double q = params.grid.pitchMm.value_or(optics.pixelPitchMm);
  const double p = optics.pixelPitchMm;
  const double margin = 2 * q;
  Grid g;
  g.pitchMm = q;
  g.x0Mm = (0 - optics.u0) * p - margin;
  const double x1 = (info.sensor.width - 1 - optics.u0) * p + margin;
  g.y0Mm = (0 - optics.v0) * p - plan.transportMaxMm - margin;
  const double y1 = (info.sensor.height - 1 - optics.v0) * p - plan.transportMinMm + margin;
  g.width = static_cast<int>(std::ceil((x1 - g.x0Mm) / q)) + 1;
  g.height = static_cast<int>(std::ceil((y1 - g.y0Mm) / q)) + 1;
  integrator_ = std::make_unique<Integrator>(optics, g, lightCount, params.fusion, geometry_.sigmaRefMm);
}

void Reconstructor::addFrame(const FrameRecord &record, const cv::Mat &raw) {
  if (raw.rows != info_.sensor.height || raw.cols != info_.sensor.width)
    throw ReconError("frame " + std::to_string(record.index) + ": size differs from the sensor");
  const int light = plan_.sequence.lightOf(record.index);
  if (light != record.light)
    throw ReconError("frame " + std::to_string(record.index) + ": light " + std::to_string(record.light) +
                     " differs from the strobe sequence (" + std::to_string(light) + ")");
  ++stats_.framesIn;
  stacks_[static_cast<size_t>(light)]->push(plan_.sequence.ordinalOf(record.index), record, raw,
                                            [&](FrameEstimate &e) {
                                              integrator_->add(light, e);
                                              ++stats_.framesIntegrated;
                                            });
}

Result Reconstructor::finish() {
  for (size_t s = 0; s < stacks_.size(); ++s) {
    stacks_[s]->flush([&](FrameEstimate &e) {
      integrator_->add(static_cast<int>(s), e);
      ++stats_.framesIntegrated;
    });
    stats_.pairsMatched += stacks_[s]->pairsMatched();
  }
  const Grid &grid = integrator_->grid();
  Result result;
  result.grid = grid;
  std::vector<LightMaps> lights = integrator_->lightMaps();
  FusedMaps fused = integrator_->fuse(lights);

  for (size_t s = 0; s < lights.size(); ++s) {
    result.lights.push_back({info_.lights[s].name, lights[s].height, lights[s].confidence});
  }

  // Texture: mean of the lights' registered textures (the all-in-focus image of the object).
  cv::Mat tex(grid.height, grid.width, CV_32F, cv::Scalar(0));
  std::vector<cv::Mat> textures;
  for (const auto &l : lights) textures.push_back(l.texture);
  for (int r = 0; r < grid.height; ++r) {
    for (int c = 0; c < grid.width; ++c) {
      double sum = 0;
      int n = 0;
      for (const auto &t : textures) {
        const float v = t.ptr<float>(r)[c];
        if (std::isfinite(v)) {
          sum += v;
          ++n;
        }
      }
      tex.ptr<float>(r)[c] = n ? static_cast<float>(sum / n) : 0.0f;
    }
  }
  tex.convertTo(result.texture, CV_8U, 255.0);

  if (params_.photometric.enabled && info_.lights.size() >= 3) {
    PhotometricResult ps = photometricStereo(textures, info_.lights, params_.photometric.shadowFraction);
    result.normals = ps.normals;
  }

  // Regularise in height units so the same weights fit every optical set-up.
  cv::Mat height = fused.height;
  cv::Mat conf = fused.confidence;
  if (params_.tgvEnabled) {
    cv::Mat f = fused.height / heightUnitMm_;
    cv::Mat w = conf.clone();
    occlusionFill(f, w, 4.0 * geometry_.sigmaRefMm / heightUnitMm_, info_.optics, grid, heightUnitMm_);
    cv::Mat u = tgvSolveTiled(f, w, params_.tgv);
    cv::Mat out = u * heightUnitMm_;
    const double sref2 = geometry_.sigmaRefMm * geometry_.sigmaRefMm;
    for (int r = 0; r < grid.height; ++r) {
      float *cp = conf.ptr<float>(r);
      const float *hp = fused.height.ptr<float>(r);
      const float *op = out.ptr<float>(r);
      for (int c = 0; c < grid.width; ++c) {
        if (std::isfinite(hp[c])) {
          const double d = op[c] - hp[c];
          cp[c] = static_cast<float>(cp[c] * std::exp(-0.5 * d * d / (4.0 * sref2)));
        }
      }
    }
    height = out;
  }

  result.height = height;
  result.confidence = conf;

  // Summary statistics.
  double sumConf = 0, hMin = INFINITY, hMax = -INFINITY;
  size_t covered = 0, finite = 0;
  for (int r = 0; r < grid.height; ++r) {
    for (int c = 0; c < grid.width; ++c) {
      const float h = height.ptr<float>(r)[c];
      const float k = conf.ptr<float>(r)[c];
      sumConf += k;
      if (k >= 0.1f) ++covered;
      if (std::isfinite(h)) {
        ++finite;
        hMin = std::min(hMin, static_cast<double>(h));
        hMax = std::max(hMax, static_cast<double>(h));
      }
    }
  }
  const double cells = static_cast<double>(grid.width) * grid.height;
  auto num = [](double v) { return fmt::format("{:.6g}", v); };
  result.summary["frames"] = std::to_string(stats_.framesIn);
  result.summary["pairs_matched"] = std::to_string(stats_.pairsMatched);
  result.summary["mean_confidence"] = num(sumConf / cells);
  result.summary["coverage"] = num(covered / cells);
  result.summary["finite_fraction"] = num(finite / cells);
  result.summary["height_min_mm"] = num(hMin);
  result.summary["height_max_mm"] = num(hMax);
  result.summary["height_unit_mm"] = num(heightUnitMm_);
  result.summary["baselines_frames"] = fmt::format("[{}]", fmt::join(stats_.baselines, ", "));
  result.summary["search_height_range_mm"] = "[" + num(stats_.hMinMm) + ", " + num(stats_.hMaxMm) + "]";
  return result;
}

} // namespace ici
