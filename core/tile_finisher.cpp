#include "core/tile_finisher.h"

#include <algorithm>
#include <array>
#include <atomic>
#include <cmath>
#include <limits>

#include <fmt/format.h>
#include <opencv2/imgproc.hpp>

#include "core/normal_guide.h"
#include "core/photometric.h"

namespace ici {

namespace {

constexpr int kFillRadius = 12; // cells the occlusion fill searches on each side
constexpr float kFillAnchorPx = 4.0f; // the farthest a fill's side may be from an anchored cell
constexpr float kFillWeight = 0.02f;  // a fill's data weight: weak, the regulariser may still move it
// A normals-only cell's raw confidence halves every this many cells from the nearest stereo-measured one.
constexpr float kFillHalvingPx = 4.0f;
// Raw confidence at and above which the outlier test first asks a cell's 8 neighbours (OutlierTest::
// screenAbove); below it every cell is tested in full, as when the test stopped there.
constexpr float kOutlierScreenAbove = 0.3f;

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
//
// A side's height is taken only from a cell within kFillAnchorPx of an anchored one (TileFinisher::
// markUnanchored): on a part without usable texture, lone wrong matches reach the known confidence at
// random heights, and every run between two of them that differ would become a line of fill at the lower
// one (photo-relief's weakly textured plate beside the relief: half of the cells with data were such lines).
// `anchorDistance` (rows offset by `anchorRow0` from f's) gives each cell's distance to the nearest
// anchored one; empty: every known cell may be a side. Nor is a cell that `single` marks (one light's match
// that no second light measured; TileFinisher::markConfirmed) a side, even beside an anchored patch: a
// strong wrong match of one light at the edge of a textureless area would otherwise start TGV millimetres
// off over the whole run, and its iterations do not climb out (docs/reconstruction.md, "Occlusion fill
// and TGV"). The match keeps its own data, and the run it bounds stays unfilled. Empty: no cell is marked.
//
// Reads at most kFillRadius rows away, so a region with that many rows of context beyond the rows
// whose result is kept gives the same answer as the whole map. f0, w0, filled: scratch; upper gets each
// fill's upper side (the higher of the two sides it was made between; NaN where nothing was filled), for
// the outlier test (OutlierTest::wallJumps).
void occlusionFill(cv::Mat &f, cv::Mat &w, cv::Mat &f0, cv::Mat &w0, cv::Mat &filled, cv::Mat &upper, double jump,
                   const Optics &optics, const StreamGrid &grid, double unitMm, const cv::Mat &anchorDistance,
                   int anchorRow0, const cv::Mat &single) {
  constexpr float kKnown = 0.2f; // confidence that counts as measured
  const int rows = f.rows;
  const int cols = f.cols;
  f.copyTo(f0);
  w.copyTo(w0);
  filled.create(rows, cols, CV_8U);
  filled = cv::Scalar(0);
  upper.create(rows, cols, CV_32F);
  upper = cv::Scalar(NAN);
  auto known = [&](int r, int c) { return w0.ptr<float>(r)[c] >= kKnown && std::isfinite(f0.ptr<float>(r)[c]); };
  // Whether a known cell may be a side: near an anchored cell, and not one light's lone match.
  auto side = [&](int r, int c) {
    return (single.empty() || single.ptr<uchar>(r)[c] == 0) &&
           (anchorDistance.empty() || anchorDistance.ptr<float>(r + anchorRow0)[c] <= kFillAnchorPx);
  };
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
      if (c0 == 0 || c1 == cols - 1 || n > kFillRadius || !side(r, c0 - 1) || !side(r, c1 + 1)) continue;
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
        upper.ptr<float>(r)[cc] = std::max(left, right);
      }
    }
  }

  // 2. Remaining holes: the lower side along v or a diagonal.
  auto nearest = [&](int r, int c, int dr, int dc, float &value) {
    for (int k = 1; k <= kFillRadius; ++k) {
      const int rr = r + k * dr;
      const int cc = c + k * dc;
      if (rr < 0 || cc < 0 || rr >= rows || cc >= cols) return false;
      if (known(rr, cc)) {
        value = f0.ptr<float>(rr)[cc];
        return side(rr, cc);
      }
    }
    return false;
  };
  constexpr int kAxes[3][2] = {{1, 0}, {1, 1}, {1, -1}};
  for (int r = 0; r < rows; ++r) {
    for (int c = 0; c < cols; ++c) {
      if (known(r, c) || filled.ptr<uchar>(r)[c]) continue;
      float fill = INFINITY, up = INFINITY;
      for (const auto &a : kAxes) {
        float lo, hi;
        if (nearest(r, c, a[0], a[1], lo) && nearest(r, c, -a[0], -a[1], hi) && std::abs(lo - hi) > jump &&
            std::min(lo, hi) < fill) {
          fill = std::min(lo, hi);
          up = std::max(lo, hi);
        }
      }
      if (std::isfinite(fill)) {
        put(r, c, fill);
        upper.ptr<float>(r)[c] = up;
      }
    }
  }
}

