#include "core/light_stack.h"

#include <algorithm>
#include <cmath>

namespace ici {

LightStack::LightStack(const StackGeometry &geometry, const ReconParams &params)
    : geometry_(geometry), params_(params), forward_(params.match),
      // The window spans ordinals [newest − largest baseline, newest]: one slot more than the baseline.
      ring_(static_cast<size_t>(geometry.baselines.back()) + 1) {}

LightStack::Slot &LightStack::slotAt(size_t i) { return ring_[(head_ + i) % ring_.size()]; }

LightStack::Slot *LightStack::find(int64_t ordinal) {
  for (size_t i = 0; i < count_; ++i) {
    if (slotAt(i).ordinal == ordinal) return &slotAt(i);
  }
  return nullptr;
}

void LightStack::retireFront(const Sink &sink) {
  complete(slotAt(0), sink);
  head_ = (head_ + 1) % ring_.size();
  --count_;
}

void LightStack::push(int64_t ordinal, const FrameRecord &record, const cv::Mat &raw, const Sink &sink) {
  const int maxBaseline = geometry_.baselines.back();
  // Frames too old to pair with this one (or any later one) are complete.
  while (count_ > 0 && slotAt(0).ordinal < ordinal - maxBaseline) retireFront(sink);
  if (count_ == ring_.size()) retireFront(sink); // ordinals out of order: never hold more than the ring
  ++count_;
  Slot &cur = slotAt(count_ - 1); // its buffers are those of a retired frame: reused, not reallocated
  cur.ordinal = ordinal;
  cur.record = record;
  cur.any = false;
  raw.convertTo(cur.image, CV_32F, raw.depth() == CV_16U ? 1.0 / 65535.0 : 1.0 / 255.0);
  gradientV(cur.image, cur.gradV);
  for (cv::Mat *m : {&cur.sw, &cur.swh, &cur.swh2, &cur.swc}) {
    m->create(cur.image.size(), CV_32F);
    *m = cv::Scalar(0); // not setTo(): OpenCV 4.6's setTo allocates on every call
  }

  // Pairs ending at this frame, smallest baseline first: each larger baseline is predicted from the
  // estimates that the smaller ones already left in the accumulators (the cascade). The two directions
  // of a pair are independent: each reads and adds to its own reference frame's accumulators only.
  bool first = true;
  for (int b : geometry_.baselines) {
    Slot *older = find(ordinal - b);
    if (!older) continue;
    const bool rootF = !older->any || first;
    const bool rootB = !cur.any || first;
    if (fork_) {
      if (!backward_) backward_ = std::make_unique<PairJob>(params_.match);
      PairJob &back = *backward_;
      fork_->run([&] { matchInto(forward_, *older, cur, rootF); }, [&] { matchInto(back, cur, *older, rootB); });
      accumulate(*older, forward_);
      accumulate(cur, back);
    } else {
      matchInto(forward_, *older, cur, rootF);
      accumulate(*older, forward_);
      matchInto(forward_, cur, *older, rootB);
      accumulate(cur, forward_);
    }
    first = false;
  }
}

void LightStack::flush(const Sink &sink) {
  while (count_ > 0) retireFront(sink);
}

void LightStack::prediction(const Slot &slot, double shiftPx, std::vector<float> &sample, cv::Mat &pred) const {
  const cv::Size size = slot.image.size();
  pred.create(size, CV_32F);
  // Holes in the running estimate are predicted from the frame's median height.
  sample.clear();
  for (int v = 0; v < size.height; v += 3) {
    const float *w = slot.sw.ptr<float>(v);
    const float *wh = slot.swh.ptr<float>(v);
    for (int u = 0; u < size.width; u += 3) {
      if (w[u] > 0) sample.push_back(wh[u] / w[u]);
    }
  }
  float fill = 0.0f;
  if (!sample.empty()) {
    auto mid = sample.begin() + static_cast<std::ptrdiff_t>(sample.size() / 2);
    std::nth_element(sample.begin(), mid, sample.end());
    fill = *mid;
  }
  for (int v = 0; v < size.height; ++v) {
    const float *w = slot.sw.ptr<float>(v);
    const float *wh = slot.swh.ptr<float>(v);
    float *p = pred.ptr<float>(v);
    for (int u = 0; u < size.width; ++u) {
      const double h = w[u] > 0 ? wh[u] / w[u] : fill;
      p[u] = static_cast<float>(geometry_.optics.disparityFromHeight(h, shiftPx));
    }
  }
}

void LightStack::matchInto(PairJob &job, const Slot &ref, const Slot &tgt, bool cascadeRoot) const {
  const Optics &optics = geometry_.optics;
  job.shiftPx = (tgt.record.transportMm - ref.record.transportMm) / optics.pixelPitchMm;
  job.matched = std::abs(job.shiftPx) >= 0.5; // else no baseline: the stage did not move
  if (!job.matched) return;
  int lo, hi;
  const cv::Mat *pred = nullptr;
  if (cascadeRoot) {
    const double d0 = optics.disparityFromHeight(geometry_.hMinMm, job.shiftPx);
    const double d1 = optics.disparityFromHeight(geometry_.hMaxMm, job.shiftPx);
    lo = static_cast<int>(std::floor(std::min(d0, d1))) - 1;
    hi = static_cast<int>(std::ceil(std::max(d0, d1))) + 1;
  } else {
    prediction(ref, job.shiftPx, job.sample, job.pred);
    pred = &job.pred;
    lo = -params_.match.cascadeRadiusPx;
    hi = params_.match.cascadeRadiusPx;
  }
  job.matcher.match(ref.image, ref.gradV, tgt.image, job.shiftPx, pred ? *pred : cv::Mat(), lo, hi, job.est);
}

void LightStack::accumulate(Slot &ref, const PairJob &job) {
  if (!job.matched) return;
  ++pairs_;
  const Optics &optics = geometry_.optics;
  const double shiftPx = job.shiftPx;
  const PairEstimate &est = job.est;

  // Aggregate in height space (DESIGN §4.3) with weight confidence · precision, where precision is
  // (σ_ref / σ_h)², σ_h the disparity σ propagated through h = Zc·d / (ΔT/p + d).
  const double zc = optics.zc();
  const double sref2 = geometry_.sigmaRefMm * geometry_.sigmaRefMm;
  const int rows = ref.image.rows;
  const int cols = ref.image.cols;
  for (int v = 0; v < rows; ++v) {
    const float *d = est.disparity.ptr<float>(v);
    const float *c = est.confidence.ptr<float>(v);
    const float *s = est.sigmaPx.ptr<float>(v);
    float *sw = ref.sw.ptr<float>(v);
    float *swh = ref.swh.ptr<float>(v);
    float *swh2 = ref.swh2.ptr<float>(v);
    float *swc = ref.swc.ptr<float>(v);
    for (int u = 0; u < cols; ++u) {
      if (!(c[u] > 0.0f) || !std::isfinite(d[u])) continue;
      const double den = shiftPx + d[u];
      if (std::abs(den) < 1e-6) continue;
      const double h = zc * d[u] / den;
      if (h < geometry_.hMinMm - 0.25 * (geometry_.hMaxMm - geometry_.hMinMm) ||
          h > geometry_.hMaxMm + 0.25 * (geometry_.hMaxMm - geometry_.hMinMm))
        continue;
      const double dhdd = std::abs(zc * shiftPx / (den * den));
      const double sigmaH = std::max(dhdd * s[u], 1e-3 * geometry_.sigmaRefMm);
      const double precision = std::min(sref2 / (sigmaH * sigmaH), 1e4);
      const float w = static_cast<float>(c[u] * precision);
      sw[u] += w;
      swh[u] += static_cast<float>(w * h);
      swh2[u] += static_cast<float>(w * h * h);
      swc[u] += w * c[u];
    }
  }
  ref.any = true;
}

void LightStack::complete(Slot &slot, const Sink &sink) {
  FrameEstimate &e = estimate_;
  e.record = slot.record;
  e.image = slot.image;
  const cv::Size size = slot.image.size();
  e.height.create(size, CV_32F);
  e.confidence.create(size, CV_32F);
  e.weight = slot.sw;
  const double sref2 = geometry_.sigmaRefMm * geometry_.sigmaRefMm;
  for (int v = 0; v < size.height; ++v) {
    const float *sw = slot.sw.ptr<float>(v);
    const float *swh = slot.swh.ptr<float>(v);
    const float *swh2 = slot.swh2.ptr<float>(v);
    const float *swc = slot.swc.ptr<float>(v);
    float *h = e.height.ptr<float>(v);
    float *c = e.confidence.ptr<float>(v);
    for (int u = 0; u < size.width; ++u) {
      if (!(sw[u] > 0.0f)) {
        h[u] = NAN;
        c[u] = 0.0f;
        continue;
      }
      const double mean = swh[u] / sw[u];
      const double spread2 = std::max(0.0, swh2[u] / sw[u] - mean * mean);
      h[u] = static_cast<float>(mean);
      // Baselines and directions that disagree lower the confidence (occlusion, repetitive texture).
      c[u] = static_cast<float>(swc[u] / sw[u] * std::exp(-0.5 * spread2 / (4.0 * sref2)));
    }
  }
  sink(e);
}

} // namespace ici
