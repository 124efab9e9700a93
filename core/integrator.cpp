#include "core/integrator.h"

#include <cmath>

namespace ici {

Integrator::Integrator(const Optics &optics, const Grid &grid, int lightCount, const FusionParams &params,
                       double sigmaRefMm)
    : optics_(optics), grid_(grid), params_(params), sigmaRefMm_(sigmaRefMm) {
  acc_.resize(static_cast<size_t>(lightCount));
  for (auto &a : acc_) {
    for (cv::Mat *m : {&a.w, &a.wh, &a.wh2, &a.w2, &a.wc, &a.mass, &a.tex, &a.texW})
      *m = cv::Mat::zeros(grid.height, grid.width, CV_32F);
  }
}

void Integrator::add(int light, const FrameEstimate &e) {
  Acc &a = acc_.at(static_cast<size_t>(light));
  const double transport = e.record.transportMm;
  const double q = grid_.pitchMm;
  const int rows = e.height.rows;
  const int cols = e.height.cols;
  const double precisionCap = 1e3; // one frame must not outvote all others
  for (int v = 0; v < rows; ++v) {
    const float *hp = e.height.ptr<float>(v);
    const float *cp = e.confidence.ptr<float>(v);
    const float *wp = e.weight.ptr<float>(v);
    const float *ip = e.image.ptr<float>(v);
    for (int u = 0; u < cols; ++u) {
      const float h = hp[u];
      if (!std::isfinite(h)) continue;
      const Point2 obj = optics_.objectFromPixel(u, v, h, transport);
      const double fc = (obj.x - grid_.x0Mm) / q;
      const double fr = (obj.y - grid_.y0Mm) / q;
      const int c0 = static_cast<int>(std::floor(fc));
      const int r0 = static_cast<int>(std::floor(fr));
      if (c0 < 0 || r0 < 0 || c0 + 1 >= grid_.width || r0 + 1 >= grid_.height) continue;
      const float ax = static_cast<float>(fc - c0);
      const float ay = static_cast<float>(fr - r0);
      const float g[4] = {(1 - ax) * (1 - ay), ax * (1 - ay), (1 - ax) * ay, ax * ay};
      const float conf = cp[u];
      const bool use = conf >= params_.minConfidence;
      const float omega = use ? conf * static_cast<float>(std::min<double>(wp[u], precisionCap)) : 0.0f;
      for (int k = 0; k < 4; ++k) {
        const int rr = r0 + (k >> 1);
        const int cc = c0 + (k & 1);
        a.tex.ptr<float>(rr)[cc] += g[k] * ip[u];
        a.texW.ptr<float>(rr)[cc] += g[k];
        if (!use) continue;
        const float w = g[k] * omega;
        a.w.ptr<float>(rr)[cc] += w;
        a.wh.ptr<float>(rr)[cc] += w * h;
        a.wh2.ptr<float>(rr)[cc] += w * h * h;
        a.w2.ptr<float>(rr)[cc] += w * w;
        a.wc.ptr<float>(rr)[cc] += w * conf;
        a.mass.ptr<float>(rr)[cc] += g[k] * conf;
      }
    }
  }
}

std::vector<LightMaps> Integrator::lightMaps() const {
  std::vector<LightMaps> out(acc_.size());
  const double sref2 = sigmaRefMm_ * sigmaRefMm_;
  for (size_t s = 0; s < acc_.size(); ++s) {
    const Acc &a = acc_[s];
    LightMaps &m = out[s];
    m.height.create(grid_.height, grid_.width, CV_32F);
    m.confidence.create(grid_.height, grid_.width, CV_32F);
    m.texture.create(grid_.height, grid_.width, CV_32F);
    m.mass = a.mass.clone();
    for (int r = 0; r < grid_.height; ++r) {
      for (int c = 0; c < grid_.width; ++c) {
        const float w = a.w.ptr<float>(r)[c];
        const float tw = a.texW.ptr<float>(r)[c];
        m.texture.ptr<float>(r)[c] = tw > 0.05f ? a.tex.ptr<float>(r)[c] / tw : NAN;
        if (!(w > 0)) {
          m.height.ptr<float>(r)[c] = NAN;
          m.confidence.ptr<float>(r)[c] = 0.0f;
          continue;
        }
        const double mean = a.wh.ptr<float>(r)[c] / w;
        const double spread2 = std::max(0.0, a.wh2.ptr<float>(r)[c] / w - mean * mean);
        const double nEff = std::max(1.0, static_cast<double>(w) * w / std::max(a.w2.ptr<float>(r)[c], 1e-20f));
        const double se2 = spread2 / nEff;
        const double quality = a.wc.ptr<float>(r)[c] / w;
        const double coverage = 1.0 - std::exp(-a.mass.ptr<float>(r)[c] / params_.weightSaturation);
        // Observations that scatter widely (occlusion edges, mismatches) are doubtful even when many.
        const double conf = quality * coverage * std::exp(-0.5 * se2 / sref2) * std::exp(-0.5 * spread2 / (9.0 * sref2));
        m.height.ptr<float>(r)[c] = static_cast<float>(mean);
        m.confidence.ptr<float>(r)[c] = static_cast<float>(std::clamp(conf, 0.0, 1.0));
      }
    }
  }
  return out;
}

FusedMaps Integrator::fuse(const std::vector<LightMaps> &lights) const {
  FusedMaps f;
  f.height.create(grid_.height, grid_.width, CV_32F);
  f.confidence.create(grid_.height, grid_.width, CV_32F);
  const double sref2 = sigmaRefMm_ * sigmaRefMm_;
  for (int r = 0; r < grid_.height; ++r) {
    for (int c = 0; c < grid_.width; ++c) {
      double sw = 0, swh = 0, swh2 = 0, swc = 0;
      for (const auto &m : lights) {
        const float h = m.height.ptr<float>(r)[c];
        const float conf = m.confidence.ptr<float>(r)[c];
        if (!std::isfinite(h) || !(conf > 0)) continue;
        const double w = conf * m.mass.ptr<float>(r)[c];
        sw += w;
        swh += w * h;
        swh2 += w * h * h;
        swc += w * conf;
      }
      if (!(sw > 0)) {
        f.height.ptr<float>(r)[c] = NAN;
        f.confidence.ptr<float>(r)[c] = 0.0f;
        continue;
      }
      const double mean = swh / sw;
      const double spread2 = std::max(0.0, swh2 / sw - mean * mean);
      f.height.ptr<float>(r)[c] = static_cast<float>(mean);
      f.confidence.ptr<float>(r)[c] =
          static_cast<float>(std::clamp(swc / sw * std::exp(-0.5 * spread2 / sref2), 0.0, 1.0));
    }
  }
  return f;
}

} // namespace ici
