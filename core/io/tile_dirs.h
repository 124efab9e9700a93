#pragma once
// The tiles/ side of a result directory (docs/daemon.md, Results): how a finished tile is stored as a
// DESIGN §3 directory of its own grid, and how a result is assembled from stored tiles. The daemon
// (ScanOutput) and ici-sub both go through here, so their result directories are the same files.

#include <cstdint>
#include <filesystem>
#include <string>
#include <vector>

#include "core/io/result_io.h"
#include "core/tile_finisher.h"

namespace ici {

// A stored tile's preview.png shows panels of at most this many pixels a side: half a default tile (256
// cells), a third of the cost of a full-resolution one on the output stage (docs/formats.md, preview.png).
inline constexpr int kTilePreviewSide = 128;

// tiles/rRRRRR_cCCC under `tilesRoot`.
std::filesystem::path tileDirOf(const std::filesystem::path &tilesRoot, int64_t tileRow, int tileCol);
// Writes `tile` to `dir` (its preview.png at kTilePreviewSide); lightNames[l] names tile.lightHeight[l] (extra
// planes without a name are not written).
void writeTileDir(const std::filesystem::path &dir, const Tile &tile, const std::vector<std::string> &lightNames);
// Reads each stored tile and places it into `result` (rasters allocated over result.grid, emptyResult).
// Throws FormatError naming a tile that cannot be read, std::logic_error for one outside the grid.
void placeTileDirs(Result &result, const std::vector<std::filesystem::path> &dirs);

} // namespace ici
