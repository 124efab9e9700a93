#include "core/light_stack.h"

#include <algorithm>
#include <cmath>
#include <limits>

#include <spdlog/spdlog.h>

#include "core/motion_check.h"
#include "core/recon_setup.h"
#include "core/simd_clones.h"

namespace ici {

namespace {
struct HeightModel {
  double zc;         // Zc, mm
  double shiftPx;    // ΔT/p of the pair
  double hLo, hHi;   // heights outside [hLo, hHi] are mismatches, not added
  double sigmaFloor; // smallest σ_h, mm
  double sref2;      // σ_ref², mm²
};

// One row of LightStack::accumulate: every pixel computed, and added only where it qualifies (a
// confidence above 0, a finite disparity, a denominator ΔT/p + d away from 0, a height in range), so the
// loop vectorises. An added pixel gets the same double and float operations as one at a time; one not
// added gets +0 (its NaNs and infinities are selected away, never summed), which leaves each sum's bits
// as they are: the sums start at +0 and never become −0.
ICI_SIMD_CLONES void accumulateRow(const float *__restrict d, const float *__restrict c, const float *__restrict s,
                                   int cols, const HeightModel &m, float *__restrict sw, float *__restrict swh,
                                   float *__restrict swh2, float *__restrict swc) {
  const double zc = m.zc, shiftPx = m.shiftPx, hLo = m.hLo, hHi = m.hHi, floor = m.sigmaFloor, sref2 = m.sref2;
  for (int u = 0; u < cols; ++u) {
    const double den = shiftPx + d[u];
    const double h = zc * d[u] / den;
    const double dhdd = std::abs(zc * shiftPx / (den * den));
    const double sigmaH = std::max(dhdd * s[u], floor);
    const double precision = std::min(sref2 / (sigmaH * sigmaH), 1e4);
    const float w = static_cast<float>(c[u] * precision);
    const bool ok = (c[u] > 0.0f) & (std::abs(d[u]) <= std::numeric_limits<float>::max()) &
                    (std::abs(den) >= 1e-6) & (h >= hLo) & (h <= hHi);
    sw[u] += ok ? w : 0.0f;
    swh[u] += ok ? static_cast<float>(w * h) : 0.0f;
    swh2[u] += ok ? static_cast<float>(w * h * h) : 0.0f;
    swc[u] += ok ? w * c[u] : 0.0f;
  }
}

// One row of LightStack::prediction: the running estimate's height (fill where it has none) as disparity,
// Optics::disparityFromHeight written out for projective optics, so that the loop vectorises. The same
// float and double operations as one pixel at a time.
ICI_SIMD_CLONES void predictionRow(const float *__restrict w, const float *__restrict wh, int cols, float fill,
                                   double shiftPx, double zc, float *__restrict p) {
  for (int u = 0; u < cols; ++u) {
    const double h = w[u] > 0 ? wh[u] / w[u] : fill;
    p[u] = static_cast<float>(shiftPx * h / (zc - h));
  }
}
} // namespace

LightStack::LightStack(const StackGeometry &geometry, const ReconParams &params)
    : geometry_(geometry), params_(params),
      // The window spans ordinals [newest − largest baseline, newest]: one slot more than the baseline.
      ring_(static_cast<size_t>(geometry.baselines.back()) + 1),
      hist_(static_cast<size_t>(std::max(geometry.oversampling, 0))) {}

LightStack::PairJob &LightStack::JobCache::get(int rows, const MatchParams &params) {
  // Chunk heights are multiples of kChunkQuantum (placeBand), so a few entries serve a jittering transport.
  constexpr size_t kSizes = 6;
  for (size_t i = 0; i < jobs.size(); ++i) {
    if (jobs[i].first != rows) continue;
    if (i > 0) std::rotate(jobs.begin(), jobs.begin() + static_cast<std::ptrdiff_t>(i),
                           jobs.begin() + static_cast<std::ptrdiff_t>(i) + 1);
    return *jobs.front().second;
  }
  if (jobs.size() == kSizes) jobs.pop_back();
  jobs.insert(jobs.begin(), {rows, std::make_unique<PairJob>(params)});
  return *jobs.front().second;
}

namespace {
// Chunk heights are rounded up to a multiple of this, so that a band that varies by a few rows with the
// transport reuses one matcher's buffers.
constexpr int kChunkQuantum = 8;

// A view of the first `rows` rows of buf, which grows (never shrinks) to hold them.
cv::Mat rowsOf(cv::Mat &buf, int rows, int cols) {
  if (rows == 0) return {};
  if (buf.rows < rows || buf.cols != cols || buf.type() != CV_32F) buf.create(std::max(rows, buf.rows), cols, CV_32F);
  return buf.rowRange(0, rows);
}
} // namespace

void LightStack::placeBand(Slot &slot) {
  const int rows = slot.image.rows, cols = slot.image.cols;
  const StackGeometry &g = geometry_;
  if (g.full()) {
    slot.bandLo = slot.chunkLo = 0;
    slot.bandHi = slot.chunkRows = rows;
  } else {
    // Every object point is in the band of `oversampling` frames: a frame takes the points that moved past
    // the band's upstream edge since the frame `oversampling` before it (any frames dropped between
    // widen it), or a nominal share when there is none yet.
    const auto o = static_cast<size_t>(g.oversampling);
    const double t = slot.record.transportMm;
    const double before = histCount_ == o ? hist_[histHead_] : t - g.oversampling * g.stepMm;
    hist_[(histHead_ + histCount_) % o] = t;
    if (histCount_ == o)
      histHead_ = (histHead_ + 1) % o;
    else
      ++histCount_;
    const double lenPx = (t - before) / g.optics.pixelPitchMm * (g.stepMm > 0 ? 1.0 : -1.0);
    if (!(lenPx > 0.0)) { // the stage stood still or ran backwards: nothing new reached the band
      slot.bandLo = slot.bandHi = 0;
      ++emptyBands_;
    } else {
      const double lo = g.stepMm > 0 ? g.bandEdgePx : g.bandEdgePx - lenPx;
      const double hi = g.stepMm > 0 ? g.bandEdgePx + lenPx : g.bandEdgePx;
      slot.bandLo = std::clamp(static_cast<int>(std::floor(lo)) - g.overlapRows, 0, rows);
      slot.bandHi = std::clamp(static_cast<int>(std::ceil(hi)) + g.overlapRows, slot.bandLo, rows);
    }
    const int len = slot.bandHi - slot.bandLo;
    const int need = len + 2 * g.contextRows;
    slot.chunkRows = std::min(rows, (need + kChunkQuantum - 1) / kChunkQuantum * kChunkQuantum);
    slot.chunkLo = std::clamp(slot.bandLo - g.contextRows - (slot.chunkRows - need) / 2, 0, rows - slot.chunkRows);
    if (len == 0) slot.chunkRows = 0;
  }
  const int len = slot.bandHi - slot.bandLo;
  cv::Mat *acc[4] = {&slot.sw, &slot.swh, &slot.swh2, &slot.swc};
  for (int i = 0; i < 4; ++i) {
    *acc[i] = rowsOf(slot.accBuf[i], len, cols);
    *acc[i] = cv::Scalar(0); // not setTo(): OpenCV 4.6's setTo allocates on every call
  }
}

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
  // Only the rows some band or partner can read are converted; the others stay NaN (no partner there),
  // set once when the slot's buffer is made.
  const int readLo = geometry_.full() ? 0 : std::clamp(geometry_.readLo, 0, raw.rows);
  const int readHi = geometry_.full() ? raw.rows : std::clamp(geometry_.readHi, readLo, raw.rows);
  if (cur.image.size() != raw.size()) {
    cur.image.create(raw.size(), CV_32F);
    if (readLo > 0) cur.image.rowRange(0, readLo) = cv::Scalar(NAN);
    if (readHi < raw.rows) cur.image.rowRange(readHi, raw.rows) = cv::Scalar(NAN);
  }
  if (readHi > readLo) {
    cv::Mat dst = cur.image.rowRange(readLo, readHi);
    raw.rowRange(readLo, readHi).convertTo(dst, CV_32F, raw.depth() == CV_16U ? 1.0 / 65535.0 : 1.0 / 255.0);
  }
  if (motionChecks_ < kMotionChecks && count_ >= 2 && params_.match.transportCheck != "off")
    checkMotion(slotAt(count_ - 2), cur, readLo, readHi);
  placeBand(cur);
  // ∂/∂v of the reference chunk only (the refinement's gradient): gradV's row 0 is sensor row chunkLo.
  cur.gradV = rowsOf(cur.gradBuf, cur.chunkRows, raw.cols);
  if (cur.chunkRows > 0) gradientV(cur.image.rowRange(cur.chunkLo, cur.chunkLo + cur.chunkRows), cur.gradV);

