#pragma once
// What the pipeline's pools hold (docs/architecture.md): one slot type per ring. A slot is written by the
// stage that acquired it and read by the next one; its buffers are made at the first use and grow only,
// so steady state allocates nothing.

#include <algorithm>
#include <vector>

#include <opencv2/core.hpp>

#include "core/integrator.h"
#include "core/scan.h"
#include "core/tile_finisher.h"
#include "drivers/dds/publisher.h"

namespace ici {

// acquisition → demux → matcher (and → recorder): one camera frame.
struct FrameSlot {
  cv::Mat image;
  FrameRecord record;
  int64_t hostNs = 0;     // when it arrived (monotonic)
  int64_t exposureNs = 0; // when it was exposed, host clock (monotonic)
};

// matcher → integrate: one frame's estimates over its band of rows.
struct EstimateSlot {
  int light = 0;
  FrameRecord record;
  int64_t hostNs = 0;                        // arrival of the newest frame that went into the estimate (monotonic)
  int64_t exposureNs = 0;                    // that frame's exposure, host clock (monotonic)
  cv::Mat image, height, confidence, weight; // the band's rows: views of buf
  int firstRow = 0;                          // sensor row of the planes' row 0
  cv::Mat buf[4];                            // grow to the largest band
};

// integrate → TGV: one closed grid row.
struct RowSlot {
  GridRow row;
  int64_t lastFrameHostNs = 0;
  FrameStamp firstFrame, lastFrame; // first frame that reached the row; newest when it closed
};

// TGV → output (→ publish): one finished tile.
struct TileSlot {
  Tile tile;                 // continuous headers over the front of the buffers below
  std::vector<cv::Mat> full; // planes at full tile size, allocated once
  int64_t lastFrameHostNs = 0;
  FrameStamp firstFrame, lastFrame;
};

// Copies src into a view of buf's first rows; buf grows to the largest plane seen and is never reallocated
// for a smaller one (bands vary by a few rows from frame to frame).
inline void copyPlane(const cv::Mat &src, cv::Mat &buf, cv::Mat &dst) {
  if (src.empty()) {
    dst = cv::Mat();
    return;
  }
  if (buf.rows < src.rows || buf.cols != src.cols || buf.type() != src.type())
    buf.create(std::max(buf.rows, src.rows), src.cols, src.type());
  dst = buf.rowRange(0, src.rows);
  src.copyTo(dst);
}

} // namespace ici