// A pit's floor that only weak matches reach (below the fill's 0.2, so the fill above does not take it as
// a side) hides, beside the wall its rays lean toward, a strip that no view sees: along u the transport
// never changes the view (the fill's model above). There the matcher finds nothing, and TGV would bowl
// the floor up to the rim. So, along u, a cell without data (none, or the outlier test took it) between
// two sides each of whose kSideCells nearest data within kStripReach agree (within `jump` of their median,
// all but one), the sides more than `jump` apart, gets the lower side's height as a fill when it lies
// within |ΔX| = |X·(hf − hu)/(Zc − hf)| of the upper side's nearest datum and the floor's rays lean toward
// that side. Returns the number of cells filled. Reads one row at a time. datum, fills: scratch.
int fillHiddenStrips(cv::Mat &f, cv::Mat &w, cv::Mat &filled, double jump, const Optics &optics, const StreamGrid &grid,
                     double unitMm, const cv::Mat &anchorDistance, int anchorRow0, std::vector<uchar> &datum,
                     std::vector<std::pair<int, float>> &fills) {
  constexpr int kSideCells = 6, kStripReach = 32;
  const double zc = optics.zc();
  const int cols = f.cols;
  int count = 0;
  datum.resize(static_cast<size_t>(cols));
  std::array<float, kSideCells> vals{}, sorted{};
  for (int r = 0; r < f.rows; ++r) {
    float *fr = f.ptr<float>(r), *wr = w.ptr<float>(r);
    uchar *filledRow = filled.ptr<uchar>(r);
    const float *dist = anchorDistance.empty() ? nullptr : anchorDistance.ptr<float>(r + anchorRow0);
    for (int c = 0; c < cols; ++c)
      datum[static_cast<size_t>(c)] = !filledRow[c] && std::isfinite(fr[c]) && wr[c] > 0.0f;
    // The side of (r, c) in direction dir: the median of its kSideCells nearest data and the nearest one's
    // column, when they agree; false otherwise.
    auto sideOf = [&](int c, int dir, float &h, int &nearest) {
      size_t n = 0;
      nearest = -1;
      for (int k = 1; k <= kStripReach && n < vals.size(); ++k) {
        const int cc = c + dir * k;
        if (cc < 0 || cc >= cols) break;
        if (!datum[static_cast<size_t>(cc)]) continue;
        if (nearest < 0) nearest = cc;
        vals[n++] = fr[cc];
      }
      if (n < vals.size()) return false;
      sorted = vals;
      std::sort(sorted.begin(), sorted.end());
      h = 0.5f * (sorted[kSideCells / 2 - 1] + sorted[kSideCells / 2]);
      const auto agree = std::count_if(vals.begin(), vals.end(), [&](float v) { return std::abs(v - h) <= jump; });
      return agree >= kSideCells - 1;
    };
    fills.clear();
    for (int c = 0; c < cols; ++c) {
      if (datum[static_cast<size_t>(c)] || filledRow[c]) continue;
      float hl = 0, hr = 0;
      int nl = -1, nr = -1;
      if (!sideOf(c, -1, hl, nl) || !sideOf(c, +1, hr, nr) || !(std::abs(hl - hr) > jump)) continue;
      const bool upperRight = hr > hl;
      const double hf = std::min(hl, hr) * unitMm, hu = std::max(hl, hr) * unitMm;
      const int cu = upperRight ? nr : nl;
      if (dist && !(dist[cu] <= kFillAnchorPx)) continue; // the wall's top is anchored, as the fill's sides
      const double xWall = grid.xOf(upperRight ? cu - 0.5 : cu + 0.5);
      const double dx = xWall * (hf - hu) / (zc - hf); // the floor ray's motion toward the upper side, mm along X
      if (upperRight ? !(dx > 0) : !(dx < 0)) continue;
      if (std::abs(cu - c) > std::abs(dx) / grid.pitchMm) continue;
      fills.emplace_back(c, std::min(hl, hr));
    }
    for (const auto &[c, h] : fills) {
      fr[c] = h;
      wr[c] = kFillWeight;
      filledRow[c] = 1;
      ++count;
    }
  }
  return count;
}