  // Pairs ending at this frame, smallest baseline first: each larger baseline is predicted from the
  // estimates that the smaller ones already left in the accumulators (the cascade). The first pair of the
  // frame is the cascade root and searches the whole height range.
  if (!params_.match.matchBothDirections) {
    if (geometry_.full())
      pushMatchedOnce(cur);
    else
      pushBandOnce(cur);
    return;
  }
  // Both directions matched: they are independent, each reads and adds to its own reference frame's
  // accumulators only.
  bool first = true;
  for (int b : geometry_.baselines) {
    Slot *older = find(ordinal - b);
    if (!older) continue;
    const bool rootF = !older->any || first;
    const bool rootB = !cur.any || first;
    if (fork_) {
      PairJob &fwd = forwardJob(*older);
      PairJob &back = backwardJob(cur);
      fork_->run([&] { matchInto(fwd, *older, cur, rootF); }, [&] { matchInto(back, cur, *older, rootB); });
      accumulate(*older, fwd);
      accumulate(cur, back);
    } else {
      PairJob &fwd = forwardJob(*older);
      matchInto(fwd, *older, cur, rootF);
      accumulate(*older, fwd);
      PairJob &back = forwardJob(cur);
      matchInto(back, cur, *older, rootB);
      accumulate(cur, back);
    }
    first = false;
  }
}

