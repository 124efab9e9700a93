#include "core/io/tile_dirs.h"

#include <fmt/format.h>

#include "core/result_assembler.h"

namespace ici {

std::filesystem::path tileDirOf(const std::filesystem::path &tilesRoot, int64_t tileRow, int tileCol) {
  return tilesRoot / fmt::format("r{:05d}_c{:03d}", tileRow, tileCol);
}

void writeTileDir(const std::filesystem::path &dir, const Tile &tile, const std::vector<std::string> &lightNames) {
  Result r;
  r.grid = tile.grid;
  r.height = tile.height;
  r.confidence = tile.confidence;
  r.texture = tile.texture;
  r.normals = tile.normals;
  for (size_t l = 0; l < lightNames.size() && l < tile.lightHeight.size() && l < tile.lightConf.size(); ++l)
    r.lights.push_back({lightNames[l], tile.lightHeight[l], tile.lightConf[l]});
  r.summary["tile_row"] = std::to_string(tile.tileRow);
  r.summary["tile_col"] = std::to_string(tile.tileCol);
  PreviewOptions preview;
  preview.maxPanelSide = kTilePreviewSide;
  writeResult(dir, r, preview);
}

void placeTileDirs(Result &result, const std::vector<std::filesystem::path> &dirs) {
  for (const auto &d : dirs) {
    const Result r = readResult(d);
    Tile t;
    t.grid = r.grid;
    t.height = r.height;
    t.confidence = r.confidence;
    t.texture = r.texture;
    t.normals = r.normals;
    for (const auto &l : r.lights) {
      t.lightHeight.push_back(l.height);
      t.lightConf.push_back(l.confidence);
    }
    placeTile(result, t);
  }
}

} // namespace ici