// The calibrated confidence (FusionParams::calibrationRaw): linear through (0, 0) and the knots, the last
// knot's probability above it; 0 stays 0.
float calibrated(float c, const std::vector<double> &raw, const std::vector<double> &prob) {
  if (raw.empty() || !(c > 0)) return c > 0 ? c : 0.0f;
  const auto it = std::upper_bound(raw.begin(), raw.end(), static_cast<double>(c));
  if (it == raw.end()) return static_cast<float>(prob.back());
  const auto i = static_cast<size_t>(it - raw.begin());
  const double x0 = i ? raw[i - 1] : 0.0, y0 = i ? prob[i - 1] : 0.0;
  return static_cast<float>(y0 + (prob[i] - y0) * (c - x0) / (raw[i] - x0));
}

// Copies band rows [j0, j1) (row j at j mod band.rows) into dst rows 0.. in order, optionally reversed.
void gather(const cv::Mat &band, int64_t j0, int64_t j1, cv::Mat &dst, bool reverse, double scale = 1.0) {
  const int n = static_cast<int>(j1 - j0);
  dst.create(n, band.cols, band.type());
  for (int i = 0; i < n; ++i) {
    const int src = static_cast<int>((j0 + i) % band.rows);
    cv::Mat out = dst.row(reverse ? n - 1 - i : i);
    if (scale == 1.0)
      band.row(src).copyTo(out);
    else
      band.row(src).convertTo(out, CV_32F, scale);
  }
}

} // namespace

TileFinisher::TileFinisher(const FinisherSetup &setup) : setup_(setup) {
  lights_ = static_cast<int>(setup.info.lights.size());
  width_ = setup.grid.width;
  tileSide_ = setup.params.tgv.tileSize;
  regionReach_ = (setup.params.tgvEnabled ? setup.params.tgv.halo : 0) + kFillRadius;
  // A core cell's distance to the nearest measured cell is exact up to the rows gathered around it.
  if (setup.params.tgvEnabled) regionReach_ = std::max(regionReach_, setup.params.fillLimitPx);
  // The same for the nearest anchored cell, read from the lights' planes over their own rows.
  reach_ = std::max(regionReach_, setup.params.anchorLimitPx);
  bandRows_ = tileSide_ + 2 * reach_ + 1;
  for (auto *planes : {&lightH_, &lightC_, &lightT_}) {
    planes->resize(static_cast<size_t>(lights_));
    for (auto &m : *planes) m.create(bandRows_, width_, CV_32F);
  }
  fusedH_.create(bandRows_, width_, CV_32F);
  fusedC_.create(bandRows_, width_, CV_32F);
  normals_ = setup.params.photometric.enabled && lights_ >= 3;
  if (normals_) {
    normalsBand_.create(bandRows_, width_, CV_32FC3);
    normalRelBand_.create(bandRows_, width_, CV_32F);
    rowTex_.resize(static_cast<size_t>(lights_));
  }
}