void LightStack::checkMotion(const Slot &older, const Slot &cur, int readLo, int readHi) {
  const double deltaMm = cur.record.transportMm - older.record.transportMm;
  const MotionMeasurement m =
      measureMotion(older.image, cur.image, readLo, readHi, deltaMm / geometry_.optics.pixelPitchMm);
  ++motionChecks_;
  if (!m.conclusive()) return; // weak or periodic texture: the next pair may tell
  // One peak may be noise's (a part without texture): only a second pair that repeats it concludes.
  const bool repeated = firstConclusive_ && firstConclusive_->agreesWith(m);
  firstConclusive_ = m;
  if (!repeated) return;
  motionChecks_ = kMotionChecks;
  motion_ = m;
  if (!m.disagrees()) return;
  const std::string why = motionDisagreement(m, cur.record.light, older.record.index, cur.record.index, deltaMm,
                                             geometry_.optics.pixelPitchMm);
  if (params_.match.transportCheck == "fail") throw ReconError(why);
  spdlog::warn("{} (match.transport_check: warn)", why);
}

// The band with each pair matched once: the new frame's band against each older frame, smallest baseline
// first (the cascade, as with both directions). Every object point is in the band of `oversampling` frames,
// so every baseline still measures it, from the newer frame's side only: half the matching and no mirror.
// The pairs form one cascade on one reference, so they run in order on the calling thread (no ForkJoin).
void LightStack::pushBandOnce(Slot &cur) {
  bool first = true;
  for (int b : geometry_.baselines) {
    Slot *older = find(cur.ordinal - b);
    if (!older) continue;
    PairJob &job = backwardJob(cur);
    matchInto(job, cur, *older, !cur.any || first);
    accumulate(cur, job);
    first = false;
  }
}

