#pragma once
// Integration of per-frame height estimates into the object grid (DESIGN §4.4): each estimate is placed
// at the object point it saw, using its own height (parallax-compensated), into per-light accumulators.
// Accumulators keep sums, never frames, and only for the rows that a frame can still reach: they form a
// rolling band of rows of the StreamGrid. A row leaves the band when it is final (closeRow): its per-light
// maps and the light fusion are computed and handed on, and its accumulators are cleared for reuse.
// Memory is fixed at construction (and one row of scratch at the first frame); nothing grows with scan
// length. Thread-bound: owned by the fuse+integrate stage.

#include <cstdint>
#include <vector>

#include <opencv2/core.hpp>

#include "core/huge_pages.h"
#include "core/light_stack.h"
#include "core/recon_params.h"
#include "core/stream_grid.h"

namespace ici {

// One final row of the object grid (row j of the StreamGrid): the S-deep tensor of DESIGN §3 and the
// fusion of the lights. Every plane is 1 × width CV_32F.
struct GridRow {
  int64_t j = 0;
  std::vector<cv::Mat> lightHeight; // mm, NaN unknown
  std::vector<cv::Mat> lightConf;   // [0, 1]
  std::vector<cv::Mat> lightTex;    // mean normalised intensity, NaN unseen
  cv::Mat height;                   // fused, mm, NaN unknown
  cv::Mat conf;                     // fused, [0, 1]

  // Allocates the planes (start-up only).
  void allocate(int lights, int width);
  void copyTo(GridRow &dst) const; // dst must be allocated to the same shape
};

struct IntegratorCounters {
  uint64_t lateSamples = 0;  // samples for rows already closed (transport ran backwards): dropped
  uint64_t clippedSamples = 0; // samples outside the grid's columns or before row 0
};

class Integrator {
public:
  // bandRows: rows kept open at once; must cover every row one frame can reach plus the stacks' lag.
  Integrator(const Optics &optics, const StreamGrid &grid, int bandRows, int lightCount, const FusionParams &params,
             double sigmaRefMm);

  // Adds an estimate. Rows it reaches beyond the band are not accumulated: the caller closes rows first
  // (see lastRowReached()). Samples for closed rows are counted as late.
  void add(int light, const FrameEstimate &estimate);

  // The first row still open; rows below it have been closed.
  [[nodiscard]] int64_t firstOpenRow() const { return firstOpen_; }
  // One past the last row any sample has reached (0 before the first sample).
  [[nodiscard]] int64_t rowsReached() const { return rowsReached_; }
  [[nodiscard]] int bandRows() const { return bandRows_; }

  // Closes the first open row: computes its maps into `out` (allocated by GridRow::allocate) and clears
  // its accumulators.
  void closeRow(GridRow &out);

  [[nodiscard]] const StreamGrid &grid() const { return grid_; }
  [[nodiscard]] const IntegratorCounters &counters() const { return counters_; }

private:
  // One grid cell's sums, interleaved: a sample's four bilinear corners touch two pairs of adjacent
  // cells (two cache lines when c0 is even), not four cells in each of eight separate planes.
  struct alignas(32) Cell {
    float w, wh, wh2, w2, wc, mass, tex, texW;
  };
  struct Acc {
    std::vector<Cell, HugePageAllocator<Cell>> cells; // bandRows × width, row j at j mod bandRows
    [[nodiscard]] Cell *row(int slot, int width) { return cells.data() + static_cast<size_t>(slot) * width; }
  };
  Optics optics_;
  StreamGrid grid_;
  int bandRows_;
  FusionParams params_;
  double sigmaRefMm_;
  double viewMass_; // bilinear weight one frame splats into a cell: (q / p)², its pixels
  std::vector<Acc> acc_;
  int64_t firstOpen_ = 0;
  int64_t rowsReached_ = 0;
  IntegratorCounters counters_;
  // Per-row scratch of closeRow (per light): height, confidence, mass.
  std::vector<float> rowMass_;
  // add(): (u − u0)·p/q per image column, and one image row's grid columns and rows (sized by the frame
  // width on the first add).
  std::vector<double> colScale_, rowCol_, rowRow_;
};

} // namespace ici