void TileFinisher::addRow(const GridRow &row, const Sink &sink) {
  if (row.j != rows_) throw std::logic_error(fmt::format("tile finisher: row {} arrived, expected {}", row.j, rows_));
  const int slot = static_cast<int>(rows_ % bandRows_);
  for (int s = 0; s < lights_; ++s) {
    row.lightHeight[static_cast<size_t>(s)].copyTo(lightH_[static_cast<size_t>(s)].row(slot));
    row.lightConf[static_cast<size_t>(s)].copyTo(lightC_[static_cast<size_t>(s)].row(slot));
    row.lightTex[static_cast<size_t>(s)].copyTo(lightT_[static_cast<size_t>(s)].row(slot));
  }
  row.height.copyTo(fusedH_.row(slot));
  row.conf.copyTo(fusedC_.row(slot));
  if (normals_) {
    // Photometric stereo is per cell: one row at a time gives the tiles' normals and the TGV guide alike.
    for (int s = 0; s < lights_; ++s) rowTex_[static_cast<size_t>(s)] = lightT_[static_cast<size_t>(s)].row(slot);
    rowPs_.normals = normalsBand_.row(slot);
    rowPs_.reliability = normalRelBand_.row(slot);
    photometricStereo(rowTex_, setup_.info.lights, setup_.params.photometric.shadowFraction, rowPs_);
  }
  ++rows_;
  // A tile row is final once the rows within its reach after it have arrived.
  while ((nextTileRow_ + 1) * tileSide_ + reach_ <= rows_) solveTileRow(nextTileRow_++, rows_, sink);
}

double TileFinisher::tgvGapMedian() const {
  if (tgvGaps_.empty()) return std::numeric_limits<double>::quiet_NaN();
  std::vector<float> g = tgvGaps_;
  const auto mid = g.begin() + static_cast<std::ptrdiff_t>(g.size() / 2);
  std::nth_element(g.begin(), mid, g.end());
  return *mid;
}

void TileFinisher::finish(const Sink &sink) {
  while (nextTileRow_ * tileSide_ < rows_) solveTileRow(nextTileRow_++, rows_, sink);
}

// A cell is anchored when two lights (one in a one-light scan) measured it, each with raw confidence at
// least kAnchorConfidence, and agree on its height within one height unit, and so do at least 4 of its 8
// neighbours: a measured patch, not a point. The lights see the part through different frames, so two
// that agree are two measurements. Matches on the sensor's noise alone (a part without texture) reach
// such confidences in one light at a time; two of them agree by chance only at scattered cells (in
// pairs at most: neighbouring windows share their noise), never over a patch.
void TileFinisher::markUnanchored(int64_t j0, int64_t j1, double unitMm) {
  constexpr float kAnchorConfidence = 0.1f;
  constexpr int kPatch = 5; // agreeing cells among the 3 x 3 around an anchored one, itself included
  const int need = std::min(2, lights_);
  const auto tol = static_cast<float>(unitMm);
  const int rows = static_cast<int>(j1 - j0);
  agree_.create(rows, width_, CV_8U);
  std::vector<const float *> h(static_cast<size_t>(lights_)), k(static_cast<size_t>(lights_));
  for (int64_t j = j0; j < j1; ++j) {
    const int slot = static_cast<int>(j % bandRows_);
    for (int s = 0; s < lights_; ++s) {
      h[static_cast<size_t>(s)] = lightH_[static_cast<size_t>(s)].ptr<float>(slot);
      k[static_cast<size_t>(s)] = lightC_[static_cast<size_t>(s)].ptr<float>(slot);
    }
    uchar *m = agree_.ptr<uchar>(static_cast<int>(j - j0));
    for (int c = 0; c < width_; ++c) {
      bool agreed = false;
      for (int s = 0; s < lights_ && !agreed; ++s) {
        const float hs = h[static_cast<size_t>(s)][c];
        if (!(k[static_cast<size_t>(s)][c] >= kAnchorConfidence) || !std::isfinite(hs)) continue;
        agreed = need == 1;
        for (int t = s + 1; t < lights_ && !agreed; ++t)
          agreed =
              k[static_cast<size_t>(t)][c] >= kAnchorConfidence && std::abs(h[static_cast<size_t>(t)][c] - hs) <= tol;
      }
      m[c] = agreed ? 1 : 0;
    }
  }
  unanchoredMask_.create(rows, width_, CV_8U);
  for (int r = 0; r < rows; ++r) {
    uchar *m = unanchoredMask_.ptr<uchar>(r);
    const uchar *mid = agree_.ptr<uchar>(r);
    for (int c = 0; c < width_; ++c) {
      int n = 0;
      if (mid[c])
        for (int rr = std::max(r - 1, 0); rr <= std::min(r + 1, rows - 1); ++rr) {
          const uchar *a = agree_.ptr<uchar>(rr);
          for (int cc = std::max(c - 1, 0); cc <= std::min(c + 1, width_ - 1); ++cc) n += a[cc];
        }
      m[c] = n >= kPatch ? 0 : 255;
    }
  }
}