// Each pair matched once, older against the new frame, and mirrored onto the new frame. The pairs of one
// new frame are independent of each other: pair b reads only its older frame's accumulators (the
// prediction) and the new frame's image, which no other pair writes. So with a ForkJoin two pairs are
// matched at once; the accumulation runs in baseline order either way, so the bits do not depend on it.
void LightStack::pushMatchedOnce(Slot &cur) {
  Slot *older[kMaxBaselines];
  int n = 0;
  for (int b : geometry_.baselines) {
    Slot *o = find(cur.ordinal - b);
    if (!o) continue;
    CV_Assert(n < kMaxBaselines);
    older[n++] = o;
  }
  // Full frames only (makeReconSetup refuses a band with this mode): every job has the frame's size.
  PairJob &mirrored = mirrored_.get(cur.chunkRows, params_.match);
  auto add = [&](Slot &o, const PairJob &job) {
    accumulate(o, job);
    mirror(job, mirrored);
    accumulate(cur, mirrored);
  };
  for (int i = 0; i < n;) {
    const bool rootA = !older[i]->any || i == 0;
    PairJob &fwd = forwardJob(*older[i]);
    if (fork_ && i + 1 < n) {
      const bool rootB = !older[i + 1]->any;
      PairJob &back = backwardJob(*older[i + 1]);
      fork_->run([&] { matchInto(fwd, *older[i], cur, rootA); }, [&] { matchInto(back, *older[i + 1], cur, rootB); });
      add(*older[i], fwd);
      add(*older[i + 1], back);
      i += 2;
    } else {
      matchInto(fwd, *older[i], cur, rootA);
      add(*older[i], fwd);
      i += 1;
    }
  }
}

// A pair matched once serves both directions: reference pixel v, matched at v' = v + s + d(v) in the
// target, is where the target sees the same surface point, with disparity −d (the target's partner is
// v' − s − d = v). Per column, each target row between the images of two vertically adjacent reference
// pixels gets −d, its confidence and σ interpolated linearly between them. Between two pixels whose
// images are more than kMaxStretch rows apart (a depth edge opens a gap the reference does not see) or
// fold back (an occlusion), nothing is interpolated; where intervals overlap, the surface nearest the
// camera (the largest height) wins, as in the target image. Rows no interval reaches stay without an
// estimate (NaN, confidence 0).
void mirrorEstimate(const PairEstimate &in, double shiftPx, double zc, PairEstimate &out) {
  constexpr double kMaxStretch = 2.0;
  const cv::Size size = in.disparity.size();
  out.disparity.create(size, CV_32F);
  out.confidence.create(size, CV_32F);
  out.sigmaPx.create(size, CV_32F);
  out.disparity = cv::Scalar(NAN);
  out.confidence = cv::Scalar(0);
  out.sigmaPx = cv::Scalar(INFINITY);
  // Height grows with d·sign(s·Zc) (h = Zc·d / (s + d)): the key that picks the nearest surface.
  const float nearer = (shiftPx > 0) == (zc > 0) ? 1.0f : -1.0f;
  const double s = shiftPx;
  const int rows = size.height, cols = size.width;
  for (int v = 0; v + 1 < rows; ++v) {
    const float *d0 = in.disparity.ptr<float>(v), *d1 = in.disparity.ptr<float>(v + 1);
    const float *c0 = in.confidence.ptr<float>(v), *c1 = in.confidence.ptr<float>(v + 1);
    const float *s0 = in.sigmaPx.ptr<float>(v), *s1 = in.sigmaPx.ptr<float>(v + 1);
    for (int u = 0; u < cols; ++u) {
      if (!std::isfinite(d0[u]) || !std::isfinite(d1[u]) || !(c0[u] > 0.0f) || !(c1[u] > 0.0f)) continue;
      const double p0 = v + s + d0[u], p1 = v + 1 + s + d1[u]; // target rows of the two pixels
      const double span = p1 - p0;
      if (!(span > 0.0) || span > kMaxStretch) continue;
      // Target rows w in [p0, p1], both ends: a segment's last pixel is kept where the next interval is
      // a gap or a fold (a row two intervals share gets the same value from both).
      const int wLo = std::max(0, static_cast<int>(std::ceil(p0)));
      const int wHi = std::min(rows - 1, static_cast<int>(std::floor(p1)));
      for (int w = wLo; w <= wHi; ++w) {
        const auto t = static_cast<float>((w - p0) / span);
        const float d = (1.0f - t) * d0[u] + t * d1[u];
        float &od = out.disparity.at<float>(w, u);
        if (std::isfinite(od) && -od * nearer >= d * nearer) continue; // a nearer surface is already there
        od = -d;
        out.confidence.at<float>(w, u) = (1.0f - t) * c0[u] + t * c1[u];
        out.sigmaPx.at<float>(w, u) = (1.0f - t) * s0[u] + t * s1[u];
      }
    }
  }
}

