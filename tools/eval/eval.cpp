#include "tools/eval/eval.h"

#include <algorithm>
#include <cmath>
#include <stdexcept>

#include <opencv2/imgproc.hpp>

#include "core/io/result_io.h"

namespace ici::eval {

namespace {

constexpr double kEps = 1e-9;

double median(std::vector<double> v) {
  if (v.empty())
    return NAN;
  const size_t mid = v.size() / 2;
  std::nth_element(v.begin(), v.begin() + static_cast<std::ptrdiff_t>(mid), v.end());
  double m = v[mid];
  if (v.size() % 2 == 0) {
    const double lower = *std::max_element(v.begin(), v.begin() + static_cast<std::ptrdiff_t>(mid));
    m = 0.5 * (m + lower);
  }
  return m;
}

// Inside the evaluation region's bounds (with kEps of slack, so a cell centre on the border counts).
bool inRegion(const Region &r, double x, double y) {
  return x >= r.xMinMm - kEps && x <= r.xMaxMm + kEps && y >= r.yMinMm - kEps && y <= r.yMaxMm + kEps;
}

bool inRect(const RectMm &r, double x, double y) {
  return x >= std::min(r[0], r[2]) && x <= std::max(r[0], r[2]) && y >= std::min(r[1], r[3]) &&
         y <= std::max(r[1], r[3]);
}

// Copies src (on srcGrid) onto `lattice`, which shares srcGrid's pitch and phase; `fill` elsewhere.
cv::Mat onLattice(const cv::Mat &src, const Grid &srcGrid, const Grid &lattice, const cv::Scalar &fill) {
  if (src.empty())
    return {};
  cv::Mat dst(lattice.height, lattice.width, src.type(), fill);
  const int dj = static_cast<int>(std::lround(srcGrid.colOf(lattice.x0Mm))); // lattice col 0 in src cols
  const int di = static_cast<int>(std::lround(srcGrid.rowOf(lattice.y0Mm)));
  const cv::Rect srcRect(0, 0, src.cols, src.rows);
  const cv::Rect want(dj, di, lattice.width, lattice.height);
  const cv::Rect both = srcRect & want;
  if (both.area() > 0)
    src(both).copyTo(dst(both - cv::Point(dj, di)));
  return dst;
}

void requireSameLattice(const Grid &a, const Grid &b) {
  // The region lattice is the result grid's lattice by construction; this guards the assumption.
  const double dj = a.colOf(b.x0Mm), di = a.rowOf(b.y0Mm);
  if (std::abs(a.pitchMm - b.pitchMm) > 1e-9 * a.pitchMm || std::abs(dj - std::round(dj)) > 1e-6 ||
      std::abs(di - std::round(di)) > 1e-6)
    throw std::logic_error("onLattice: grids do not share a lattice");
}

} // namespace

double defaultToleranceMm(const ScanInfo &info) {
  if (info.optics.telecentric())
    throw std::runtime_error("telecentric optics: no parallax, so no height tolerance from disparity");
  return std::abs(info.optics.heightFromDisparity(0.25, info.sensor.height / 3.0));
}

Region evalRegion(const ScanInfo &info, const std::vector<FrameRecord> &frames, const Grid &resultGrid,
                  const std::vector<TruthStep> &steps) {
  if (frames.empty())
    throw std::runtime_error("scan has no frames");
  if (!(resultGrid.pitchMm > 0.0))
    throw std::runtime_error("result grid pitch must be > 0");
  const Optics &o = info.optics;
  const double w = info.sensor.width, h = info.sensor.height;
  Region r;
  const double xa = o.objectFromPixel(w / 3.0, o.v0, 0.0, 0.0).x;
  const double xb = o.objectFromPixel(2.0 * w / 3.0, o.v0, 0.0, 0.0).x;
  r.xMinMm = std::min(xa, xb);
  r.xMaxMm = std::max(xa, xb);
  double tMin = frames.front().transportMm, tMax = tMin;
  for (const auto &f : frames) {
    tMin = std::min(tMin, f.transportMm);
    tMax = std::max(tMax, f.transportMm);
  }
  // Object Y sits at row v0 + (Y + T)/p (h = 0). A point crosses the whole middle third of the rows
  // iff it is at or above row H/3 at some time and at or below row 2H/3 at another.
  const double yTop = o.objectFromPixel(o.u0, h / 3.0, 0.0, 0.0).y;          // Y at row H/3, T = 0
  const double yBottom = o.objectFromPixel(o.u0, 2.0 * h / 3.0, 0.0, 0.0).y; // Y at row 2H/3, T = 0
  r.yMinMm = yBottom - tMax;
  r.yMaxMm = yTop - tMin;
  if (!(r.yMaxMm >= r.yMinMm))
    throw std::runtime_error("scan too short: transport spans " + std::to_string(tMax - tMin) +
                             " mm, less than the middle third of the field of view (" + std::to_string(yBottom - yTop) +
                             " mm); no object point crosses it");

  double x0 = r.xMinMm, x1 = r.xMaxMm, y0 = r.yMinMm, y1 = r.yMaxMm;
  for (const auto &s : steps) {
    std::vector<RectMm> rects = s.referenceMm;
    rects.push_back(s.floorMm);
    for (const auto &q : rects) {
      x0 = std::min({x0, q[0], q[2]});
      x1 = std::max({x1, q[0], q[2]});
      y0 = std::min({y0, q[1], q[3]});
      y1 = std::max({y1, q[1], q[3]});
    }
  }
  const Grid &g = resultGrid;
  const long long j0 = static_cast<long long>(std::ceil(g.colOf(x0) - kEps));
  const long long j1 = static_cast<long long>(std::floor(g.colOf(x1) + kEps));
  const long long i0 = static_cast<long long>(std::ceil(g.rowOf(y0) - kEps));
  const long long i1 = static_cast<long long>(std::floor(g.rowOf(y1) + kEps));
  if (j1 < j0 || i1 < i0)
    throw std::runtime_error("evaluation region holds no pixel of the result grid");
  if (j1 - j0 + 1 > kMaxGridSide || i1 - i0 + 1 > kMaxGridSide)
    throw std::runtime_error("evaluation region too large for the result grid's pitch");
  r.lattice = {g.xOf(static_cast<double>(j0)), g.yOf(static_cast<double>(i0)), g.pitchMm, static_cast<int>(j1 - j0 + 1),
               static_cast<int>(i1 - i0 + 1)};
  r.mask = cv::Mat(r.lattice.height, r.lattice.width, CV_8UC1, cv::Scalar(0));
  for (int i = 0; i < r.lattice.height; ++i) {
    const double y = r.lattice.yOf(i);
    for (int j = 0; j < r.lattice.width; ++j) {
      const double x = r.lattice.xOf(j);
      if (inRegion(r, x, y))
        r.mask.at<uchar>(i, j) = 255;
    }
  }
  r.pixels = cv::countNonZero(r.mask);
  return r;
}

void markHidden(Region &region, const ScanInfo &info, const std::vector<FrameRecord> &frames, const Truth &truth,
                const cv::Mat &truthL) {
  CV_Assert(truthL.type() == CV_32FC1 && truthL.size() == region.mask.size());
  region.hidden = cv::Mat::zeros(region.mask.size(), CV_8UC1);
  region.hiddenPixels = 0;
  const Optics &o = info.optics;
  if (o.telecentric() || frames.empty() || truth.height.empty())
    return;
  const double zc = o.zc();
  const Grid &tg = truth.grid;
  const double q = tg.pitchMm;
  double hTop = -INFINITY;
  for (int i = 0; i < truth.height.rows; ++i)
    for (int j = 0; j < truth.height.cols; ++j)
      if (const float v = truth.height.at<float>(i, j); std::isfinite(v))
        hTop = std::max(hTop, static_cast<double>(v));
  double tMin = frames.front().transportMm, tMax = tMin;
  for (const auto &f : frames) {
    tMin = std::min(tMin, f.transportMm);
    tMax = std::max(tMax, f.transportMm);
  }
  // Truth height at (X, Y): the nearest sample, so a step in the truth raster stays a wall halfway
  // between its samples (a bilinear ramp would let grazing rays slip through it). NaN outside.
  auto surface = [&](double x, double y) -> double {
    const long j = std::lround(tg.colOf(x)), i = std::lround(tg.rowOf(y));
    if (j < 0 || i < 0 || j >= truth.height.cols || i >= truth.height.rows)
      return NAN;
    return truth.height.at<float>(static_cast<int>(i), static_cast<int>(j));
  };
  // Occluding means rising clearly above the ray: a twentieth of a truth pixel in height, so the
  // interpolated surface next to the start point never hides it from itself.
  const double eps = 0.05 * q;
  const double h = info.sensor.height;
  // Whether the ray from (x, y, h0) to the camera at transport t clears the surface.
  auto seenAt = [&](double x, double y, double h0, double t) {
    if (!(hTop > h0 + eps))
      return true;
    const double k = 1.0 / (zc - h0);
    const double reach = std::hypot(x, y + t) * std::abs((hTop - h0) * k); // lateral travel up to hTop
    const int n = static_cast<int>(std::ceil(reach / (0.1 * q)));
    double below = h0; // the ray's height at the previous step: where it entered the cell it is in now
    for (int s = 1; s <= n; ++s) {
      const double hh = h0 + (hTop - h0) * s / n;
      const double f = (zc - hh) * k;
      const double surf = surface(x * f, (y + t) * f - t);
      if (reach * s / n >= 0.75 * q && std::isfinite(surf) && surf > below + eps)
        return false;
      below = hh;
    }
    return true;
  };
  for (int i = 0; i < region.lattice.height; ++i) {
    const double y = region.lattice.yOf(i);
    for (int j = 0; j < region.lattice.width; ++j) {
      const float h0 = truthL.at<float>(i, j);
      if (!region.mask.at<uchar>(i, j) || !std::isfinite(h0))
        continue;
      const double x = region.lattice.xOf(j);
      bool seen = false, anyView = false;
      for (int k = 0; k < kHiddenViews && !seen; ++k) {
        const double row = h / 3.0 + (h / 3.0) * k / (kHiddenViews - 1);
        const double t = (row - o.v0) * o.pixelPitchMm / o.scale(h0) - y; // the transport that images it there
        if (t < tMin || t > tMax)
          continue;
        anyView = true;
        seen = seenAt(x, y, h0, t);
      }
      if (anyView && !seen) {
        region.hidden.at<uchar>(i, j) = 255;
        ++region.hiddenPixels;
      }
    }
  }
}

cv::Mat resampleBilinear(const cv::Mat &src, const Grid &srcGrid, const Grid &dstGrid) {
  CV_Assert(src.type() == CV_32FC1);
  cv::Mat dst(dstGrid.height, dstGrid.width, CV_32FC1, cv::Scalar(NAN));
  auto axis = [](double c, int n, int &c0, double &f) {
    // Snap to the sample so an exact lattice match never picks up a zero-weight NaN neighbour.
    if (c < -1e-6 || c > n - 1 + 1e-6)
      return false;
    c0 = static_cast<int>(std::floor(c + 1e-6));
    f = c - c0;
    if (std::abs(f) < 1e-6)
      f = 0.0;
    if (c0 >= n - 1) {
      c0 = n - 1;
      f = 0.0;
    }
    return true;
  };
  for (int i = 0; i < dstGrid.height; ++i) {
    int r0 = 0;
    double fr = 0.0;
    if (!axis(srcGrid.rowOf(dstGrid.yOf(i)), src.rows, r0, fr))
      continue;
    float *out = dst.ptr<float>(i);
    for (int j = 0; j < dstGrid.width; ++j) {
      int c0 = 0;
      double fc = 0.0;
      if (!axis(srcGrid.colOf(dstGrid.xOf(j)), src.cols, c0, fc))
        continue;
      double acc = 0.0;
      bool ok = true;
      for (int a = 0; a < 2 && ok; ++a) {
        const double wr = a ? fr : 1.0 - fr;
        if (wr == 0.0)
          continue;
        for (int b = 0; b < 2 && ok; ++b) {
          const double wc = b ? fc : 1.0 - fc;
          if (wc == 0.0)
            continue;
          const float v = src.at<float>(r0 + a, c0 + b);
          if (!std::isfinite(v))
            ok = false;
          acc += wr * wc * v;
        }
      }
      if (ok)
        out[j] = static_cast<float>(acc);
    }
  }
  return dst;
}

cv::Mat normalsFromHeight(const cv::Mat &heightMm, double pitchMm) {
  CV_Assert(heightMm.type() == CV_32FC1);
  cv::Mat n(heightMm.size(), CV_32FC3, cv::Scalar::all(NAN));
  const int H = heightMm.rows, W = heightMm.cols;
  auto at = [&](int i, int j) { return static_cast<double>(heightMm.at<float>(i, j)); };
  for (int i = 0; i < H; ++i) {
    for (int j = 0; j < W; ++j) {
      if (W < 2 || H < 2)
        continue;
      const int jl = std::max(j - 1, 0), jr = std::min(j + 1, W - 1);
      const int iu = std::max(i - 1, 0), id = std::min(i + 1, H - 1);
      const double gx = (at(i, jr) - at(i, jl)) / ((jr - jl) * pitchMm);
      const double gy = (at(id, j) - at(iu, j)) / ((id - iu) * pitchMm);
      if (!std::isfinite(gx) || !std::isfinite(gy))
        continue;
      const double len = std::sqrt(gx * gx + gy * gy + 1.0);
      n.at<cv::Vec3f>(i, j) =
          cv::Vec3f(static_cast<float>(-gx / len), static_cast<float>(-gy / len), static_cast<float>(1.0 / len));
    }
  }
  return n;
}

Reliability reliabilityOf(const std::vector<std::pair<float, bool>> &cells) {
  Reliability r;
  std::array<double, kReliabilityBins> sumConf{}, within{};
  for (const auto &[conf, ok] : cells) {
    const double c = std::isfinite(conf) ? std::clamp(static_cast<double>(conf), 0.0, 1.0) : 0.0;
    const int b = std::min(kReliabilityBins - 1, static_cast<int>(c * kReliabilityBins));
    ++r.bins[b].cells;
    sumConf[b] += c;
    within[b] += ok;
  }
  r.cells = static_cast<int>(cells.size());
  if (r.cells == 0) return r;
  r.ece = 0.0;
  for (int b = 0; b < kReliabilityBins; ++b) {
    ReliabilityBin &bin = r.bins[b];
    if (bin.cells == 0) continue;
    bin.meanConfidence = sumConf[b] / bin.cells;
    bin.withinFraction = within[b] / bin.cells;
    r.ece += static_cast<double>(bin.cells) / r.cells * std::abs(bin.meanConfidence - bin.withinFraction);
  }
  return r;
}

MethodMetrics computeMetrics(const Region &region, const cv::Mat &truthMm, const cv::Mat &heightMm,
                             const cv::Mat &confidence, const cv::Mat &normals, const cv::Mat &truthNormals,
                             double tolMm, const std::vector<TruthStep> &steps) {
  const Grid &L = region.lattice;
  CV_Assert(truthMm.type() == CV_32FC1 && heightMm.type() == CV_32FC1 && truthMm.size() == region.mask.size() &&
            heightMm.size() == region.mask.size());
  CV_Assert(confidence.empty() || (confidence.type() == CV_32FC1 && confidence.size() == region.mask.size()));
  MethodMetrics m;
  int complete = 0, bad = 0, highBad = 0, midBad = 0;
  double sumSq = 0.0, sumAbs = 0.0, sum = 0.0;
  std::vector<double> absErr;
  std::vector<double> angles;
  std::vector<std::pair<float, bool>> calibration; // (confidence, within tolerance) of the completeness cells
  const bool withNormals = !normals.empty() && !truthNormals.empty();
  for (int i = 0; i < L.height; ++i) {
    for (int j = 0; j < L.width; ++j) {
      if (!region.mask.at<uchar>(i, j))
        continue;
      const float t = truthMm.at<float>(i, j);
      if (!std::isfinite(t))
        continue;
      ++m.regionPixels;
      const bool seen = region.hidden.empty() || !region.hidden.at<uchar>(i, j);
      m.seenPixels += seen;
      const float h = heightMm.at<float>(i, j);
      if (!std::isfinite(h))
        continue;
      ++m.finitePixels;
      float c = confidence.empty() ? 1.0f : confidence.at<float>(i, j);
      if (!std::isfinite(c))
        c = 0.0f;
      const double e = static_cast<double>(h) - t;
      const bool isBad = std::abs(e) > tolMm;
      sumSq += e * e;
      sumAbs += std::abs(e);
      sum += e;
      absErr.push_back(std::abs(e));
      bad += isBad;
      if (seen && c >= kCompleteConfidence)
        ++complete;
      if (seen) calibration.emplace_back(c, !isBad);
      if (c >= kHighConfidence) {
        ++m.highConfPixels;
        highBad += isBad;
      } else if (c >= kCompleteConfidence) {
        ++m.midConfPixels;
        midBad += isBad;
      }
      if (withNormals) {
        const cv::Vec3f a = normals.at<cv::Vec3f>(i, j), b = truthNormals.at<cv::Vec3f>(i, j);
        const double na = cv::norm(a), nb = cv::norm(b);
        if (std::isfinite(na) && std::isfinite(nb) && na > 1e-6 && nb > 1e-6) {
          const double cosv = std::clamp(a.dot(b) / (na * nb), -1.0, 1.0);
          angles.push_back(std::acos(cosv) * 180.0 / M_PI);
        }
      }
    }
  }
  if (m.seenPixels > 0)
    m.completenessPct = 100.0 * complete / m.seenPixels;
  if (m.finitePixels > 0) {
    m.rmseMm = std::sqrt(sumSq / m.finitePixels);
    m.maeMm = sumAbs / m.finitePixels;
    m.biasMm = sum / m.finitePixels;
    m.medianAbsMm = median(absErr);
    m.badPct = 100.0 * bad / m.finitePixels;
  }
  m.reliability = reliabilityOf(calibration);
  m.reliabilityCells = std::move(calibration);
  {
    // Distance to the nearest measured cell: distanceTransform measures to the nearest zero.
    cv::Mat unmeasured(L.height, L.width, CV_8UC1, cv::Scalar(255));
    bool any = false;
    for (int i = 0; i < L.height; ++i)
      for (int j = 0; j < L.width; ++j) {
        const float h = heightMm.at<float>(i, j);
        float c = confidence.empty() ? 1.0f : confidence.at<float>(i, j);
        if (std::isfinite(h) && std::isfinite(c) && c >= kCompleteConfidence) {
          unmeasured.at<uchar>(i, j) = 0;
          any = true;
        }
      }
    if (any) {
      cv::Mat dist;
      cv::distanceTransform(unmeasured, dist, cv::DIST_L2, cv::DIST_MASK_PRECISE, CV_32F);
      m.maxFillDistanceCells = 0.0;
      for (int i = 0; i < L.height; ++i)
        for (int j = 0; j < L.width; ++j) {
          if (!region.mask.at<uchar>(i, j) || !std::isfinite(truthMm.at<float>(i, j)) ||
              !std::isfinite(heightMm.at<float>(i, j)))
            continue;
          const double d = dist.at<float>(i, j);
          m.maxFillDistanceCells = std::max(m.maxFillDistanceCells, d);
          m.farFilledPixels += d > kMaxFillDistanceCells;
        }
    }
  }
  if (m.highConfPixels > 0)
    m.highConfBadPct = 100.0 * highBad / m.highConfPixels;
  if (m.midConfPixels > 0)
    m.midConfBadPct = 100.0 * midBad / m.midConfPixels;
  m.normalPixels = static_cast<int>(angles.size());
  if (!angles.empty()) {
    double s = 0.0;
    for (double a : angles)
      s += a;
    m.normalMeanDeg = s / static_cast<double>(angles.size());
    m.normalMedianDeg = median(angles);
  }

  for (const auto &st : steps) {
    StepMetrics sm;
    sm.name = st.name;
    sm.depthMm = st.depthMm;
    sm.measuredMm = stepDepthMm(L, heightMm, st);
    sm.errorMm = sm.measuredMm - st.depthMm;
    m.steps.push_back(sm);
  }
  return m;
}

double stepDepthMm(const Grid &L, const cv::Mat &heightMm, const TruthStep &st) {
  std::vector<double> floorV, refV;
  for (int i = 0; i < L.height; ++i) {
    for (int j = 0; j < L.width; ++j) {
      const float h = heightMm.at<float>(i, j);
      if (!std::isfinite(h)) continue;
      const double x = L.xOf(j), y = L.yOf(i);
      if (inRect(st.floorMm, x, y)) floorV.push_back(h);
      for (const auto &rr : st.referenceMm) {
        if (inRect(rr, x, y)) {
          refV.push_back(h);
          break;
        }
      }
    }
  }
  if (floorV.empty() || refV.empty()) return NAN;
  return median(refV) - median(floorV);
}

namespace {

BeyondRegion beyondRegion(const Region &region, const Truth &truth, const Result &result, double tolMm) {
  BeyondRegion b;
  if (result.height.empty()) return b;
  const Grid &g = result.grid;
  const cv::Mat t = resampleBilinear(truth.height, truth.grid, g);
  int bad = 0;
  for (int i = 0; i < g.height; ++i) {
    const double y = g.yOf(i);
    for (int j = 0; j < g.width; ++j) {
      const double x = g.xOf(j);
      if (inRegion(region, x, y)) continue;
      const float tv = t.at<float>(i, j);
      if (!std::isfinite(tv)) continue;
      ++b.truthPixels;
      const float h = result.height.at<float>(i, j);
      if (!std::isfinite(h)) continue;
      ++b.finitePixels;
      if (!(result.confidence.empty() || result.confidence.at<float>(i, j) >= 0.5f)) continue;
      ++b.highConfPixels;
      bad += std::abs(h - tv) > tolMm;
    }
  }
  if (b.highConfPixels > 0) b.highConfBadPct = 100.0 * bad / b.highConfPixels;
  return b;
}

cv::Mat resampleNormals(const cv::Mat &n, const Grid &src, const Grid &dst) {
  std::vector<cv::Mat> ch;
  cv::split(n, ch);
  for (auto &c : ch)
    c = resampleBilinear(c, src, dst);
  cv::Mat out;
  cv::merge(ch, out);
  return out;
}

} // namespace

EvalReport evaluate(const std::filesystem::path &scanPath, const std::filesystem::path &resultPath,
                    const EvalOptions &opts) {
  const ScanReader scan(scanPath);
  const ScanInfo &info = scan.info();
  if (info.optics.telecentric())
    throw std::runtime_error(scan.dir().string() +
                             ": telecentric optics (optics.projection_center_mm: null): no parallax, so matching "
                             "cannot measure height; refusing to evaluate");
  const Truth truth = readTruth(scanPath / "truth");
  const Result result = readResult(resultPath);
  if (result.height.empty())
    throw std::runtime_error(resultPath.string() + ": result has no height map (status " + result.status +
                             (result.failure.empty() ? "" : ": " + result.failure) + ")");

  EvalReport rep;
  rep.scanPath = scanPath.string();
  rep.resultPath = resultPath.string();
  rep.sensor = info.sensor;
  rep.optics = info.optics;
  rep.frames = static_cast<int>(scan.frames().size());
  rep.lights = static_cast<int>(info.lights.size());
  rep.transportMinMm = rep.transportMaxMm = scan.frames().front().transportMm;
  for (const auto &f : scan.frames()) {
    rep.transportMinMm = std::min(rep.transportMinMm, f.transportMm);
    rep.transportMaxMm = std::max(rep.transportMaxMm, f.transportMm);
  }
  rep.resultGrid = result.grid;
  rep.resultStatus = result.status;
  rep.scene = truth.scene;
  rep.heightMinMm = truth.heightMinMm;
  rep.heightMaxMm = truth.heightMaxMm;
  if (opts.tolMm) {
    if (!(*opts.tolMm > 0.0))
      throw std::runtime_error("--tol-mm must be > 0");
    rep.tolMm = *opts.tolMm;
    rep.tolSource = "--tol-mm";
  } else {
    rep.tolMm = defaultToleranceMm(info);
    rep.tolSource = "optics";
  }

  rep.region = evalRegion(info, scan.frames(), result.grid, truth.steps);
  const Region &reg = rep.region;
  const Grid &L = reg.lattice;
  requireSameLattice(result.grid, L);
  const cv::Mat truthL = resampleBilinear(truth.height, truth.grid, L);
  const cv::Mat truthN = resampleNormals(normalsFromHeight(truth.height, truth.grid.pitchMm), truth.grid, L);
  markHidden(rep.region, info, scan.frames(), truth, truthL);

  int withTruth = 0;
  for (int i = 0; i < L.height; ++i)
    for (int j = 0; j < L.width; ++j)
      withTruth += reg.mask.at<uchar>(i, j) && std::isfinite(truthL.at<float>(i, j));
  if (withTruth == 0)
    throw std::runtime_error("ground truth does not cover the evaluation region");
  rep.region.pixels = withTruth;

  const cv::Mat oursH = onLattice(result.height, result.grid, L, cv::Scalar(NAN));
  const cv::Mat oursC = onLattice(result.confidence, result.grid, L, cv::Scalar(0));
  const cv::Mat oursN = onLattice(result.normals, result.grid, L, cv::Scalar::all(NAN));
  rep.ours = computeMetrics(reg, truthL, oursH, oursC, oursN, truthN, rep.tolMm, truth.steps);
  for (const LightPlanes &light : result.lights) {
    rep.lightNames.push_back(light.name);
    const cv::Mat h = onLattice(light.height, result.grid, L, cv::Scalar(NAN));
    for (size_t k = 0; k < truth.steps.size(); ++k)
      rep.ours.steps[k].lightMeasuredMm.push_back(stepDepthMm(L, h, truth.steps[k]));
  }
  rep.beyond = beyondRegion(reg, truth, result, rep.tolMm);

  if (opts.sgbm) {
    const double hMin = opts.heightRangeMm ? opts.heightRangeMm->first : truth.heightMinMm;
    const double hMax = opts.heightRangeMm ? opts.heightRangeMm->second : truth.heightMaxMm;
    const cv::Mat sg = sgbmBaseline(scan, L, hMin, hMax, opts, &rep.sgbmInfo);
    rep.sgbm = computeMetrics(reg, truthL, sg, cv::Mat(), cv::Mat(), cv::Mat(), rep.tolMm, truth.steps);
  }
  return rep;
}

namespace {

// std of (a − b)/√2 over the region where both are finite.
double repeatNoise(const Region &reg, const cv::Mat &a, const cv::Mat &b, int &count) {
  double s = 0.0, ss = 0.0;
  count = 0;
  for (int i = 0; i < a.rows; ++i) {
    for (int j = 0; j < a.cols; ++j) {
      if (!reg.mask.at<uchar>(i, j))
        continue;
      const float x = a.at<float>(i, j), y = b.at<float>(i, j);
      if (!std::isfinite(x) || !std::isfinite(y))
        continue;
      const double d = (static_cast<double>(x) - y) / std::sqrt(2.0);
      s += d;
      ss += d * d;
      ++count;
    }
  }
  if (count < 2)
    return NAN;
  const double mean = s / count;
  return std::sqrt(std::max(0.0, ss / count - mean * mean));
}

} // namespace

RepeatReport evaluateRepeat(const std::filesystem::path &scanA, const std::filesystem::path &resultA,
                            const std::filesystem::path &scanB, const std::filesystem::path &resultB,
                            const EvalOptions &opts) {
  const ScanReader sa(scanA), sb(scanB);
  for (const ScanReader *s : {&sa, &sb})
    if (s->info().optics.telecentric())
      throw std::runtime_error(s->dir().string() + ": telecentric optics: no parallax; refusing to evaluate");
  if (sa.info().sensor.width != sb.info().sensor.width || sa.info().sensor.height != sb.info().sensor.height)
    throw std::runtime_error("--repeat: the two scans have different sensors");
  const Result ra = readResult(resultA), rb = readResult(resultB);
  if (ra.height.empty() || rb.height.empty())
    throw std::runtime_error("--repeat: a result has no height map");
  RepeatReport rep;
  rep.scanA = scanA.string();
  rep.resultA = resultA.string();
  rep.scanB = scanB.string();
  rep.resultB = resultB.string();
  const Region reg = evalRegion(sa.info(), sa.frames(), ra.grid, {});
  const cv::Mat ha = onLattice(ra.height, ra.grid, reg.lattice, cv::Scalar(NAN));
  const cv::Mat hb = resampleBilinear(rb.height, rb.grid, reg.lattice);
  rep.oursNoiseMm = repeatNoise(reg, ha, hb, rep.pixels);
  if (opts.sgbm) {
    std::pair<double, double> range;
    if (opts.heightRangeMm) {
      range = *opts.heightRangeMm;
    } else {
      const Truth t = readTruth(scanA / "truth");
      range = {t.heightMinMm, t.heightMaxMm};
    }
    const cv::Mat ga = sgbmBaseline(sa, reg.lattice, range.first, range.second, opts);
    const cv::Mat gb = sgbmBaseline(sb, reg.lattice, range.first, range.second, opts);
    rep.sgbmNoiseMm = repeatNoise(reg, ga, gb, rep.sgbmPixels);
  }
  return rep;
}

} // namespace ici::eval
