#include "core/io/tile_dirs.h"

#include <exception>
#include <mutex>

#include <fmt/format.h>
#include <opencv2/core/utility.hpp>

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
  // The tiles are read on every core OpenCV's pool has: the scan's end waits on this, with the pipeline
  // idle. Each tile lands in its own rectangle of the rasters (placeTile only writes into views of them).
  // The error reported is the first tile's in order, as a sequential read would report it.
  std::mutex mutex;
  size_t failedAt = dirs.size();
  std::exception_ptr failure;
  cv::parallel_for_(cv::Range(0, static_cast<int>(dirs.size())), [&](const cv::Range &range) {
    for (int i = range.start; i < range.end; ++i) {
      try {
        const Result r = readResult(dirs[static_cast<size_t>(i)]);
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
      } catch (...) {
        const std::lock_guard lock(mutex);
        if (static_cast<size_t>(i) < failedAt) {
          failedAt = static_cast<size_t>(i);
          failure = std::current_exception();
        }
      }
    }
  });
  if (failure) std::rethrow_exception(failure);
}

} // namespace ici