void LightStack::mirror(const PairJob &fwd, PairJob &rev) const {
  rev.shiftPx = -fwd.shiftPx;
  rev.matched = fwd.matched;
  rev.chunkLo = fwd.chunkLo;
  if (fwd.matched) mirrorEstimate(fwd.est, fwd.shiftPx, geometry_.optics.zc(), rev.est);
}

void LightStack::flush(const Sink &sink) {
  while (count_ > 0) retireFront(sink);
}

void LightStack::prediction(const Slot &slot, double shiftPx, std::vector<float> &sample, cv::Mat &pred) const {
  const int cols = slot.image.cols;
  pred.create(slot.chunkRows, cols, CV_32F);
  // Holes in the running estimate, and the chunk's context rows outside the band, are predicted from the
  // band's median height.
  sample.clear();
  for (int v = 0; v < slot.sw.rows; v += 3) {
    const float *w = slot.sw.ptr<float>(v);
    const float *wh = slot.swh.ptr<float>(v);
    for (int u = 0; u < cols; u += 3) {
      if (w[u] > 0) sample.push_back(wh[u] / w[u]);
    }
  }
  float fill = 0.0f;
  if (!sample.empty()) {
    auto mid = sample.begin() + static_cast<std::ptrdiff_t>(sample.size() / 2);
    std::nth_element(sample.begin(), mid, sample.end());
    fill = *mid;
  }
  const Optics &optics = geometry_.optics;
  const auto fillPx = static_cast<float>(optics.disparityFromHeight(fill, shiftPx));
  const bool telecentric = optics.telecentric();
  const double z = optics.zc();
  for (int r = 0; r < slot.chunkRows; ++r) {
    float *p = pred.ptr<float>(r);
    const int b = slot.chunkLo + r - slot.bandLo; // accumulator row
    if (b < 0 || b >= slot.sw.rows || telecentric) {
      std::fill(p, p + cols, fillPx);
      continue;
    }
    predictionRow(slot.sw.ptr<float>(b), slot.swh.ptr<float>(b), cols, fill, shiftPx, z, p);
  }
}

