#pragma once
// Depth and normal fusion before and inside TGV (DESIGN §4.6, issue 23 item 4): the photometric normals
// become slopes in height units per grid cell, wrong stereo matches that the normals' shape contradicts
// lose their data weight, and the slopes become TGV's gradient guide (TgvGuide) where stereo is weak.
// Stateless functions on planes of one region; reentrant. Used by the TileFinisher.

#include <limits>
#include <utility>
#include <vector>

#include <opencv2/core.hpp>

#include "core/tgv.h"

namespace ici {

// Per cell: the surface slope ∂h/∂col = scaleX·(−nx/nz) and ∂h/∂row = scaleY·(−ny/nz) from the
// normals (CV_32FC3 (nx, ny, nz)), NaN where the normal is unknown, its reliability is 0 or the surface is
// steeper than 60° (nz < 0.5: walls, whose normals the lights rarely see). sx, sy: CV_32F, (re)allocated.
// scaleX = pitch ÷ height unit; scaleY = the same with the sign of the rows' direction in −Y.
void normalSlopes(const cv::Mat &normals, const cv::Mat &reliability, float scaleX, float scaleY, cv::Mat &sx,
                  cv::Mat &sy);

struct OutlierTest {
  int radius = 16;          // cells on each side searched for neighbours
  float threshold = 0.5f;   // height units: a cell off the neighbours' normal-consistent height by more loses its data
  float maxWeight = 0.3f;   // only cells with a data weight below this are tested (strong matches stand)
  // Cells with a weight at or above this are tested only when their 8 neighbours do not already agree with
  // them (fewer than half of those with a height and a slope predict it within threshold): a lone strong
  // spike is tested, the interior of a well-measured surface costs 8 reads a cell, not the whole lattice.
  float screenAbove = std::numeric_limits<float>::infinity();
  float minSupport = 0.15f; // weighted fraction of neighbours agreeing within threshold below which a cell is rejected
  // ... unless at least this fraction of the neighbours, counted alike whatever their weight, agree: a
  // surface that only weak matches reach (a deep pit's floor beside a strongly measured rim) supports itself
  // by number where the rim outweighs it; garbage on weak texture rarely agrees with a third of its neighbours.
  float minCountSupport = 0.3f;
  float consensus = 0.75f;  // a fill is rejected when this fraction of its measured neighbours agree on another height
  // In that consensus a confirmed neighbour (rejectOutliers' `confirmed`: several lights measured its
  // height) weighs at least this much, however weak its match: a pit's floor that only dark, weak matches
  // reach is a measured surface, and its rim's strong matches must not hold a consensus over it.
  float confirmedWeight = 1.0f;
  // A fill stands, whatever the consensus, where that consensus is the upper side's own height (rejectOutliers'
  // `fillUpper`, within threshold) and the fill lies more than this many thresholds below it. The normals do
  // not see a vertical wall, so across one the rim's neighbours always predict the rim's height: beside a
  // deep wall that is what a consensus of them means, not a bridge (a bridge's height lies between the sides).
  float wallJumps = 20.0f;
  // A measured cell where `single` (rejectOutliers) is set, one light's match that no second light
  // measured alike, is judged by number, whatever its weight and its neighbours': with at least
  // minSingleVoters of them, it is rejected when fewer than maxSingleSupport of them (counted alike)
  // predict it. The lights see the part through different frames, so texture that one light matches
  // well the others match too; a lone strong match of one light amid weak ones is a wrong match that
  // happened to look distinctive (a 1.4 mm spike at calibrated confidence 0.99 on a smooth plate), and
  // a few other wrong matches near its height must not carry it by their weight.
  int minSingleVoters = 8;
  float maxSingleSupport = 0.15f;
};

// Wrong matches on weak texture: for every cell with finite f and 0 < w < test.maxWeight (and, at or above
// test.screenAbove, neighbours that disagree with it), each finite
// neighbour j within the radius that has a slope predicts f_j + the slopes integrated from j to the
// cell (trapezoid along the straight line). A measured cell gets w = 0 when the neighbours whose
// prediction is within test.threshold of it hold under test.minSupport of the neighbours' weight and are
// under test.minCountSupport of their number.
// Cells where fill (CV_8U, or empty) is non-zero hold the occlusion fill's data: one is rejected only
// where the measured neighbours agree (test.consensus of their weight within test.threshold of their
// median) on a height it is farther than test.threshold from: the normals bridge that hole smoothly.
// There a neighbour where `confirmed` (CV_8U, or empty) is non-zero weighs at least test.confirmedWeight;
// `fillUpper` (CV_32F, or empty) holds each fill's upper side, NaN elsewhere (test.wallJumps).
// `single` (CV_8U, or empty): non-zero where a measured cell's height is one light's alone (no second
// light measured it within the finisher's tolerance); such a cell is judged by the number of its
// neighbours that predict it, whatever the weights (test.minSingleVoters, test.maxSingleSupport), and
// by the rules above when that number is enough.
// Returns the number of cells rejected in rows `counted`. f, w: CV_32F of one size (w modified); sx, sy
// from normalSlopes.
// scratch: reused between calls.
int rejectOutliers(const cv::Mat &f, cv::Mat &w, const cv::Mat &fill, const cv::Mat &confirmed,
                   const cv::Mat &fillUpper, const cv::Mat &sx, const cv::Mat &sy, const OutlierTest &test,
                   cv::Range counted, std::vector<std::pair<float, float>> &scratch, const cv::Mat &single = cv::Mat());

// The guide of TGV's normal term: w1 at (r, c) stands for u(r, c+1) − u(r, c) and w2 for u(r+1, c) − u(r, c),
// so gx, gy are the means of the two cells' slopes; the weight is the lower of the cells' normal
// reliability times 1 − the stereo weight there (clamped to [0, 1]; 0 where f is not finite): the lights
// shape what matching could not. No slope at either cell: weight 0.
void buildNormalGuide(const cv::Mat &sx, const cv::Mat &sy, const cv::Mat &reliability, const cv::Mat &f,
                      const cv::Mat &w, TgvGuide &guide);

} // namespace ici
