#pragma once
// The last stages of DESIGN §4: final rows of the object grid become tiles. The TileFinisher keeps a
// band of final rows (tile side + twice the halo + the occlusion-fill reach); as soon as every row a tile
// row depends on is final it fills occlusions, regularises each tile with TGV on its halo (with the
// photometric normals' term and outlier test, core/normal_guide.h), lowers the confidence where TGV
// moved the height, computes texture and normals (once per row), and hands the tiles on. A tile's
// content depends only on rows within its reach, so the daemon's streaming tiles equal ici-recon's.
// Thread-bound: owned by the TGV+tile stage. With a ForkJoin (setForkJoin) a tile row's TGV solves are
// shared with a helper thread that has nothing else to do (the daemon's matchers once their frames are
// matched), tile by tile; the results are the same bits either way.

#include <cstdint>
#include <functional>
#include <memory>
#include <string>
#include <utility>
#include <vector>

#include <opencv2/core.hpp>

#include "core/fork_join.h"
#include "core/function_ref.h"
#include "core/integrator.h"
#include "core/photometric.h"
#include "core/recon_params.h"
#include "core/scan.h"
#include "core/stream_grid.h"
#include "core/tgv.h"

namespace ici {

// One finished tile: a sub-raster of the result (DESIGN §3 orientation, rows in increasing Y).
// Planes are borrowed from the finisher: valid for the duration of the sink call only.
struct Tile {
  int64_t tileRow = 0; // in the order tiles become final (row j / tile side)
  int tileCol = 0;
  Grid grid;                        // origin, pitch and size of this tile
  cv::Mat height;                   // CV_32F mm, NaN where unknown
  cv::Mat confidence;               // CV_32F [0, 1]
  cv::Mat texture;                  // CV_8U
  cv::Mat normals;                  // CV_32FC3 or empty
  std::vector<cv::Mat> lightHeight; // CV_32F per light
  std::vector<cv::Mat> lightConf;
};

struct FinisherSetup {
  ScanInfo info;
  StreamGrid grid;
  ReconParams params;
  double heightUnitMm = 0.0;
  double sigmaRefMm = 0.0;
};

class TileFinisher {
public:
  using Sink = FunctionRef<void(const Tile &)>;

  explicit TileFinisher(const FinisherSetup &setup);

  // Appends the next final row (rows arrive in order j = 0, 1, ...). Calls sink for every tile that
  // became final.
  void addRow(const GridRow &row, const Sink &sink);
  // End of scan: every row received is final and the grid ends after the last one.
  void finish(const Sink &sink);

  [[nodiscard]] int64_t rowsReceived() const { return rows_; }
  [[nodiscard]] int64_t tilesEmitted() const { return tiles_; }
  // TGV solves run and their iterations in all (the gap rule, TgvParams::tolerance, ends some early).
  [[nodiscard]] int64_t tgvSolves() const { return tgvSolves_; }
  [[nodiscard]] int64_t tgvIterations() const { return tgvIterations_; }
  // Median relative primal–dual gap at the end of the solves that ran (a tile without data runs none);
  // NaN without a gap tolerance.
  [[nodiscard]] double tgvGapMedian() const;
  // Cells published with a height where nothing measured one but the normal term shaped it (the guide
  // was on there); such a cell's raw confidence is the normals-only band (tgv.normals_only_confidence).
  [[nodiscard]] int64_t normalsOnlyCells() const { return normalsOnly_; }
  // Weak matches and occlusion fills whose data the normals' outlier test removed (core/normal_guide.h).
  [[nodiscard]] int64_t normalOutliers() const { return outliers_; }
  // Cells left unknown by the anchor limit (ReconParams::anchorLimitPx) that would have had a height.
  [[nodiscard]] int64_t unanchoredCells() const { return unanchored_; }
  [[nodiscard]] int tileSide() const { return tileSide_; }
  // Rows after a tile row's last row that must be final before it can be solved.
  [[nodiscard]] int lookaheadRows() const { return reach_; }