// Confirmed: three lights (all of them in a scan with fewer) agree with a measured cell's fused height
// within the outlier test's 4 σ_ref. The lights see it through different frames, so that many agreeing
// are independent measurements, even weak ones (a dark pit floor); on a weakly textured plate two lights'
// wrong matches agree by chance often enough, three seldom (photo-relief's plate beyond the region: 64.9 %
// wrong at confidence >= 0.5 with two, 28.8 % with three). Read before the occlusion fill (f_, w_: the
// fused data), so that the outlier test can weigh a fill's confirmed neighbours as measured ones.
void TileFinisher::markConfirmed(int64_t lo, double unitMm) {
  const int need = std::min(3, lights_);
  const auto tol = static_cast<float>(4.0 * setup_.sigmaRefMm);
  confirmed_.create(f_.size(), CV_8U);
  single_.create(f_.size(), CV_8U);
  for (int r = 0; r < f_.rows; ++r) {
    const int slot = static_cast<int>((lo + r) % bandRows_);
    const float *f = f_.ptr<float>(r), *w = w_.ptr<float>(r);
    uchar *out = confirmed_.ptr<uchar>(r);
    uchar *single = single_.ptr<uchar>(r);
    for (int c = 0; c < width_; ++c) {
      out[c] = 0;
      single[c] = 0;
      if (!(w[c] > 0.0f) || !std::isfinite(f[c])) continue;
      const auto h = static_cast<float>(f[c] * unitMm);
      int agree = 0;
      for (int s = 0; s < lights_ && agree < need; ++s)
        agree += std::abs(lightH_[static_cast<size_t>(s)].ptr<float>(slot)[c] - h) <= tol;
      out[c] = agree >= need ? 1 : 0;
      single[c] = lights_ >= 2 && agree < 2 ? 1 : 0;
    }
  }
}

// How much each region cell's data counts where TGV starts (TgvGuide::start): fully where it is a fill or
// confirmed, else by its confidence. Lone matches on a weakly textured plate land at random heights, mostly
// at confidences of 1e-4..1e-2; a start that took each at its value began TGV from a surface of their
// bumps, which its iterations do not flatten where no other datum is (up to +0.4 mm over the flat plate,
// under normals that said flat). Read after the fills and the outlier test (filled_, w_); a fill leaves
// the fused heights of the cells it does not fill, so confirmed_ still holds for those.
void TileFinisher::markStartCertainty() {
  start_.create(f_.size(), CV_32F);
  for (int r = 0; r < f_.rows; ++r) {
    const float *f = f_.ptr<float>(r), *w = w_.ptr<float>(r);
    const uchar *filled = filled_.ptr<uchar>(r), *confirmed = confirmed_.ptr<uchar>(r);
    float *out = start_.ptr<float>(r);
    for (int c = 0; c < width_; ++c) {
      if (!(w[c] > 0.0f) || !std::isfinite(f[c]))
        out[c] = 0.0f;
      else
        out[c] = filled[c] || !(w[c] < 1.0f) || confirmed[c] ? 1.0f : w[c];
    }
  }
}

