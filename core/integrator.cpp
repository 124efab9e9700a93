#include "core/integrator.h"

#include <algorithm>
#include <cmath>

#include "core/simd_clones.h"

namespace ici {

namespace {
// The grid position (fractional column and row) of each sample of one image row: objectFromPixel (DESIGN
// §1) followed by StreamGrid::colOf and rowOf, with what is constant along the row or down a column taken
// out. With k = 1 − h/Zc (1 when telecentric): column = colScale[u]·k − colOffset and row = rowBase −
// rowScale·k. NaN heights give NaN positions.
ICI_SIMD_CLONES void gridCoords(const float *__restrict h, const double *__restrict colScale, int cols, double invZc,
                                double colOffset, double rowBase, double rowScale, double *__restrict fc,
                                double *__restrict fr) {
  for (int u = 0; u < cols; ++u) {
    const double k = 1.0 - static_cast<double>(h[u]) * invZc;
    fc[u] = colScale[u] * k - colOffset;
    fr[u] = rowBase - rowScale * k;
  }
}
} // namespace

void GridRow::allocate(int lights, int width) {
  for (auto *planes : {&lightHeight, &lightConf, &lightTex}) {
    planes->resize(static_cast<size_t>(lights));
    for (auto &m : *planes) m.create(1, width, CV_32F);
  }
  height.create(1, width, CV_32F);
  conf.create(1, width, CV_32F);
}

void GridRow::copyTo(GridRow &dst) const {
  dst.j = j;
  for (size_t s = 0; s < lightHeight.size(); ++s) {
    lightHeight[s].copyTo(dst.lightHeight[s]);
    lightConf[s].copyTo(dst.lightConf[s]);
    lightTex[s].copyTo(dst.lightTex[s]);
  }
  height.copyTo(dst.height);
  conf.copyTo(dst.conf);
}

Integrator::Integrator(const Optics &optics, const StreamGrid &grid, int bandRows, int lightCount,
                       const FusionParams &params, double sigmaRefMm)
    : optics_(optics), grid_(grid), bandRows_(bandRows), params_(params), sigmaRefMm_(sigmaRefMm),
      viewMass_(grid.pitchMm * grid.pitchMm / (optics.pixelPitchMm * optics.pixelPitchMm)) {
  acc_.resize(static_cast<size_t>(lightCount));
  for (auto &a : acc_) a.cells.assign(static_cast<size_t>(bandRows) * static_cast<size_t>(grid.width), Cell{});
  rowMass_.resize(static_cast<size_t>(lightCount) * static_cast<size_t>(grid.width));
}

void Integrator::add(int light, const FrameEstimate &e) {
  Acc &a = acc_.at(static_cast<size_t>(light));
  const double transport = e.record.transportMm;
  const int rows = e.height.rows;
  const int cols = e.height.cols;
  const double precisionCap = 1e3; // one frame must not outvote all others
  const int64_t bandEnd = firstOpen_ + bandRows_;
  const int width = grid_.width;
  // The projection's per-column factor (u − u0)·p/q, and the per-row and per-sample parts below.
  const double pOverQ = optics_.pixelPitchMm / grid_.pitchMm;
  if (colScale_.size() != static_cast<size_t>(cols)) {
    colScale_.resize(static_cast<size_t>(cols));
    for (int u = 0; u < cols; ++u) colScale_[static_cast<size_t>(u)] = (u - optics_.u0) * pOverQ;
    rowCol_.resize(static_cast<size_t>(cols));
    rowRow_.resize(static_cast<size_t>(cols));
  }
  const double invZc = optics_.telecentric() ? 0.0 : 1.0 / optics_.zc();
  const double dir = grid_.direction;
  const double rowBase = dir * (grid_.yStartMm + transport) / grid_.pitchMm;
  const double colOffset = grid_.x0Mm / grid_.pitchMm;
  for (int v = 0; v < rows; ++v) {
    const float *hp = e.height.ptr<float>(v);
    const float *cp = e.confidence.ptr<float>(v);
    const float *wp = e.weight.ptr<float>(v);
    const float *ip = e.image.ptr<float>(v);
    gridCoords(hp, colScale_.data(), cols, invZc, colOffset, rowBase, dir * (e.firstRow + v - optics_.v0) * pOverQ,
               rowCol_.data(), rowRow_.data());
    for (int u = 0; u < cols; ++u) {
      const float h = hp[u];
      if (!std::isfinite(h)) continue;
      const double fc = rowCol_[static_cast<size_t>(u)];
      const double fr = rowRow_[static_cast<size_t>(u)];
      const int c0 = static_cast<int>(std::floor(fc));
      const auto r0 = static_cast<int64_t>(std::floor(fr));
      if (c0 < 0 || r0 < 0 || c0 + 1 >= grid_.width) {
        ++counters_.clippedSamples;
        continue;
      }
      if (r0 < firstOpen_) {
        ++counters_.lateSamples;
        continue;
      }
      if (r0 + 1 >= bandEnd) {
        ++counters_.clippedSamples;
        continue;
      }
      rowsReached_ = std::max(rowsReached_, r0 + 2);
      const float ax = static_cast<float>(fc - c0);
      const float ay = static_cast<float>(fr - static_cast<double>(r0));
      const float g[4] = {(1 - ax) * (1 - ay), ax * (1 - ay), (1 - ax) * ay, ax * ay};
      const float conf = cp[u];
      const bool use = conf >= params_.minConfidence;
      const float omega = use ? conf * static_cast<float>(std::min<double>(wp[u], precisionCap)) : 0.0f;
      const int slot0 = static_cast<int>(r0 % bandRows_);
      const int slot1 = slot0 + 1 == bandRows_ ? 0 : slot0 + 1;
      Cell *const corner[2] = {a.row(slot0, width) + c0, a.row(slot1, width) + c0};
      for (int k = 0; k < 4; ++k) {
        Cell &cell = corner[k >> 1][k & 1];
        cell.tex += g[k] * ip[u];
        cell.texW += g[k];
        if (!use) continue;
        const float w = g[k] * omega;
        cell.w += w;
        cell.wh += w * h;
        cell.wh2 += w * h * h;
        cell.w2 += w * w;
        cell.wc += w * conf;
        cell.mass += g[k] * conf;
      }
    }
  }
}

void Integrator::closeRow(GridRow &out) {
  const int slot = static_cast<int>(firstOpen_ % bandRows_);
  const int width = grid_.width;
  const double sref2 = sigmaRefMm_ * sigmaRefMm_;
  out.j = firstOpen_;

  // Per light: the S-deep tensor.
  for (size_t s = 0; s < acc_.size(); ++s) {
    Acc &a = acc_[s];
    float *ho = out.lightHeight[s].ptr<float>(0);
    float *co = out.lightConf[s].ptr<float>(0);
    float *to = out.lightTex[s].ptr<float>(0);
    float *mo = rowMass_.data() + s * static_cast<size_t>(width);
    Cell *cells = a.row(slot, width);
    for (int c = 0; c < width; ++c) {
      const Cell &k = cells[c];
      to[c] = k.texW > 0.05f ? k.tex / k.texW : NAN;
      mo[c] = k.mass;
      if (!(k.w > 0)) {
        ho[c] = NAN;
        co[c] = 0.0f;
        continue;
      }
      const double mean = k.wh / k.w;
      const double spread2 = std::max(0.0, k.wh2 / k.w - mean * mean);
      const double nEff = std::max(1.0, static_cast<double>(k.w) * k.w / std::max(k.w2, 1e-20f));
      const double se2 = spread2 / nEff;
      const double quality = k.wc / k.w;
      // Coverage from the evidence per view, not in all: a cell that one frame measured well is measured,
      // so the confidence does not grow with the number of frames whose band held the cell (the
      // oversampling). A view of the cell splats about viewMass_ of bilinear weight into it; texW counts
      // every finite sample's weight, mass only the usable ones', times their confidence.
      const double perView = k.mass / std::max<double>(k.texW, viewMass_);
      const double coverage = 1.0 - std::exp(-perView / params_.weightSaturation);
      // Observations that scatter widely (occlusion edges, mismatches) are doubtful even when many: the
      // factor exp(−se²/2σ²)·exp(−spread²/(2·9σ²)), as one exponential.
      const double conf = quality * coverage * std::exp(-0.5 * (se2 + spread2 / 9.0) / sref2);
      ho[c] = static_cast<float>(mean);
      co[c] = static_cast<float>(std::clamp(conf, 0.0, 1.0));
    }
    std::fill(cells, cells + width, Cell{});
  }

  // Light fusion: disagreement between lights (shadow, occlusion) lowers confidence.
  float *hf = out.height.ptr<float>(0);
  float *cf = out.conf.ptr<float>(0);
  for (int c = 0; c < width; ++c) {
    double sw = 0, swh = 0, swh2 = 0, swc = 0;
    for (size_t s = 0; s < acc_.size(); ++s) {
      const float h = out.lightHeight[s].ptr<float>(0)[c];
      const float conf = out.lightConf[s].ptr<float>(0)[c];
      if (!std::isfinite(h) || !(conf > 0)) continue;
      const double w = conf * rowMass_[s * static_cast<size_t>(width) + static_cast<size_t>(c)];
      sw += w;
      swh += w * h;
      swh2 += w * h * h;
      swc += w * conf;
    }
    if (!(sw > 0)) {
      hf[c] = NAN;
      cf[c] = 0.0f;
      continue;
    }
    const double mean = swh / sw;
    const double spread2 = std::max(0.0, swh2 / sw - mean * mean);
    hf[c] = static_cast<float>(mean);
    cf[c] = static_cast<float>(std::clamp(swc / sw * std::exp(-0.5 * spread2 / sref2), 0.0, 1.0));
  }
  ++firstOpen_;
}

} // namespace ici
