#include "sim/renderer.h"

#include <algorithm>
#include <cmath>
#include <limits>
#include <stdexcept>
#include <thread>

#include "sim/noise.h"

namespace ici::sim {

template <typename Fn> void Renderer::parallelRows(int rows, int threads, Fn &&fn) const {
  threads = std::clamp(threads, 1, std::max(1, rows));
  if (threads == 1) {
    for (int r = 0; r < rows; ++r) fn(r);
    return;
  }
  // Interleaved rows balance the load: the expensive rays (far from the axis, over tall features)
  // cluster in bands.
  std::vector<std::thread> pool;
  pool.reserve(static_cast<size_t>(threads));
  for (int t = 0; t < threads; ++t)
    pool.emplace_back([&, t] {
      for (int r = t; r < rows; r += threads) fn(r);
    });
  for (auto &th : pool) th.join();
}

Renderer::Renderer(const SimSpec &spec, double transportMinMm, double transportMaxMm)
    : spec_(spec), scene_(spec.scene, spec.texture, spec.featureRegion, spec.optics.pixelPitchMm, spec.seed),
      transportMinMm_(std::min(transportMinMm, transportMaxMm)),
      transportMaxMm_(std::max(transportMinMm, transportMaxMm)) {
  if (spec_.lights.empty()) throw SpecError("lights: at least one light is needed");
  const int s = spec_.render.supersample;
  for (int j = 0; j < s; ++j)
    for (int i = 0; i < s; ++i) subpixel_.push_back({(i + 0.5) / s - 0.5, (j + 0.5) / s - 0.5});
  buildRasters();
}

double Renderer::sample(const std::vector<float> &map, double xMm, double yMm) const {
  const double c = std::clamp((xMm - raster_.x0Mm) / raster_.pitchMm, 0.0, raster_.width - 1.0);
  const double r = std::clamp((yMm - raster_.y0Mm) / raster_.pitchMm, 0.0, raster_.height - 1.0);
  const int c0 = std::min(static_cast<int>(c), raster_.width - 2);
  const int r0 = std::min(static_cast<int>(r), raster_.height - 2);
  const double fc = c - c0;
  const double fr = r - r0;
  const float *p = map.data() + static_cast<size_t>(r0) * raster_.width + c0;
  const double a = p[0] + fc * (p[1] - p[0]);
  const double b = p[raster_.width] + fc * (p[raster_.width + 1] - p[raster_.width]);
  return a + fr * (b - a);
}

double Renderer::blockMaxAt(double xMm, double yMm) const {
  const int bx = std::clamp(static_cast<int>((xMm - raster_.x0Mm) / raster_.pitchMm) / kBlock, 0, blocksX_ - 1);
  const int by = std::clamp(static_cast<int>((yMm - raster_.y0Mm) / raster_.pitchMm) / kBlock, 0, blocksY_ - 1);
  return blockMax_[static_cast<size_t>(by) * blocksX_ + bx];
}

void Renderer::buildRasters() {
  const Optics &o = spec_.optics;
  const double p = o.pixelPitchMm;
  const int w = spec_.sensor.width;
  const int h = spec_.sensor.height;
  const int threads = spec_.render.threads;

  // 1. Height range, from the region visible at h = 0 (widened by a fifth for parallax), sampled at
  //    about a pixel: features are many pixels wide.
  const double visX0 = (-0.5 - o.u0) * p, visX1 = (w - 0.5 - o.u0) * p;
  const double visY0 = (-0.5 - o.v0) * p - transportMaxMm_, visY1 = (h - 0.5 - o.v0) * p - transportMinMm_;
  {
    const double padX = 0.1 * (visX1 - visX0), padY = 0.1 * (visY1 - visY0);
    const double step = p * std::max(1.0, w / 640.0);
    const int nx = static_cast<int>((visX1 - visX0 + 2 * padX) / step) + 2;
    const int ny = static_cast<int>((visY1 - visY0 + 2 * padY) / step) + 2;
    std::vector<double> rowMin(static_cast<size_t>(ny)), rowMax(static_cast<size_t>(ny));
    parallelRows(ny, threads, [&](int r) {
      double lo = std::numeric_limits<double>::infinity(), hi = -lo;
      for (int c = 0; c < nx; ++c) {
        const double z = scene_.heightAt(visX0 - padX + c * step, visY0 - padY + r * step);
        lo = std::min(lo, z);
        hi = std::max(hi, z);
      }
      rowMin[static_cast<size_t>(r)] = lo;
      rowMax[static_cast<size_t>(r)] = hi;
    });
    zMinMm_ = *std::min_element(rowMin.begin(), rowMin.end());
    zMaxMm_ = *std::max_element(rowMax.begin(), rowMax.end());
    const double pad = 0.02 * (zMaxMm_ - zMinMm_);
    zMinMm_ -= pad;
    zMaxMm_ += pad;
  }

  // 2. The raster covers every ray of every frame between those heights, plus a margin.
  double x0 = std::numeric_limits<double>::infinity(), x1 = -x0, y0 = x0, y1 = -x0;
  for (double z : {zMinMm_, zMaxMm_}) {
    const double f = o.telecentric() ? 1.0 : 1.0 - z / o.zc(); // (Zc − z) / Zc
    for (double u : {-0.5, w - 0.5})
      for (double v : {-0.5, h - 0.5})
        for (double t : {transportMinMm_, transportMaxMm_}) {
          const double x = (u - o.u0) * p * f, y = (v - o.v0) * p * f - t;
          x0 = std::min(x0, x), x1 = std::max(x1, x), y0 = std::min(y0, y), y1 = std::max(y1, y);
        }
  }
  const double q = spec_.render.finePitchPx * p;
  const double margin = 4.0 * q;
  raster_.pitchMm = q;
  raster_.x0Mm = x0 - margin;
  raster_.y0Mm = y0 - margin;
  raster_.width = static_cast<int>(std::ceil((x1 - x0 + 2 * margin) / q)) + 1;
  raster_.height = static_cast<int>(std::ceil((y1 - y0 + 2 * margin) / q)) + 1;
  const double cells = static_cast<double>(raster_.width) * raster_.height;
  if (cells * (spec_.lights.size() + 2) * sizeof(float) > 48e9)
    throw SpecError("render.fine_pitch_px: the object raster would need more than 48 GB");
  const auto n = static_cast<size_t>(raster_.width) * static_cast<size_t>(raster_.height);

  // 3. Height and albedo at the cell centres.
  height_.assign(n, 0.0f);
  std::vector<float> albedo(n, 0.0f);
  parallelRows(raster_.height, threads, [&](int r) {
    const double y = raster_.yOf(r);
    for (int c = 0; c < raster_.width; ++c) {
      const double x = raster_.xOf(c);
      const size_t k = static_cast<size_t>(r) * raster_.width + c;
      height_[k] = static_cast<float>(scene_.heightAt(x, y));
      albedo[k] = static_cast<float>(scene_.albedoAt(x, y));
    }
  });
  const auto [lo, hi] = std::minmax_element(height_.begin(), height_.end());
  zMinMm_ = *lo;
  zMaxMm_ = *hi;

  // 4. Max height per block, dilated by one block, so a step of ≤ kBlock cells from anywhere inside a
  //    block stays inside the region its value bounds.
  blocksX_ = (raster_.width + kBlock - 1) / kBlock;
  blocksY_ = (raster_.height + kBlock - 1) / kBlock;
  std::vector<float> raw(static_cast<size_t>(blocksX_) * blocksY_, -std::numeric_limits<float>::infinity());
  for (int r = 0; r < raster_.height; ++r)
    for (int c = 0; c < raster_.width; ++c) {
      float &m = raw[static_cast<size_t>(r / kBlock) * blocksX_ + c / kBlock];
      m = std::max(m, height_[static_cast<size_t>(r) * raster_.width + c]);
    }
  blockMax_.assign(raw.size(), 0.0f);
  for (int by = 0; by < blocksY_; ++by)
    for (int bx = 0; bx < blocksX_; ++bx) {
      float m = -std::numeric_limits<float>::infinity();
      for (int dy = -1; dy <= 1; ++dy)
        for (int dx = -1; dx <= 1; ++dx) {
          const int yy = std::clamp(by + dy, 0, blocksY_ - 1), xx = std::clamp(bx + dx, 0, blocksX_ - 1);
          m = std::max(m, raw[static_cast<size_t>(yy) * blocksX_ + xx]);
        }
      blockMax_[static_cast<size_t>(by) * blocksX_ + bx] = m;
    }

  // 5. One radiance map per light.
  radiance_.resize(spec_.lights.size());
  for (size_t s = 0; s < spec_.lights.size(); ++s) buildRadiance(static_cast<int>(s), albedo);
}

void Renderer::buildRadiance(int light, const std::vector<float> &albedo) {
  const auto &l = spec_.lights[static_cast<size_t>(light)].direction;
  const double ambient = spec_.render.ambient;
  const double q = raster_.pitchMm;
  const int W = raster_.width, H = raster_.height;
  const double lh = std::hypot(l[0], l[1]);
  const bool castShadows = spec_.render.shadows && lh > 1e-9 && l[2] > 0.0;
  const double dirX = castShadows ? l[0] / lh : 0.0, dirY = castShadows ? l[1] / lh : 0.0;
  const double rise = castShadows ? l[2] / lh : 0.0; // mm up per mm toward the light
  const double xEnd0 = raster_.xOf(0), xEnd1 = raster_.xOf(W - 1);
  const double yEnd0 = raster_.yOf(0), yEnd1 = raster_.yOf(H - 1);
  std::vector<float> &out = radiance_[static_cast<size_t>(light)];
  out.assign(height_.size(), 0.0f);

  parallelRows(H, spec_.render.threads, [&](int r) {
    const float *hr = height_.data() + static_cast<size_t>(r) * W;
    const float *up = height_.data() + static_cast<size_t>(r > 0 ? r - 1 : r) * W;
    const float *dn = height_.data() + static_cast<size_t>(r < H - 1 ? r + 1 : r) * W;
    const double dyCells = (r > 0 && r < H - 1) ? 2.0 : 1.0;
    for (int c = 0; c < W; ++c) {
      const int cl = c > 0 ? c - 1 : c, cr = c < W - 1 ? c + 1 : c;
      const double gx = (hr[cr] - hr[cl]) / ((cr - cl) * q);
      const double gy = (dn[c] - up[c]) / (dyCells * q);
      const double norm = std::sqrt(gx * gx + gy * gy + 1.0);
      double shade = std::max(0.0, (-gx * l[0] - gy * l[1] + l[2]) / norm);
      if (shade > 0.0 && castShadows) {
        // March toward the light; the ray must stay above the surface until it clears the highest point.
        const double x = raster_.xOf(c), y = raster_.yOf(r), z0 = hr[c];
        const double eps = 1e-4 * q;
        double t = 0.5 * q;
        for (;;) {
          const double px = x + dirX * t, py = y + dirY * t;
          const double zr = z0 + rise * t + eps;
          if (zr > zMaxMm_ || px < xEnd0 || px > xEnd1 || py < yEnd0 || py > yEnd1) break; // lit
          if (zr > blockMaxAt(px, py)) {
            t += kBlock * q;
            continue;
          }
          if (sample(height_, px, py) > zr) {
            shade = 0.0;
            break;
          }
          t += 0.5 * q;
        }
      }
      const size_t k = static_cast<size_t>(r) * W + c;
      out[k] = static_cast<float>(albedo[k] * (ambient + (1.0 - ambient) * shade));
    }
  });
}

Renderer::Hit Renderer::intersect(double u, double v, double transportMm) const {
  const Optics &o = spec_.optics;
  const double p = o.pixelPitchMm;
  const double du = (u - o.u0) * p, dv = (v - o.v0) * p; // world position of the ray at z = 0
  const double k = o.telecentric() ? 0.0 : 1.0 / o.zc();
  auto xAt = [&](double z) { return du * (1.0 - z * k); };
  auto yAt = [&](double z) { return dv * (1.0 - z * k) - transportMm; };
  const double q = raster_.pitchMm;
  const double lateral = std::hypot(du, dv) * std::fabs(k); // mm sideways per mm of height
  const double zTop = zMaxMm_ + 1e-9, zBot = zMinMm_;

  if (lateral * (zTop - zBot) < 1e-3 * q) {
    // Vertical for all practical purposes (telecentric, or the principal ray): one lookup.
    const double z = sample(height_, xAt(zTop), yAt(zTop));
    return {xAt(z), yAt(z), z};
  }
  // Steps small enough that the ray moves ≤ 0.5 cells sideways (fine) or ≤ kBlock cells (coarse,
  // taken only while the whole step stays above the block maximum).
  const double dzFine = 0.5 * q / lateral;
  const double dzCoarse = kBlock * q / lateral;
  auto f = [&](double z) { return z - sample(height_, xAt(z), yAt(z)); }; // > 0 above the surface
  double z = zTop;
  double fz = NAN; // f(z) when known
  double zBelow = zBot, fBelow = 0.0;
  for (;;) {
    // Any step that moves the ray ≤ kBlock cells sideways stays within the region the dilated block
    // maximum bounds, so the ray may drop freely down to that maximum.
    const double bm = blockMaxAt(xAt(z), yAt(z));
    if (z - dzCoarse > bm) {
      z -= dzCoarse;
      fz = NAN;
      continue;
    }
    if (z > bm) {
      z = bm;
      fz = NAN;
      continue;
    }
    const double zn = std::max(z - dzFine, zBot);
    const double fn = f(zn);
    if (fn <= 0.0 || zn <= zBot) {
      zBelow = zn;
      fBelow = std::min(fn, 0.0);
      break;
    }
    z = zn;
    fz = fn;
  }
  if (std::isnan(fz)) fz = f(z);
  // Refine the crossing in [zBelow, z] by false position (Illinois variant): the surface is close to
  // planar over half a raster cell, so one or two steps reach the tolerance.
  double a = zBelow, fa = fBelow, b = z, fb = fz;
  double c = fb - fa > 0.0 ? (a * fb - b * fa) / (fb - fa) : 0.5 * (a + b);
  const double zTol = std::max(1e-9, 1e-3 * q / lateral); // moves the hit ≤ 0.001 cells sideways
  int side = 0;
  for (int it = 0; it < 12; ++it) {
    const double fc = f(c);
    if (std::fabs(fc) < zTol || (b - a) * lateral < 0.01 * q) break;
    if (fc > 0.0) {
      b = c, fb = fc;
      if (side == 1) fa *= 0.5;
      side = 1;
    } else {
      a = c, fa = fc;
      if (side == -1) fb *= 0.5;
      side = -1;
    }
    c = fb - fa > 0.0 ? (a * fb - b * fa) / (fb - fa) : 0.5 * (a + b);
  }
  return {xAt(c), yAt(c), c};
}

double Renderer::pixelRadiance(int u, int v, double transportMm, int light) const {
  const auto &map = radiance_[static_cast<size_t>(light)];
  double sum = 0.0;
  for (const Point2 &s : subpixel_) {
    const Hit hit = intersect(u + s.x, v + s.y, transportMm);
    sum += sample(map, hit.xMm, hit.yMm);
  }
  return sum / static_cast<double>(subpixel_.size());
}

void Renderer::renderRadiance(double transportMm, int light, cv::Mat &out, int threads) const {
  if (light < 0 || light >= static_cast<int>(radiance_.size())) throw std::out_of_range("Renderer: light index");
  out.create(spec_.sensor.height, spec_.sensor.width, CV_32FC1);
  parallelRows(out.rows, threads > 0 ? threads : spec_.render.threads, [&](int v) {
    float *row = out.ptr<float>(v);
    for (int u = 0; u < out.cols; ++u) row[u] = static_cast<float>(pixelRadiance(u, v, transportMm, light));
  });
}

void Renderer::renderFrame(double transportMm, int light, int64_t frameIndex, cv::Mat &out, int threads) const {
  if (light < 0 || light >= static_cast<int>(radiance_.size())) throw std::out_of_range("Renderer: light index");
  out.create(spec_.sensor.height, spec_.sensor.width, frameType());
  threads = std::clamp(threads > 0 ? threads : spec_.render.threads, 1, std::max(1, out.rows));
  parallelRows(threads, threads, [&](int t) { renderFrameRows(transportMm, light, frameIndex, out, t, threads); });
}

void Renderer::renderFrameRows(double transportMm, int light, int64_t frameIndex, cv::Mat &out, int firstRow,
                               int rowStep) const {
  if (light < 0 || light >= static_cast<int>(radiance_.size())) throw std::out_of_range("Renderer: light index");
  const SensorModel &sm = spec_.sensor;
  const bool wide = sm.bitDepth == 16;
  if (out.rows != sm.height || out.cols != sm.width || out.type() != frameType() || rowStep < 1)
    throw std::invalid_argument("Renderer::renderFrameRows: out must be a frame of the sensor size and type");
  const double maxDn = wide ? 65535.0 : 255.0;
  const double gain = maxDn / sm.fullWellE; // DN per electron: the full well fills the range
  const double electronsPerUnit = sm.fullWellE * sm.exposure;
  const uint64_t noiseSeed = spec_.noiseSeed ? hashOf(spec_.noiseSeed, 0x9015E) : spec_.seed;
  const uint64_t key = hashOf(hashOf(noiseSeed, 0x5E9505), static_cast<uint64_t>(frameIndex));
  for (int v = firstRow; v < out.rows; v += rowStep) {
    for (int u = 0; u < out.cols; ++u) {
      double e = pixelRadiance(u, v, transportMm, light) * electronsPerUnit;
      if (sm.noise) {
        const auto pix = static_cast<uint64_t>(v) * static_cast<uint64_t>(out.cols) + static_cast<uint64_t>(u);
        e += std::sqrt(std::max(e, 0.0)) * gaussianOf(key, 2 * pix) + sm.readNoiseE * gaussianOf(key, 2 * pix + 1);
      }
      const double dn = std::clamp(std::round(e * gain), 0.0, maxDn);
      if (wide)
        out.ptr<uint16_t>(v)[u] = static_cast<uint16_t>(dn);
      else
        out.ptr<uint8_t>(v)[u] = static_cast<uint8_t>(dn);
    }
  }
}

cv::Mat Renderer::renderFrame(double transportMm, int light, int64_t frameIndex, int threads) const {
  cv::Mat out;
  renderFrame(transportMm, light, frameIndex, out, threads);
  return out;
}

} // namespace ici::sim