void TileFinisher::solveTileRow(int64_t tileRow, int64_t rowsAvailable, const Sink &sink) {
  const ReconParams &params = setup_.params;
  const StreamGrid &grid = setup_.grid;
  const double unit = setup_.heightUnitMm;
  const bool flip = grid.direction > 0; // rows leave in decreasing Y: tiles store increasing Y
  const int64_t a = tileRow * tileSide_;
  const int64_t b = std::min<int64_t>(a + tileSide_, rowsAvailable);
  const int64_t lo = std::max<int64_t>(0, a - regionReach_);
  const int64_t hi = std::min<int64_t>(rowsAvailable, b + regionReach_);
  const int coreRows = static_cast<int>(b - a);
  const int coreOff = static_cast<int>(a - lo);

  // Region planes in j order (finalisation order); flipped into Y order only for the output.
  gather(fusedH_, lo, hi, f_, false, 1.0 / unit);
  gather(fusedC_, lo, hi, w_, false);
  const bool limitFill = params.tgvEnabled && params.fillLimitPx > 0;
  const bool guided = params.tgvEnabled && normals_ && params.tgv.normalWeight > 0.0f;
  if (limitFill) {
    // Distance of every region cell to the nearest measured one (0 there), before the occlusion fill
    // adds its data; infinite-like (larger than any limit) in a region without a measured cell.
    unmeasured_.create(f_.size(), CV_8U);
    for (int r = 0; r < f_.rows; ++r) {
      const float *fr = f_.ptr<float>(r);
      uchar *m = unmeasured_.ptr<uchar>(r);
      for (int c = 0; c < f_.cols; ++c) m[c] = std::isfinite(fr[c]) ? 0 : 255;
    }
    cv::distanceTransform(unmeasured_, distance_, cv::DIST_L2, cv::DIST_MASK_PRECISE);
  }
  const int anchorLimit = params.anchorLimitPx;
  int anchorOff = 0; // anchorDistance_ row of core row 0
  if (anchorLimit > 0 || params.tgvEnabled) {
    // Over the anchor limit's rows and the TGV region's (the occlusion fill's sides), whichever reach farther.
    const int reach = std::max(anchorLimit, params.tgvEnabled ? regionReach_ : 0);
    const int64_t alo = std::max<int64_t>(0, a - reach);
    const int64_t ahi = std::min<int64_t>(rowsAvailable, b + reach);
    anchorOff = static_cast<int>(a - alo);
    markUnanchored(alo, ahi, unit);
    cv::distanceTransform(unanchoredMask_, anchorDistance_, cv::DIST_L2, cv::DIST_MASK_PRECISE);
  }
  if (params.tgvEnabled) {
    const double jump = 4.0 * setup_.sigmaRefMm / unit;
    markConfirmed(lo, unit);
    occlusionFill(f_, w_, f0_, w0_, filled_, fillUpper_, jump, setup_.info.optics, grid, unit, anchorDistance_,
                  anchorOff - coreOff, single_);
    if (guided) {
      // The normals of the region as slopes in height units per cell. Weak matches and occlusion fills
      // that they and the neighbours contradict lose their data (w_); the guide takes the weights that
      // remain (f0_: the data before the fill).
      gather(normalsBand_, lo, hi, nRegion_, false);
      gather(normalRelBand_, lo, hi, relRegion_, false);
      const auto scale = static_cast<float>(grid.pitchMm / unit);
      normalSlopes(nRegion_, relRegion_, scale, -static_cast<float>(grid.direction) * scale, slopeX_, slopeY_);
      if (params.normalOutlierRadiusPx > 0) {
        OutlierTest test;
        test.radius = params.normalOutlierRadiusPx;
        test.threshold = static_cast<float>(jump);
        // Every measured cell is tested, whatever its confidence: on a smooth photographic area one light's
        // lone wrong match can reach raw 0.3–0.6 (no other sample there disagrees with it), and TGV's
        // quadratic data term keeps it as a spike of 1–2 mm. Its own side of a true step supports a
        // strong match beside a wall, so those stand (docs/reconstruction.md, "Outliers"). Above the old
        // bound, only cells their 8 neighbours disagree with are tested in full (the rest stand anyway).
        test.maxWeight = std::numeric_limits<float>::infinity();
        test.screenAbove = kOutlierScreenAbove;
        outliers_ += rejectOutliers(f_, w_, filled_, confirmed_, fillUpper_, slopeX_, slopeY_, test,
                                    cv::Range(coreOff, coreOff + coreRows), outlierScratch_, single_);
      }
      buildNormalGuide(slopeX_, slopeY_, relRegion_, f0_, w_, guide_);
    }
    // After the outlier test, so that a floor's weak data the test kept are a side and wrong ones are not.
    fillHiddenStrips(f_, w_, filled_, jump, setup_.info.optics, grid, unit, anchorDistance_, anchorOff - coreOff,
                     stripDatum_, stripFills_);
    markStartCertainty();
    solved_.create(coreRows, width_, CV_32F);
    // The tiles of the row are independent solves of the same planes, each into its own columns of
    // solved_: this thread and, through the fork, a helper take the next unsolved tile until none is left.
    // Their stats are summed in tile order afterwards, and a solver keeps no state from one tile to the
    // next, so nothing depends on who solved what.
    const int tiles = (width_ + tileSide_ - 1) / tileSide_;
    tileStats_.assign(static_cast<size_t>(tiles), TgvStats{});
    TgvGuide guide = guided ? guide_ : TgvGuide{};
    guide.start = start_;
    std::atomic<int> next{0};
    const auto solveTiles = [&](TgvBackend &solver) {
      int solvedHere = 0;
      for (int k = next.fetch_add(1, std::memory_order_relaxed); k < tiles;
           k = next.fetch_add(1, std::memory_order_relaxed), ++solvedHere) {
        const int x = k * tileSide_;
        const cv::Rect core(x, coreOff, std::min(tileSide_, width_ - x), coreRows);
        cv::Mat dst = solved_(cv::Rect(x, 0, core.width, coreRows));
        tileStats_[static_cast<size_t>(k)] = solver.solveTile(f_, w_, guide, core, params.tgv, dst);
      }
      return solvedHere;
    };
    if (fork_ && tiles > 1) {
      if (!tgvHelper_) tgvHelper_ = makeTgvBackend("cpu");
      int byHelper = 0;
      fork_->run([&] { solveTiles(*tgv_); }, [&] { byHelper = solveTiles(*tgvHelper_); });
      helped_ += byHelper; // 0 when this thread ran the posted job itself, after its own
    } else {
      solveTiles(*tgv_);
    }
    for (const TgvStats &st : tileStats_) {
      tgvIterations_ += st.iterations;
      ++tgvSolves_;
      if (params.tgv.tolerance > 0.0f && st.iterations > 0) tgvGaps_.push_back(st.gap);
    }
  }

  for (int x = 0, col = 0; x < width_; x += tileSide_, ++col) {
    const int cols = std::min(tileSide_, width_ - x);
    Tile &t = tile_;
    t.tileRow = tileRow;
    t.tileCol = col;
    t.grid = grid.gridOf(a, coreRows, x, cols);
    t.height.create(coreRows, cols, CV_32F);
    t.confidence.create(coreRows, cols, CV_32F);
    cv::Mat &texF = tileTexMean_;
    texF.create(coreRows, cols, CV_32F);
    t.lightHeight.resize(static_cast<size_t>(lights_));
    t.lightConf.resize(static_cast<size_t>(lights_));
    std::vector<cv::Mat> &textures = tileTex_;
    textures.resize(static_cast<size_t>(lights_));
    for (int s = 0; s < lights_; ++s) {
      const auto si = static_cast<size_t>(s);
      gather(lightH_[si].colRange(x, x + cols), a, b, t.lightHeight[si], flip);
      gather(lightC_[si].colRange(x, x + cols), a, b, t.lightConf[si], flip);
      gather(lightT_[si].colRange(x, x + cols), a, b, textures[si], flip);
    }
    const double sref2 = setup_.sigmaRefMm * setup_.sigmaRefMm;
    for (int i = 0; i < coreRows; ++i) {
      const int out = flip ? coreRows - 1 - i : i; // output row (increasing Y)
      const int64_t j = a + i;
      const float *fh = fusedH_.ptr<float>(static_cast<int>(j % bandRows_)) + x;
      const float *fc = fusedC_.ptr<float>(static_cast<int>(j % bandRows_)) + x;
      float *ho = t.height.ptr<float>(out);
      float *co = t.confidence.ptr<float>(out);
      const float *ad = anchorLimit > 0 ? anchorDistance_.ptr<float>(anchorOff + i) + x : nullptr;
      if (params.tgvEnabled) {
        const float *u = solved_.ptr<float>(i) + x;
        const float *dist = limitFill ? distance_.ptr<float>(coreOff + i) + x : nullptr;
        const auto limit = static_cast<float>(params.fillLimitPx);
        for (int c = 0; c < cols; ++c) {
          const bool beyondFill = dist && dist[c] > limit;
          if (beyondFill || (ad && ad[c] > static_cast<float>(anchorLimit))) {
            unanchored_ += !beyondFill; // a height the anchor limit alone takes away
            ho[c] = NAN;
            co[c] = 0.0f;
            continue;
          }
          ho[c] = static_cast<float>(u[c] * unit);
          const float shaped = guided ? guide_.weight.ptr<float>(coreOff + i)[x + c] : 0.0f;
          if (shaped > 0.0f && !std::isfinite(fh[c])) ++normalsOnly_;
          float k = fc[c];
          if (std::isfinite(fh[c])) {
            const double d = ho[c] - fh[c];
            k = static_cast<float>(k * std::exp(-0.5 * d * d / (4.0 * sref2)));
          }
          // Where the lights shaped the height and stereo says (next to) nothing, the cell's raw
          // confidence is the normals' own, in a band below every stereo one: what measured it.
          // The farther from a stereo-measured cell (the fill limit's distance), the more the height is
          // the normals' integral alone, whose error grows with the path and which cannot see a step
          // behind an unseen wall: halved every kFillHalvingPx cells, so the calibration tells a short
          // bridge from a deep pit's floor.
          const float far = dist ? std::exp2(-dist[c] / kFillHalvingPx) : 1.0f;
          co[c] = std::max(k, static_cast<float>(params.normalsOnlyConfidence) * shaped * far);
        }
      } else {
        std::copy(fh, fh + cols, ho);
        std::copy(fc, fc + cols, co);
      }
      if (ad && !params.tgvEnabled) {
        for (int c = 0; c < cols; ++c) {
          if (!(ad[c] > static_cast<float>(anchorLimit))) continue;
          unanchored_ += std::isfinite(ho[c]);
          ho[c] = NAN;
          co[c] = 0.0f;
        }
      }
      const auto &raw = params.fusion.calibrationRaw, &prob = params.fusion.calibrationProbability;
      for (int c = 0; c < cols; ++c) co[c] = calibrated(co[c], raw, prob);
      // Texture: mean of the lights' registered textures (the all-in-focus image of the object).
      float *tf = texF.ptr<float>(out);
      for (int c = 0; c < cols; ++c) {
        double sum = 0;
        int n = 0;
        for (const auto &tex : textures) {
          const float v = tex.ptr<float>(out)[c];
          if (std::isfinite(v)) {
            sum += v;
            ++n;
          }
        }
        tf[c] = n ? static_cast<float>(sum / n) : 0.0f;
      }
    }
    texF.convertTo(t.texture, CV_8U, 255.0);
    if (normals_)
      gather(normalsBand_.colRange(x, x + cols), a, b, t.normals, flip);
    else
      t.normals.release();
    sink(t);
    ++tiles_;
  }
}

} // namespace ici
