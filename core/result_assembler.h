#pragma once
// Results from tiles (DESIGN §3): a result's rasters allocated over its grid (emptyResult), each tile
// placed into them (placeTile), the summary statistics (summarize); and ResultAssembler, which keeps a
// scan's tiles in memory and assembles its result once the scan ends (ici-recon). ResultAssembler is
// thread-bound; the functions are reentrant.

#include <vector>

#include <opencv2/core.hpp>

#include "core/geometry.h"
#include "core/result.h"
#include "core/scan.h"
#include "core/tile_finisher.h"

namespace ici {

// Collects tiles in memory and assembles the result raster once the scan ends (ici-recon).
class ResultAssembler {
public:
  explicit ResultAssembler(const std::vector<Light> &lights) : lights_(lights) {}
  void add(const Tile &tile);
  // The whole result over `grid` (StreamGrid::resultGrid of the rows received); summary left empty.
  [[nodiscard]] Result assemble(const Grid &grid) const;

private:
  struct Stored {
    Grid grid;
    cv::Mat height, confidence, texture, normals;
    std::vector<cv::Mat> lightHeight, lightConf;
  };
  std::vector<Light> lights_;
  std::vector<Stored> tiles_;
};

// Places one tile into a result whose rasters are allocated over result.grid.
void placeTile(Result &result, const Tile &tile);
// Allocates the rasters of a result over grid (height NaN, confidence 0, texture 0) for `lights`.
Result emptyResult(const Grid &grid, const std::vector<Light> &lights, bool normals);
// The summary statistics of DESIGN §3 computed from the rasters (plus `extra` entries).
void summarize(Result &result, double heightUnitMm);

} // namespace ici