void LightStack::matchInto(PairJob &job, const Slot &ref, const Slot &tgt, bool cascadeRoot) const {
  const Optics &optics = geometry_.optics;
  job.shiftPx = (tgt.record.transportMm - ref.record.transportMm) / optics.pixelPitchMm;
  job.chunkLo = ref.chunkLo;
  // No baseline (the stage did not move), or no band to match.
  job.matched = std::abs(job.shiftPx) >= 0.5 && ref.chunkRows > 0;
  if (!job.matched) return;
  int lo, hi;
  const cv::Mat *pred = nullptr;
  RootSearch root;
  if (cascadeRoot) {
    // The whole height range: at once when it fits the fine window, else coarse to fine (core/root_search.h).
    const double d0 = optics.disparityFromHeight(geometry_.rootMinMm, job.shiftPx);
    const double d1 = optics.disparityFromHeight(geometry_.rootMaxMm, job.shiftPx);
    root = planRootSearch(std::min(d0, d1), std::max(d0, d1), params_.match.searchPx);
    lo = root.lo;
    hi = root.hi;
  } else {
    prediction(ref, job.shiftPx, job.sample, job.pred);
    pred = &job.pred;
    lo = -params_.match.cascadeRadiusPx;
    hi = params_.match.cascadeRadiusPx;
  }
  // The reference chunk, and the target rows where the baseline puts it (kept inside the frame; the
  // shift the matcher sees is relative to them, the disparity is not).
  const int rows = ref.image.rows, n = ref.chunkRows;
  const int t0 = std::clamp(ref.chunkLo + static_cast<int>(std::lround(job.shiftPx)), 0, rows - n);
  const cv::Range refRows(ref.chunkLo, ref.chunkLo + n), tgtRows(t0, t0 + n);
  const double shift = job.shiftPx - (t0 - ref.chunkLo);
  cv::Mat coarsePred; // a header onto the coarse root's own buffer: job.pred keeps the cascade's memory
  if (root.factor > 1) {
    job.coarse.predict(ref.image.rowRange(refRows), tgt.image.rowRange(tgtRows), shift, root, coarsePred);
    if (!coarsePred.empty()) pred = &coarsePred;
  }
  job.matcher.match(ref.image.rowRange(refRows), ref.gradV, tgt.image.rowRange(tgtRows), shift,
                    pred ? *pred : cv::Mat(), lo, hi, job.est);
}

void LightStack::accumulate(Slot &ref, const PairJob &job) {
  if (!job.matched) return;
  ++pairs_;
  const Optics &optics = geometry_.optics;
  const double shiftPx = job.shiftPx;
  const PairEstimate &est = job.est;

  // Aggregate in height space (DESIGN §4.3) with weight confidence · precision, where precision is
  // (σ_ref / σ_h)², σ_h the disparity σ propagated through h = Zc·d / (ΔT/p + d).
  const HeightModel model{
      .zc = optics.zc(),
      .shiftPx = shiftPx,
      .hLo = std::min(geometry_.rootMinMm, geometry_.hMinMm - 0.25 * (geometry_.hMaxMm - geometry_.hMinMm)),
      .hHi = std::max(geometry_.rootMaxMm, geometry_.hMaxMm + 0.25 * (geometry_.hMaxMm - geometry_.hMinMm)),
      .sigmaFloor = 1e-3 * geometry_.sigmaRefMm,
      .sref2 = geometry_.sigmaRefMm * geometry_.sigmaRefMm};
  // The band's rows of the chunk (the rest is context).
  for (int v = ref.bandLo; v < ref.bandHi; ++v) {
    const int e = v - job.chunkLo, b = v - ref.bandLo;
    accumulateRow(est.disparity.ptr<float>(e), est.confidence.ptr<float>(e), est.sigmaPx.ptr<float>(e),
                  ref.image.cols, model, ref.sw.ptr<float>(b), ref.swh.ptr<float>(b), ref.swh2.ptr<float>(b),
                  ref.swc.ptr<float>(b));
  }
  rowsMatched_ += static_cast<uint64_t>(est.disparity.rows);
  ref.any = true;
}

void LightStack::complete(Slot &slot, const Sink &sink) {
  FrameEstimate &e = estimate_;
  e.record = slot.record;
  e.firstRow = slot.bandLo;
  e.image = slot.image.rowRange(slot.bandLo, slot.bandHi);
  const cv::Size size(slot.image.cols, slot.bandHi - slot.bandLo);
  e.height = rowsOf(estHeightBuf_, size.height, size.width);
  e.confidence = rowsOf(estConfBuf_, size.height, size.width);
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
