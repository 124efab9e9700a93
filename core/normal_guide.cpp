#include "core/normal_guide.h"

#include <algorithm>
#include <cmath>
#include <limits>
#include <stdexcept>

namespace ici {

namespace {
constexpr float kMinNz = 0.5f;

// The height neighbour (rr, cc) predicts for cell (r, c): its own plus the slopes integrated between them
// (trapezoid along the straight line). fj, xj, yj: the neighbour's row of f, sx, sy; sxi, syi: the cell's slopes.
inline float slopePrediction(const float *fj, const float *xj, const float *yj, int rr, int cc, int r, int c, float sxi,
                             float syi) {
  return fj[cc] + 0.5f * ((c - cc) * (sxi + xj[cc]) + (r - rr) * (syi + yj[cc]));
}

// Whether at least half (and at least 4) of the 8 neighbours of (r, c) that have a height, a weight and a
// slope predict f(r, c) within threshold, the slopes integrated as in the full test.
bool locallyAgreed(const cv::Mat &f, const cv::Mat &w, const cv::Mat &sx, const cv::Mat &sy, int r, int c,
                   float threshold) {
  const float fi = f.ptr<float>(r)[c], sxi = sx.ptr<float>(r)[c], syi = sy.ptr<float>(r)[c];
  int n = 0, agree = 0;
  for (int rr = std::max(r - 1, 0); rr <= std::min(r + 1, f.rows - 1); ++rr) {
    const float *fj = f.ptr<float>(rr), *wj = w.ptr<float>(rr), *xj = sx.ptr<float>(rr), *yj = sy.ptr<float>(rr);
    for (int cc = std::max(c - 1, 0); cc <= std::min(c + 1, f.cols - 1); ++cc) {
      if ((rr == r && cc == c) || !std::isfinite(fj[cc]) || !(wj[cc] > 0.0f) || !std::isfinite(xj[cc])) continue;
      const float pred = slopePrediction(fj, xj, yj, rr, cc, r, c, sxi, syi);
      ++n;
      agree += std::abs(fi - pred) <= threshold;
    }
  }
  return n >= 4 && 2 * agree >= n;
}
} // namespace

void normalSlopes(const cv::Mat &normals, const cv::Mat &reliability, float scaleX, float scaleY, cv::Mat &sx,
                  cv::Mat &sy) {
  if (normals.type() != CV_32FC3 || reliability.type() != CV_32FC1 || normals.size() != reliability.size())
    throw std::invalid_argument("normalSlopes: normals must be CV_32FC3 and reliability CV_32FC1 of one size");
  sx.create(normals.size(), CV_32F);
  sy.create(normals.size(), CV_32F);
  const float nan = std::numeric_limits<float>::quiet_NaN();
  for (int r = 0; r < normals.rows; ++r) {
    const cv::Vec3f *n = normals.ptr<cv::Vec3f>(r);
    const float *rel = reliability.ptr<float>(r);
    float *x = sx.ptr<float>(r), *y = sy.ptr<float>(r);
    for (int c = 0; c < normals.cols; ++c) {
      const bool ok = n[c][2] >= kMinNz && rel[c] > 0.0f; // false for NaN too
      x[c] = ok ? -n[c][0] / n[c][2] * scaleX : nan;
      y[c] = ok ? -n[c][1] / n[c][2] * scaleY : nan;
    }
  }
}

int rejectOutliers(const cv::Mat &f, cv::Mat &w, const cv::Mat &keep, const cv::Mat &confirmed,
                   const cv::Mat &fillUpper, const cv::Mat &sx, const cv::Mat &sy, const OutlierTest &test,
                   cv::Range counted, std::vector<std::pair<float, float>> &scratch, const cv::Mat &single) {
  const int rows = f.rows, cols = f.cols, rad = test.radius;
  // Neighbours on a lattice of about 11 × 11 whatever the radius: the vote is a statistic of the
  // neighbourhood, and every cell of a 33 × 33 window made the test a third of ici-recon's time.
  const int step = std::max(1, rad / 5);
  // Decide on the unmodified weights, then apply: the result does not depend on the scan order.
  std::vector<cv::Point> rejected;
  for (int r = 0; r < rows; ++r) {
    const float *fr = f.ptr<float>(r), *wr = w.ptr<float>(r);
    const uchar *kr = keep.empty() ? nullptr : keep.ptr<uchar>(r);
    for (int c = 0; c < cols; ++c) {
      if (!std::isfinite(fr[c]) || !(wr[c] > 0.0f) || !(wr[c] < test.maxWeight)) continue;
      const bool fill = kr && kr[c];
      const float sxi = sx.ptr<float>(r)[c], syi = sy.ptr<float>(r)[c];
      if (!std::isfinite(sxi)) continue;
      if (wr[c] >= test.screenAbove && locallyAgreed(f, w, sx, sy, r, c, test.threshold)) continue;
      scratch.clear();
      double total = 0;
      for (int rr = r - rad; rr <= r + rad; rr += step) {
        if (rr < 0 || rr >= rows) continue;
        const float *fj = f.ptr<float>(rr), *wj = w.ptr<float>(rr), *xj = sx.ptr<float>(rr), *yj = sy.ptr<float>(rr);
        const uchar *kj = kr ? keep.ptr<uchar>(rr) : nullptr;
        const uchar *cj = fill && !confirmed.empty() ? confirmed.ptr<uchar>(rr) : nullptr;
        for (int cc = c - rad; cc <= c + rad; cc += step) {
          if (cc < 0 || cc >= cols) continue;
          if ((rr == r && cc == c) || !std::isfinite(fj[cc]) || !(wj[cc] > 0.0f) || !std::isfinite(xj[cc])) continue;
          if (fill && kj[cc]) continue; // a fill is judged by measured cells only
          const float wt = cj && cj[cc] ? std::max(wj[cc], test.confirmedWeight) : wj[cc];
          scratch.emplace_back(slopePrediction(fj, xj, yj, rr, cc, r, c, sxi, syi), wt);
          total += wt;
        }
      }
      if (scratch.size() < 4) continue;
      // A match of one light alone is judged by the number of neighbours that predict it, whatever
      // their weight and its own: a wrong match that looked distinctive outweighs the weak matches
      // around it, or a few other wrong ones near its height carry a weighted share of the vote.
      if (!fill && !single.empty() && single.ptr<uchar>(r)[c] != 0 &&
          static_cast<int>(scratch.size()) >= test.minSingleVoters) {
        size_t count = 0;
        for (const auto &[pred, weight] : scratch) count += std::abs(fr[c] - pred) <= test.threshold;
        if (static_cast<float>(count) < test.maxSingleSupport * static_cast<float>(scratch.size())) {
          rejected.emplace_back(c, r);
          continue;
        }
      }
      // A lone cell, or neighbours no stronger than itself, cannot outvote it.
      if (!(total > 2.0 * wr[c])) continue;
      if (!fill) {
        // Support: the weight of the neighbours whose prediction agrees with the cell. Beside a true step
        // (a wall, a trench) the cells on its own side support it; a wrong match has next to none.
        double support = 0;
        size_t count = 0;
        for (const auto &[pred, weight] : scratch)
          if (std::abs(fr[c] - pred) <= test.threshold) {
            support += weight;
            ++count;
          }
        if (support < test.minSupport * total &&
            static_cast<float>(count) < test.minCountSupport * static_cast<float>(scratch.size()))
          rejected.emplace_back(c, r);
        continue;
      }
      // An occlusion fill (one side's height across a hole between sides that differ) is wrong where
      // the normals bridge the hole smoothly: the neighbours on all sides then agree on one height
      // (their weighted median holds a consensus) and the fill is not it. Across a true step they don't.
      std::sort(scratch.begin(), scratch.end());
      double acc = 0;
      float median = scratch.back().first;
      for (const auto &[pred, weight] : scratch)
        if ((acc += weight) >= 0.5 * total) {
          median = pred;
          break;
        }
      double agree = 0;
      for (const auto &[pred, weight] : scratch)
        if (std::abs(pred - median) <= test.threshold) agree += weight;
      // ... unless the consensus is the upper side's own height far above the fill: a deep wall's rim.
      if (!fillUpper.empty()) {
        const float up = fillUpper.ptr<float>(r)[c];
        if (std::isfinite(up) && std::abs(up - median) <= test.threshold &&
            up - fr[c] > test.wallJumps * test.threshold)
          continue;
      }
      if (agree >= test.consensus * total && std::abs(fr[c] - median) > test.threshold) rejected.emplace_back(c, r);
    }
  }
  int n = 0;
  for (const cv::Point &p : rejected) {
    w.ptr<float>(p.y)[p.x] = 0.0f;
    n += p.y >= counted.start && p.y < counted.end;
  }
  return n;
}

void buildNormalGuide(const cv::Mat &sx, const cv::Mat &sy, const cv::Mat &reliability, const cv::Mat &f,
                      const cv::Mat &w, TgvGuide &guide) {
  const int rows = sx.rows, cols = sx.cols;
  for (cv::Mat *m : {&guide.gx, &guide.gy, &guide.weight}) m->create(rows, cols, CV_32F);
  for (int r = 0; r < rows; ++r) {
    const int rn = std::min(r + 1, rows - 1);
    const float *x = sx.ptr<float>(r), *y = sy.ptr<float>(r), *yd = sy.ptr<float>(rn);
    const float *rel = reliability.ptr<float>(r), *reld = reliability.ptr<float>(rn);
    const float *fr = f.ptr<float>(r), *wr = w.ptr<float>(r);
    float *gx = guide.gx.ptr<float>(r), *gy = guide.gy.ptr<float>(r), *gw = guide.weight.ptr<float>(r);
    for (int c = 0; c < cols; ++c) {
      const int cn = std::min(c + 1, cols - 1);
      if (!std::isfinite(x[c]) || !std::isfinite(x[cn]) || !std::isfinite(yd[c])) {
        gx[c] = gy[c] = gw[c] = 0.0f;
        continue;
      }
      gx[c] = 0.5f * (x[c] + x[cn]);
      gy[c] = 0.5f * (y[c] + yd[c]);
      const float measured = std::isfinite(fr[c]) ? std::clamp(wr[c], 0.0f, 1.0f) : 0.0f;
      gw[c] = std::min({rel[c], rel[cn], reld[c]}) * (1.0f - measured);
    }
  }
}

} // namespace ici
