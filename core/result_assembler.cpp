#include "core/result_assembler.h"

#include <algorithm>
#include <cmath>
#include <stdexcept>

#include <fmt/format.h>

namespace ici {

void placeTile(Result &result, const Tile &tile) {
  const Grid &g = result.grid;
  const int col = static_cast<int>(std::lround((tile.grid.x0Mm - g.x0Mm) / g.pitchMm));
  const int row = static_cast<int>(std::lround((tile.grid.y0Mm - g.y0Mm) / g.pitchMm));
  const cv::Rect r(col, row, tile.grid.width, tile.grid.height);
  if ((r & cv::Rect(0, 0, g.width, g.height)) != r)
    throw std::logic_error(fmt::format("tile {},{} lies outside the result grid", tile.tileRow, tile.tileCol));
  tile.height.copyTo(result.height(r));
  tile.confidence.copyTo(result.confidence(r));
  if (!tile.texture.empty()) tile.texture.copyTo(result.texture(r)); // optional over DDS: zeros where absent
  if (!tile.normals.empty() && !result.normals.empty()) tile.normals.copyTo(result.normals(r));
  for (size_t s = 0; s < result.lights.size() && s < tile.lightHeight.size(); ++s) {
    tile.lightHeight[s].copyTo(result.lights[s].height(r));
    tile.lightConf[s].copyTo(result.lights[s].confidence(r));
  }
}

Result emptyResult(const Grid &grid, const std::vector<Light> &lights, bool normals) {
  Result r;
  r.grid = grid;
  r.height = cv::Mat(grid.height, grid.width, CV_32F, cv::Scalar(NAN));
  r.confidence = cv::Mat::zeros(grid.height, grid.width, CV_32F);
  r.texture = cv::Mat::zeros(grid.height, grid.width, CV_8U);
  if (normals) r.normals = cv::Mat(grid.height, grid.width, CV_32FC3, cv::Scalar::all(NAN));
  for (const auto &l : lights)
    r.lights.push_back({l.name, cv::Mat(grid.height, grid.width, CV_32F, cv::Scalar(NAN)),
                        cv::Mat::zeros(grid.height, grid.width, CV_32F)});
  return r;
}

void ResultAssembler::add(const Tile &tile) {
  Stored s;
  s.grid = tile.grid;
  s.height = tile.height.clone();
  s.confidence = tile.confidence.clone();
  s.texture = tile.texture.clone();
  s.normals = tile.normals.clone();
  for (const auto &m : tile.lightHeight) s.lightHeight.push_back(m.clone());
  for (const auto &m : tile.lightConf) s.lightConf.push_back(m.clone());
  tiles_.push_back(std::move(s));
}

Result ResultAssembler::assemble(const Grid &grid) const {
  const bool normals = !tiles_.empty() && !tiles_.front().normals.empty();
  Result r = emptyResult(grid, lights_, normals);
  for (const auto &s : tiles_) {
    Tile t;
    t.grid = s.grid;
    t.height = s.height;
    t.confidence = s.confidence;
    t.texture = s.texture;
    t.normals = s.normals;
    t.lightHeight = s.lightHeight;
    t.lightConf = s.lightConf;
    placeTile(r, t);
  }
  return r;
}

void summarize(Result &result, double heightUnitMm) {
  const Grid &grid = result.grid;
  double sumConf = 0, hMin = INFINITY, hMax = -INFINITY;
  size_t covered = 0, finite = 0, measured = 0;
  for (int r = 0; r < grid.height; ++r) {
    for (int c = 0; c < grid.width; ++c) {
      const float h = result.height.ptr<float>(r)[c];
      const float k = result.confidence.ptr<float>(r)[c];
      sumConf += k;
      if (k >= 0.1f) ++covered;
      if (std::isfinite(h)) {
        ++finite;
        if (k > 0) ++measured;
        hMin = std::min(hMin, static_cast<double>(h));
        hMax = std::max(hMax, static_cast<double>(h));
      }
    }
  }
  const double cells = std::max(1.0, static_cast<double>(grid.width) * grid.height);
  auto num = [](double v) { return fmt::format("{:.6g}", v); };
  result.summary["mean_confidence"] = num(sumConf / cells);
  result.summary["coverage"] = num(static_cast<double>(covered) / cells);
  result.summary["finite_fraction"] = num(static_cast<double>(finite) / cells);
  // Every cell is one of: measured (a height with confidence > 0), filled (a height the regulariser
  // inpainted within tgv.fill_limit_px of a measured cell, confidence 0) or unknown (NaN).
  result.summary["cells_measured"] = std::to_string(measured);
  result.summary["cells_filled"] = std::to_string(finite - measured);
  result.summary["cells_unknown"] = std::to_string(static_cast<size_t>(grid.width) * grid.height - finite);
  // Without a finite height there is no extreme: "nan" (null in result.yaml and scan.json), not ±inf.
  result.summary["height_min_mm"] = finite ? num(hMin) : "nan";
  result.summary["height_max_mm"] = finite ? num(hMax) : "nan";
  result.summary["height_unit_mm"] = num(heightUnitMm);
}

} // namespace ici