  // Shares each tile row's TGV solves through `fork` (a helper thread that claims the posted job solves
  // tiles beside this one), or solves all on the calling thread (nullptr, the default). The ForkJoin must
  // outlive its use here.
  void setForkJoin(ForkJoin *fork) { fork_ = fork; }
  // Tiles whose TGV a helper thread solved.
  [[nodiscard]] int64_t tilesSolvedByHelper() const { return helped_; }

private:
  void solveTileRow(int64_t tileRow, int64_t rowsAvailable, const Sink &sink);
  // unanchoredMask_ over band rows [j0, j1): 0 where the cell is anchored (see the .cpp), 255 elsewhere.
  void markUnanchored(int64_t j0, int64_t j1, double unitMm);
  // confirmed_ over the TGV region (f_'s rows, band row lo first): 1 where a measured cell's fused height
  // is what three lights (all in a scan with fewer) measured; single_: 1 where no second light measured
  // it (a scan with two lights or more), for the outlier test and the occlusion fill's sides.
  void markConfirmed(int64_t lo, double unitMm);
  // start_ over the TGV region: how much each cell counts in TGV's start (after markConfirmed).
  void markStartCertainty();

  FinisherSetup setup_;
  int lights_ = 0;
  int width_ = 0;
  int tileSide_ = 0;
  int reach_ = 0;       // rows after (and before) a tile row it reads: the region's, or the anchor limit
  int regionReach_ = 0; // the TGV region's rows beyond the core: halo + fill radius, or the fill limit
  int bandRows_ = 0;
  // Band of final rows, row j at j mod bandRows_.
  std::vector<cv::Mat> lightH_, lightC_, lightT_;
  cv::Mat fusedH_, fusedC_;
  int64_t rows_ = 0;
  int64_t nextTileRow_ = 0;
  int64_t tiles_ = 0;
  int64_t tgvSolves_ = 0, tgvIterations_ = 0;
  std::vector<float> tgvGaps_;
  std::unique_ptr<TgvBackend> tgv_ = makeTgvBackend("cpu");
  std::unique_ptr<TgvBackend> tgvHelper_; // the helper's solver (made with the first shared tile row)
  ForkJoin *fork_ = nullptr;
  std::vector<TgvStats> tileStats_; // one tile row's solves, in tile order
  int64_t helped_ = 0;
  // Photometric normals per band row (computed once per row as it arrives) and their reliability.
  bool normals_ = false;
  cv::Mat normalsBand_, normalRelBand_; // CV_32FC3, CV_32F
  std::vector<cv::Mat> rowTex_;         // headers onto one band row of each light's texture
  PhotometricResult rowPs_;             // headers onto one band row of the planes above
  TgvGuide guide_;                      // the region's gradient guide (height units per cell)
  cv::Mat nRegion_, relRegion_, slopeX_, slopeY_;
  std::vector<std::pair<float, float>> outlierScratch_;
  std::vector<uchar> stripDatum_;                 // fillHiddenStrips' scratch: one row's data mask
  std::vector<std::pair<int, float>> stripFills_; // and its fills
  int64_t outliers_ = 0;    // weak matches and fills the normals' test rejected, in the tiles' core rows
  int64_t normalsOnly_ = 0; // cells with a height that only the normals shaped (no stereo)
  int64_t unanchored_ = 0;  // core cells left unknown because no anchored cell is within the anchor limit
  // Work planes of one tile row (region = core rows ± reach), reused.
  cv::Mat f_, w_, f0_, w0_, filled_, solved_, start_, confirmed_, single_;
  cv::Mat fillUpper_; // occlusionFill's upper side of each fill (NaN elsewhere): the outlier test's wallJumps
  cv::Mat unmeasured_, distance_; // CV_8U mask, CV_32F distance to the nearest measured cell (fill limit)
  cv::Mat agree_, unanchoredMask_, anchorDistance_; // lights agree (0/1); the same for the nearest anchored cell
  std::vector<cv::Mat> tileTex_; // one tile's texture per light, and their mean (reused tile to tile)
  cv::Mat tileTexMean_;
  Tile tile_;
};

} // namespace ici
