#include "core/matcher.h"

#include <algorithm>
#include <bit>
#include <cmath>
#include <cstdint>
#include <cstring>
#include <limits>
#include <type_traits>

#include <opencv2/imgproc.hpp>

#include "core/box_filter.h"
#include "core/matcher_kernels.h"
#include "core/simd_clones.h"

namespace ici {
using namespace matcher_kernels; // the row loops (core/matcher_kernels.h)
namespace {

// Noise floor (normalised intensity): below half an 8-bit grey level the residual is dominated by
// interpolation error, and a smaller sigma would call every sub-pixel residual implausible.
constexpr double kMinNoiseSigma = 0.5 / 255.0;

// Robust standard deviation of a residual image (MAD · 1.4826), from a strided sample (scratch reused).
double robustSigma(const cv::Mat &err, std::vector<float> &sample, std::vector<uint32_t> &hist,
                   std::vector<float> &bucket) {
  sample.clear();
  const float *p = err.ptr<float>();
  for (size_t i = 0; i < err.total(); i += 7) {
    if (std::isfinite(p[i])) sample.push_back(std::abs(p[i]));
  }
  if (sample.empty()) return kMinNoiseSigma;
  return 1.4826 * static_cast<double>(kthSmallest(sample, sample.size() / 2, hist, bucket));
}

// The integer search in fixed point (DESIGN §4.2's window cost, issue 6's kernel). Normalised
// intensities become integers (· qScale), the absolute differences 16-bit, and the window sums exact
// integers: 16-bit where the largest window cannot overflow them, else 32-bit. Being exact, the sums
// do not depend on the order they are formed in, so the streamed search (running sums down the rows)
// and the reference (every window summed afresh) agree to the bit by construction.
constexpr int kMaxScale = 4096;  // finer than any camera's grey levels after normalisation
constexpr int kMinScale16 = 512; // below this, use 32-bit sums with kMaxScale instead
constexpr int kMaxSpan = 32;     // shiftable-window span: windows up to 41 (config) give 21

} // namespace

// Everything a PairMatcher keeps between calls (its scratch, sized at the first call and reused) and the
// steps of match over it: the integer search (quantize, then searchDirect or searchStreamed), then the
// refinement (startChannel, channelRow) and the fusion.
struct PairMatcher::State {
  explicit State(const MatchParams &params) : params_(params) {}

  void match(const cv::Mat &ref, const cv::Mat &refGradV, const cv::Mat &tgt, double shiftPx, const cv::Mat &prediction,
             int lo, int hi, PairEstimate &out);
  void search(const cv::Mat &ref, const cv::Mat &tgt, double shiftPx, const cv::Mat &prediction, int lo, int hi);

  // One channel and offset of the streamed integer search: its window filters' state.
  struct CostStream {
    int r = 0, k = 1;            // window half side; span of the shiftable-window minimum (1 = none)
    int ringK = 0;               // rows in the ring of key rows (a power of two)
    std::vector<uint16_t> col16; // vertical window sums of the difference, one padded row (paddedRow;
    std::vector<uint32_t> col32; // its first r border columns reflected), 16 bits where they cannot
                                 // overflow
    cv::Mat cost;                // ring of key rows after the minimum's horizontal pass (t & (ringK − 1))
    int cFirst = 0, cNext = 0;   // first key row of the band; next key row
  };
  // One row band's state of the streamed search (its streams, rings and row buffers).
  struct SearchBand {
    std::vector<CostStream> streams; // [channel · nOff + offset]
    cv::Mat diffRing, okRing;        // per offset, a ring of difference and validity rows
    std::vector<uint8_t> rowMissing; // per offset and row: how many pixels lack a partner
    std::vector<int> diffNext;       // ... next row of each offset's ring
    cv::Mat rowKey;                  // one key row before the minimum (padded)
    std::vector<uint16_t> part16;    // partial horizontal sums of one row (windowRow9)
    std::vector<uint32_t> part32;
    std::vector<int> count;                  // valid pixels per window, one row
    cv::Mat finalRows;                       // final key rows of one block, every channel and offset
    std::vector<const uint16_t *> finalAt16; // ... and where each is (a ring row or finalRows)
    std::vector<const uint32_t *> finalAt32;
    std::vector<const uint16_t *> costRows16; // the final key rows of one row, per offset
    std::vector<const uint32_t *> costRows32;
  };
  // The integer search's inputs in fixed point (quantize): the reference and the target already
  // interpolated at the shift's fraction, so that every integer offset is a whole-row shift of it.
  void quantize(const cv::Mat &ref, const cv::Mat &tgt, float shift, const cv::Mat &prediction);
  // One row of quantized absolute differences of the reference row v against the target at offset r
  // (relative to the rounded prediction, if any), with its validity; returns how many pixels lack a
  // partner: none, some or all of them (RowMissing).
  uint8_t diffRow(int v, int r, bool havePred, uint16_t *d, uint8_t *ok) const;
  template <class Sum> void searchDirect(int lo, int nOff, bool havePred);
  template <class Sum> void searchStreamed(int lo, int nOff, bool havePred);
  // Output rows [vBegin, vEnd) of the streamed search, with one band's state.
  template <class Sum> void searchBand(SearchBand &band, int lo, int nOff, bool havePred, int vBegin, int vEnd);
  // scalar: every column by the one-pixel code (the reference), else most of them in vector registers.
  template <class Key>
  void searchRow(int c, int v, const Key *const *cp, int nOff, int cols, int lo, bool havePred, bool scalar);
  template <class Key>
  static std::vector<const Key *> &rowPointers(std::vector<const uint16_t *> &a, std::vector<const uint32_t *> &b) {
    if constexpr (sizeof(Key) == 2)
      return a;
    else
      return b;
  }

  bool costVolume_ = false;
  // Fixed point: normalised intensity · qScale_ (see quantize).
  int qScale_ = 0;
  bool qWide_ = false;                       // window sums need 32 bits
  int qShift_ = 0, qLast_ = 0;               // floor(shift); last target row a partner can be (the row below
                                             // it is interpolated with when the fraction is > 0)
  cv::Mat refQ_, tgtQ_;                      // CV_16U
  cv::Mat refOk_, tgtOk_;                    // CV_8U: finite
  std::vector<uint8_t> refRowOk_, tgtRowOk_; // ... in the whole row
  cv::Mat predQ_;                            // CV_32S: the prediction rounded to whole pixels
  std::vector<int32_t> zeroRow_;
  std::vector<int> colReflect_;   // reflected column indices
  std::vector<SearchBand> bands_; // the streamed search's state, per row band
  int searchBands_ = 1;
  cv::Mat diffImg_, okImg_; // the reference search: one offset's differences

  MatchParams params_;
  double noiseSigma_ = 0.0;
  // Scratch, reused between calls.
  std::vector<float> warped_; // one row of the warped target
  cv::Mat err_, prod_, g2_, e2_, fused_;
  std::vector<cv::Mat> hess_, resid_; // per channel, the last iteration's Σg² and Σe² means
  std::vector<float> sample_;
  std::vector<uint32_t> sampleHist_; // robustSigma's scratch
  std::vector<float> sampleBucket_;
  // One channel of the refinement, streamed row by row (startChannel, then channelRow for each row).
  struct Channel {
    int side = 0, reach = 0; // window; the shiftable-window choice's reach (0: none)
    int cols = 0;
    bool last = false;                  // the last iteration (Σg² and Σe² kept as planes)
    int next = 0;                       // the next row whose sums are made
    WindowFilter prod, hess, res;       // Σ(g·e + g²·f), Σg², Σe²
    std::vector<float> rowHess, rowSol; // one row of Σg² (not the last iteration), of solutions (no choice)
    std::vector<float> resRing, solRing, minRing, minSolRing;           // the choice's rings of 2·reach + 1 rows
    [[nodiscard]] float *slot(std::vector<float> &ring, int v) const;   // row v's slot
    [[nodiscard]] float *padded(std::vector<float> &ring, int v) const; // ... aligned, with kPad border
  };
  void startChannel(int c, bool last, int cols);
  void channelSums(int c, int w, float *q, float *res);
  void channelRow(int c, int v);
  std::vector<Channel> chan_;
  std::vector<const float *> rowDisp_, rowConf_; // one row of every channel's disparity and confidence
  std::vector<std::vector<cv::Mat>> costs_;      // [channel][offset]
  std::vector<cv::Mat> disp_, conf_;
  std::vector<float *> dispAt_; // per channel: the planes above by element index
  std::vector<const float *> confAt_, hessAt_, residAt_;
  std::vector<float> areaOf_; // per channel: window area (pixels)
};

void gradientV(const cv::Mat &image, cv::Mat &grad) {
  CV_Assert(image.type() == CV_32F);
  grad.create(image.size(), CV_32F);
  const int rows = image.rows;
  const int cols = image.cols;
  for (int v = 0; v < rows; ++v) {
    const float *up = image.ptr<float>(std::max(v - 1, 0));
    const float *dn = image.ptr<float>(std::min(v + 1, rows - 1));
    const float scale = (v == 0 || v == rows - 1) ? 1.0f : 0.5f;
    float *g = grad.ptr<float>(v);
    for (int u = 0; u < cols; ++u) g[u] = (dn[u] - up[u]) * scale;
  }
}

PairMatcher::PairMatcher(const MatchParams &params) : s_(std::make_unique<State>(params)) {}
PairMatcher::~PairMatcher() = default;
PairMatcher::PairMatcher(PairMatcher &&) noexcept = default;
PairMatcher &PairMatcher::operator=(PairMatcher &&) noexcept = default;

void PairMatcher::match(const cv::Mat &ref, const cv::Mat &refGradV, const cv::Mat &tgt, double shiftPx,
                        const cv::Mat &prediction, int lo, int hi, PairEstimate &out) {
  s_->match(ref, refGradV, tgt, shiftPx, prediction, lo, hi, out);
}

void PairMatcher::search(const cv::Mat &ref, const cv::Mat &tgt, double shiftPx, const cv::Mat &prediction, int lo,
                         int hi) {
  s_->search(ref, tgt, shiftPx, prediction, lo, hi);
}

const cv::Mat &PairMatcher::searchDisparity(int c) const { return s_->disp_[static_cast<size_t>(c)]; }
const cv::Mat &PairMatcher::searchConfidence(int c) const { return s_->conf_[static_cast<size_t>(c)]; }
double PairMatcher::lastNoiseSigma() const { return s_->noiseSigma_; }
void PairMatcher::useCostVolume(bool on) { s_->costVolume_ = on; }
void PairMatcher::setSearchBands(int n) { s_->searchBands_ = std::max(1, n); }

// The integer search's decision for one row of channel c, from the final keys cp[o] of its nOff offsets
// (decideRow16, then decideRowScalar for the columns it leaves).
template <class Key>
void PairMatcher::State::searchRow(int c, int v, const Key *const *cp, int nOff, int cols, int lo, bool havePred,
                                   bool scalar) {
  const Decision k{.lo = lo,
                   .minDistinct = static_cast<float>(params_.minDistinctiveness),
                   .distinctRange = static_cast<float>(params_.distinctivenessRange)};
  float *dp = disp_[static_cast<size_t>(c)].ptr<float>(v);
  float *qp = conf_[static_cast<size_t>(c)].ptr<float>(v);
  const int32_t *pq = havePred ? predQ_.ptr<int32_t>(v) : zeroRow_.data();
  int from = 0;
  if constexpr (sizeof(Key) == 2) from = scalar ? 0 : decideRow16(cp, nOff, cols, pq, k, dp, qp);
  decideRowScalar(cp, nOff, from, cols, pq, k, dp, qp);
}

// The fixed-point inputs: refQ = ref · qScale, tgtQ(j) = the target at row j + the shift's fraction t
// (linear interpolation along v), so that the partner of row v at integer offset r is the whole row
// v + floor(shift) + r of tgtQ. With a prediction p, offsets are relative to round(p), per pixel.
// qScale is as fine as the 16-bit window sums allow for the largest window (809 for 9×9: about 3
// steps per 8-bit grey level), or 4096 with 32-bit sums for windows larger than 11×11.
void PairMatcher::State::quantize(const cv::Mat &ref, const cv::Mat &tgt, float shift, const cv::Mat &prediction) {
  const int rows = ref.rows;
  const int cols = ref.cols;
  int maxArea = 1;
  for (const int side : params_.windows) maxArea = std::max(maxArea, side * side);
  qWide_ = 65535 / maxArea < kMinScale16;
  qScale_ = qWide_ ? kMaxScale : std::min(kMaxScale, 65535 / maxArea);
  const auto scale = static_cast<float>(qScale_);
  const float whole = std::floor(shift);
  qShift_ = static_cast<int>(whole);
  const float t = shift - whole;
  qLast_ = t > 0.0f ? rows - 2 : rows - 1; // the last row has no row below it to interpolate with
  refQ_.create(rows, cols, CV_16U);
  tgtQ_.create(rows, cols, CV_16U);
  refOk_.create(rows, cols, CV_8U);
  tgtOk_.create(rows, cols, CV_8U);
  refRowOk_.assign(static_cast<size_t>(rows), 1);
  tgtRowOk_.assign(static_cast<size_t>(rows), 1);
  zeroRow_.assign(static_cast<size_t>(cols), 0);
  const bool havePred = !prediction.empty();
  if (havePred) {
    CV_Assert(prediction.type() == CV_32F && prediction.size() == ref.size());
    predQ_.create(rows, cols, CV_32S);
  }
  auto quantizeRows = [&](int vBegin, int vEnd) {
    for (int v = vBegin; v < vEnd; ++v) {
      const float *a = ref.ptr<float>(v);
      const float *b0 = tgt.ptr<float>(v);
      const float *b1 = tgt.ptr<float>(std::min(v + 1, rows - 1));
      uint16_t *aq = refQ_.ptr<uint16_t>(v);
      uint16_t *bq = tgtQ_.ptr<uint16_t>(v);
      // Without a prediction the masks are read only in rows that lack partners (diffRow): they are
      // written below where some row does.
      uint8_t *ak = havePred ? refOk_.ptr<uint8_t>(v) : nullptr;
      uint8_t *bk = havePred ? tgtOk_.ptr<uint8_t>(v) : nullptr;
      const int all = quantizeRow(a, b0, b1, t, scale, aq, bq, ak, bk, cols);
      refRowOk_[static_cast<size_t>(v)] = static_cast<uint8_t>(all & 1);
      tgtRowOk_[static_cast<size_t>(v)] = static_cast<uint8_t>(all >> 1);
      if (!havePred) continue;
      const float *p = prediction.ptr<float>(v);
      int32_t *q = predQ_.ptr<int32_t>(v);
      for (int u = 0; u < cols; ++u)
        q[u] = std::abs(p[u]) < 1e6f ? static_cast<int32_t>(std::lround(p[u])) : kNoPartner;
    }
  };
  if (searchBands_ == 1)
    quantizeRows(0, rows);
  else
    cv::parallel_for_(
        cv::Range(0, rows), [&](const cv::Range &range) { quantizeRows(range.start, range.end); }, searchBands_);
  if (havePred) return;
  // Some pixel lacks a value: diffRow then reads the masks of that row and of the rows it pairs with, so
  // all are written (1 throughout in the rows that are whole).
  const auto allOk = [](const std::vector<uint8_t> &ok) { return std::find(ok.begin(), ok.end(), 0) == ok.end(); };
  if (allOk(refRowOk_) && allOk(tgtRowOk_)) return;
  for (int v = 0; v < rows; ++v) {
    const size_t i = static_cast<size_t>(v);
    if (refRowOk_[i] && tgtRowOk_[i]) {
      std::fill_n(refOk_.ptr<uint8_t>(v), cols, uint8_t{1});
      std::fill_n(tgtOk_.ptr<uint8_t>(v), cols, uint8_t{1});
      continue;
    }
    quantizeRow(ref.ptr<float>(v), tgt.ptr<float>(v), tgt.ptr<float>(std::min(v + 1, rows - 1)), t, scale,
                refQ_.ptr<uint16_t>(v), tgtQ_.ptr<uint16_t>(v), refOk_.ptr<uint8_t>(v), tgtOk_.ptr<uint8_t>(v), cols);
  }
}

uint8_t PairMatcher::State::diffRow(int v, int r, bool havePred, uint16_t *d, uint8_t *ok) const {
  const int cols = refQ_.cols;
  const int base = v + qShift_ + r;
  const uint16_t *a = refQ_.ptr<uint16_t>(v);
  if (!havePred) {
    if (base < 0 || base > qLast_) { // the whole partner row lies outside the target
      std::fill_n(d, cols, uint16_t{0});
      std::fill_n(ok, cols, uint8_t{0});
      return kAllMissing;
    }
    if (refRowOk_[static_cast<size_t>(v)] && tgtRowOk_[static_cast<size_t>(base)]) {
      diffRowFull(a, tgtQ_.ptr<uint16_t>(base), d, cols, qScale_);
      return kNoneMissing;
    }
  }
  const int32_t *pq = havePred ? predQ_.ptr<int32_t>(v) : zeroRow_.data();
  return diffRowGather(a, refOk_.ptr<uint8_t>(v), tgtQ_.ptr<uint16_t>(), tgtOk_.ptr<uint8_t>(), tgtQ_.step1(), pq,
                       base, qLast_, d, ok, cols, qScale_);
}

// The reference integer search: every offset's key image of every channel, each window summed afresh
// over its reflected pixels and each shiftable-window minimum taken over its whole window (no running
// sums, no separable passes), kept whole (nCh · nOff images), and every column decided by the scalar code.
template <class Sum> void PairMatcher::State::searchDirect(int lo, int nOff, bool havePred) {
  const int rows = refQ_.rows;
  const int cols = refQ_.cols;
  const int nCh = static_cast<int>(params_.windows.size());
  const int type = sizeof(Sum) == 2 ? CV_16U : CV_32S; // (32-bit keys stored as their bits)
  costs_.resize(static_cast<size_t>(nCh));
  for (auto &c : costs_) { // grow only: the cascade root searches more offsets than the rest
    if (c.size() < static_cast<size_t>(nOff)) c.resize(static_cast<size_t>(nOff));
  }
  diffImg_.create(rows, cols, CV_16U);
  okImg_.create(rows, cols, CV_8U);
  cv::Mat keys(rows, cols, type);
  std::vector<uint8_t> bad(static_cast<size_t>(rows));
  for (int o = 0; o < nOff; ++o) {
    for (int v = 0; v < rows; ++v) {
      const uint8_t b = diffRow(v, lo + o, havePred, diffImg_.ptr<uint16_t>(v), okImg_.ptr<uint8_t>(v));
      if (b == kNoneMissing) std::fill_n(okImg_.ptr<uint8_t>(v), cols, uint8_t{1});
      bad[static_cast<size_t>(v)] = b;
    }
    for (int c = 0; c < nCh; ++c) {
      const int side = params_.windows[static_cast<size_t>(c)];
      const int r = side / 2;
      const int area = side * side;
      const auto invalid = static_cast<Sum>(area * qScale_);
      for (int v = 0; v < rows; ++v) {
        bool anyBad = false;
        for (int i = -r; i <= r; ++i) anyBad |= bad[static_cast<size_t>(reflectIndex(v + i, rows))] != 0;
        Sum *kp = keys.ptr<Sum>(v);
        for (int u = 0; u < cols; ++u) {
          uint64_t sum = 0;
          int n = 0;
          for (int i = -r; i <= r; ++i) {
            const int vv = reflectIndex(v + i, rows);
            for (int j = -r; j <= r; ++j) {
              const int uu = reflectIndex(u + j, cols);
              sum += diffImg_.ptr<uint16_t>(vv)[uu];
              n += okImg_.ptr<uint8_t>(vv)[uu];
            }
          }
          CV_Assert(sum <= std::numeric_limits<Sum>::max());
          const auto s = static_cast<Sum>(sum);
          kp[u] = anyBad ? partialKey<Sum>(s, n, okImg_.ptr<uint8_t>(v)[u] != 0, area, invalid) : s;
        }
      }
      // Shiftable windows: each pixel takes the best of the windows that contain it, not only the one
      // centred on it, so a window straddling a height discontinuity does not drag the pixels on the
      // far side to the near side's disparity ("foreground fattening"). A minimum over the k × k window
      // centres around the pixel (anchored at k/2, cut at the image's border) is exactly that.
      cv::Mat &cost = costs_[static_cast<size_t>(c)][static_cast<size_t>(o)];
      cost.create(rows, cols, type);
      const int k = params_.shiftableWindows && side >= 5 ? side / 2 + 1 : 1;
      const int a = k / 2;
      for (int v = 0; v < rows; ++v)
        for (int u = 0; u < cols; ++u) {
          Sum m = std::numeric_limits<Sum>::max();
          for (int vv = std::max(0, v - a); vv <= std::min(rows - 1, v - a + k - 1); ++vv)
            for (int uu = std::max(0, u - a); uu <= std::min(cols - 1, u - a + k - 1); ++uu)
              m = std::min(m, keys.ptr<Sum>(vv)[uu]);
          cost.ptr<Sum>(v)[u] = m;
        }
    }
  }
  std::vector<const Sum *> rowsOf(static_cast<size_t>(nOff));
  for (int c = 0; c < nCh; ++c) {
    for (int v = 0; v < rows; ++v) {
      for (int o = 0; o < nOff; ++o)
        rowsOf[static_cast<size_t>(o)] = costs_[static_cast<size_t>(c)][static_cast<size_t>(o)].ptr<Sum>(v);
      searchRow(c, v, rowsOf.data(), nOff, cols, lo, havePred, true); // every column one by one
    }
  }
}

// The streamed search, in row bands searched side by side (setSearchBands; one band: in this thread).
// Each band starts its window sums afresh at its first rows, and sums are exact, so the bands' rows are
// those of one band bit for bit.
template <class Sum> void PairMatcher::State::searchStreamed(int lo, int nOff, bool havePred) {
  const int rows = refQ_.rows;
  const int cols = refQ_.cols;
  int rMax = 0;
  for (const int side : params_.windows) rMax = std::max(rMax, side / 2);
  colReflect_.resize(static_cast<size_t>(cols + 2 * rMax + 2));
  for (int i = -rMax - 1; i <= cols + rMax; ++i)
    colReflect_[static_cast<size_t>(i + rMax + 1)] = reflectIndex(i, cols);
  // Bands of at least kMinBandRows rows: a band re-sums about a window's height of rows above it.
  constexpr int kMinBandRows = 32;
  const int n = std::clamp(rows / kMinBandRows, 1, searchBands_);
  if (bands_.size() < static_cast<size_t>(n)) bands_.resize(static_cast<size_t>(n));
  auto bandRows = [&](int b) { return rows * b / n; };
  if (n == 1) {
    searchBand<Sum>(bands_[0], lo, nOff, havePred, 0, rows);
    return;
  }
  cv::parallel_for_(
      cv::Range(0, n),
      [&](const cv::Range &range) {
        for (int b = range.start; b < range.end; ++b)
          searchBand<Sum>(bands_[static_cast<size_t>(b)], lo, nOff, havePred, bandRows(b), bandRows(b + 1));
      },
      n);
}

// The streamed integer search: the same values as searchDirect (test Matcher.TheStreamedSearchEqualsTheCostVolume)
// with row rings in place of the cost images. Per offset, a ring of difference and validity rows, shared
// by every window channel; per channel and offset (a CostStream), one row of vertical window sums carried
// from row to row, and a ring of key rows after the horizontal pass of the shiftable-window minimum.
// Blocks of kBlock output rows go through every stream in turn, so each stream's rings stay in cache.
// The valid part of a window is counted only for rows whose window holds a pixel without a partner
// (elsewhere the count is the area, and the key the window's sum). Output rows [vBegin, vEnd) only: the
// streams start at the first rows those need.
template <class Sum>
void PairMatcher::State::searchBand(SearchBand &B, int lo, int nOff, bool havePred, int vBegin, int vEnd) {
  constexpr int kBlock = 8;
  const int rows = refQ_.rows;
  const int cols = refQ_.cols;
  const int nCh = static_cast<int>(params_.windows.size());
  const int type = sizeof(Sum) == 2 ? CV_16U : CV_32S; // (32-bit keys stored as their bits)
  int rMax = 0, kMax = 1;
  for (const int side : params_.windows) {
    rMax = std::max(rMax, side / 2);
    kMax = std::max(kMax, side / 2 + 1);
  }
  // Ring sizes: a stream looks ahead by at most its window's half plus the minimum's span and looks back
  // as far; the ring covers both with room to spare. Every read checks that its row is still in its ring.
  // Buffers only grow: the cascade root searches more offsets than the rest, and the per-frame path must
  // not allocate once warm (test SteadyState.PerFramePathAllocatesNothing).
  // Powers of two, so that a row's place in its ring is a mask, not a division (several per row).
  const int ringA = static_cast<int>(std::bit_ceil(static_cast<unsigned>(2 * (rMax + kMax) + 2 * kBlock + 16)));
  if (B.diffRing.rows < nOff * ringA || B.diffRing.cols != cols) {
    B.diffRing.create(nOff * ringA, cols, CV_16U);
    B.okRing.create(nOff * ringA, cols, CV_8U);
  }
  B.rowMissing.assign(static_cast<size_t>(nOff) * static_cast<size_t>(rows), 0);
  // The band's first rows: the first key row its first final row needs (per stream: vBegin − k/2), and
  // the first difference row that one needs; rows above are not made.
  const int dFirst = std::max(0, vBegin - kMax / 2 - rMax);
  B.diffNext.assign(static_cast<size_t>(nOff), dFirst);
  const int *colAt = colReflect_.data() + rMax + 1; // (made by searchStreamed)
  if (B.streams.size() < static_cast<size_t>(nCh * nOff)) B.streams.resize(static_cast<size_t>(nCh * nOff));
  for (int c = 0; c < nCh; ++c) {
    const int side = params_.windows[static_cast<size_t>(c)];
    const int k = params_.shiftableWindows && side >= 5 ? side / 2 + 1 : 1;
    for (int o = 0; o < nOff; ++o) {
      CostStream &st = B.streams[static_cast<size_t>(c * nOff + o)];
      st.r = side / 2;
      st.k = k;
      // The same ring size for every stream, so a stream's ring fits whichever channel it serves next.
      st.ringK = static_cast<int>(std::bit_ceil(static_cast<unsigned>(kMax + kBlock + 2)));
      if constexpr (sizeof(Sum) == 2)
        st.col16.resize(paddedSize<uint16_t>(cols));
      else
        st.col32.resize(paddedSize<uint32_t>(cols));
      st.cost.create(st.ringK, cols, type);
      st.cFirst = st.cNext = std::max(0, vBegin - k / 2);
    }
  }
  // One key row before the minimum, padded with the largest key (WindowFilter::rowMinPadded); keys go
  // there, never onto the border, whenever the span k > 1.
  B.rowKey.create(1, cols + 2 * kPad, type);
  B.rowKey.setTo(cv::Scalar::all(sizeof(Sum) == 2 ? 65535.0 : -1.0)); // (CV_32S: −1 is 2^32 − 1 unsigned)
  B.part16.resize(paddedSize<uint16_t>(cols));
  B.part32.resize(paddedSize<uint32_t>(cols));
  B.count.resize(static_cast<size_t>(cols));
  if (B.finalRows.rows < nCh * nOff * kBlock || B.finalRows.cols != cols || B.finalRows.type() != type)
    B.finalRows.create(nCh * nOff * kBlock, cols, type);
  std::vector<const Sum *> &finalAt = rowPointers<Sum>(B.finalAt16, B.finalAt32);
  std::vector<const Sum *> &costRows = rowPointers<Sum>(B.costRows16, B.costRows32);
  finalAt.resize(static_cast<size_t>(nCh * nOff * kBlock));

  auto ringRow = [](int next, int ring, int t) {
    CV_Assert(t < next && t >= next - ring); // the row was made and is still in its ring
    return t & (ring - 1); // (rings are powers of two; t ≥ 0)
  };
  auto at = [&](int o, int t) { return o * ringA + ringRow(B.diffNext[static_cast<size_t>(o)], ringA, t); };
  auto diffOf = [&](int o, int t) { return B.diffRing.ptr<uint16_t>(at(o, t)); };
  auto okOf = [&](int o, int t) { return B.okRing.ptr<uint8_t>(at(o, t)); };
  auto missing = [&](int o, int t) { // (kept for every row: no ring arithmetic on this frequent test)
    CV_DbgAssert(t < B.diffNext[static_cast<size_t>(o)]);
    return B.rowMissing[static_cast<size_t>(o) * static_cast<size_t>(rows) + static_cast<size_t>(t)];
  };
  auto bad = [&](int o, int t) { return missing(o, t) != kNoneMissing; };
  // Difference and validity rows of offset o up to row t.
  auto ensureDiff = [&](int o, int t) {
    for (int &next = B.diffNext[static_cast<size_t>(o)]; next <= t; ++next) {
      const int row = o * ringA + (next & (ringA - 1));
      B.rowMissing[static_cast<size_t>(o) * static_cast<size_t>(rows) + static_cast<size_t>(next)] =
          diffRow(next, lo + o, havePred, B.diffRing.ptr<uint16_t>(row), B.okRing.ptr<uint8_t>(row));
    }
  };
  // Key rows of stream (c, o) up to row t: the vertical window sums, the horizontal ones (with the
  // valid part's count where a row of the window lacks partners), then the horizontal pass of the
  // shiftable-window minimum.
  auto ensureCost = [&](CostStream &st, int o, int t) {
    const int r = st.r;
    const int side = 2 * r + 1;
    const int area = side * side;
    const auto invalid = static_cast<Sum>(area * qScale_);
    Sum *col = nullptr;
    if constexpr (sizeof(Sum) == 2)
      col = paddedRow(st.col16);
    else
      col = paddedRow(st.col32);
    Sum *kr = B.rowKey.ptr<Sum>() + kPad; // (padded: the minimum's horizontal pass reads its border)
    Sum *part = nullptr;
    if constexpr (sizeof(Sum) == 2)
      part = paddedRow(B.part16);
    else
      part = paddedRow(B.part32);
    while (st.cNext <= t) {
      const int v = st.cNext;
      ensureDiff(o, std::min(v + r, rows - 1));
      const uint16_t *add = nullptr, *sub = nullptr;
      if (v == st.cFirst) { // the band's first key row: its window's rows summed afresh
        std::fill_n(col, cols, Sum{0});
        for (int i = -r; i <= r; ++i) columnAddOf(col, diffOf(o, reflectIndex(v + i, rows)), cols);
      } else {
        add = diffOf(o, reflectIndex(v + r, rows));
        sub = diffOf(o, reflectIndex(v - r - 1, rows));
      }
      bool anyBad = false;
      for (int i = -r; i <= r && !anyBad; ++i) anyBad = bad(o, reflectIndex(v + i, rows));
      Sum *dst = st.cost.ptr<Sum>(v & (st.ringK - 1));
      Sum *keys = st.k > 1 ? kr : dst; // before the minimum's horizontal pass
      streamRowOf(col, add, sub, colAt, cols, r, st.k, anyBad, keys, dst, part);
      if (anyBad) { // scale the sums of windows with pixels lacking a partner (partialKey)
        int *cnt = B.count.data();
        std::fill_n(cnt, cols, 0);
        for (int i = -r; i <= r; ++i) {
          const int row = reflectIndex(v + i, rows);
          const uint8_t m = missing(o, row);
          if (m == kAllMissing) continue;
          if (m == kNoneMissing) { // (n: a local, which GCC vectorises over; through the capture it would not)
            for (int u = 0, n = cols; u < n; ++u) cnt[u] += side;
            continue;
          }
          const uint8_t *ok = okOf(o, row);
          int sum = 0;
          for (int j = -r; j <= r; ++j) sum += ok[colAt[j]];
          cnt[0] += sum;
          for (int u = 1; u < cols; ++u) {
            sum += ok[colAt[u + r]] - ok[colAt[u - r - 1]];
            cnt[u] += sum;
          }
        }
        // (The centre row's ok row is written only where some of its pixels lack a partner.)
        partialKeysOf(keys, cnt, bad(o, v) ? okOf(o, v) : nullptr, cols, area, invalid);
        if (st.k > 1) WindowFilter::rowMinPadded(kr, dst, cols, st.k);
      }
      ++st.cNext;
    }
  };
  // Final key row v of stream (c, o): the vertical pass of the minimum, or the key row.
  auto finalRow = [&](CostStream &st, int o, int v, Sum *out) -> const Sum * {
    const int a = st.k / 2;
    const int first = std::max(0, v - a), last = std::min(rows - 1, v - a + st.k - 1);
    ensureCost(st, o, last);
    auto costRow = [&](int t) { return st.cost.ptr<Sum>(ringRow(st.cNext, st.ringK, t)); };
    if (st.k == 1 || first == last) return costRow(first);
    const Sum *in[kMaxSpan];
    CV_Assert(last - first < kMaxSpan);
    for (int i = first; i <= last; ++i) in[i - first] = costRow(i);
    WindowFilter::columnMin(out, in, last - first + 1, cols);
    return out;
  };

  for (int v0 = vBegin; v0 < vEnd; v0 += kBlock) {
    const int nb = std::min(kBlock, vEnd - v0);
    for (int c = 0; c < nCh; ++c)
      for (int o = 0; o < nOff; ++o) {
        CostStream &st = B.streams[static_cast<size_t>(c * nOff + o)];
        for (int b = 0; b < nb; ++b) {
          const size_t slot = static_cast<size_t>((c * nOff + o) * kBlock + b);
          finalAt[slot] = finalRow(st, o, v0 + b, B.finalRows.ptr<Sum>(static_cast<int>(slot)));
        }
      }
    costRows.resize(static_cast<size_t>(nOff));
    for (int c = 0; c < nCh; ++c)
      for (int b = 0; b < nb; ++b) {
        for (int o = 0; o < nOff; ++o)
          costRows[static_cast<size_t>(o)] = finalAt[static_cast<size_t>((c * nOff + o) * kBlock + b)];
        searchRow(c, v0 + b, costRows.data(), nOff, cols, lo, havePred, false);
      }
  }
}

void PairMatcher::State::search(const cv::Mat &ref, const cv::Mat &tgt, double shiftPx, const cv::Mat &prediction,
                                int lo, int hi) {
  CV_Assert(ref.type() == CV_32F && tgt.type() == CV_32F && ref.size() == tgt.size());
  CV_Assert(hi >= lo);
  const int nOff = hi - lo + 1;
  const int nCh = static_cast<int>(params_.windows.size());
  disp_.resize(static_cast<size_t>(nCh));
  conf_.resize(static_cast<size_t>(nCh));
  for (int c = 0; c < nCh; ++c) {
    disp_[static_cast<size_t>(c)].create(ref.size(), CV_32F);
    conf_[static_cast<size_t>(c)].create(ref.size(), CV_32F);
  }
  quantize(ref, tgt, static_cast<float>(shiftPx), prediction);
  const bool havePred = !prediction.empty();
  int rMax = 0;
  for (const int side : params_.windows) rMax = std::max(rMax, side / 2);
  const bool direct = costVolume_ || ref.rows <= 2 * rMax + 2;
  if (qWide_) {
    if (direct)
      searchDirect<uint32_t>(lo, nOff, havePred);
    else
      searchStreamed<uint32_t>(lo, nOff, havePred);
  } else {
    if (direct)
      searchDirect<uint16_t>(lo, nOff, havePred);
    else
      searchStreamed<uint16_t>(lo, nOff, havePred);
  }
}

// The window sums Σ(g·e + g²·f), Σg² and Σe² of channel c, streamed row by row (one WindowFilter each), so
// each row's solution Σ(g·e + g²·f) / Σg² (solveRow) and the choice's first pass are formed while its
// sums are in cache. Only the last iteration keeps Σg² and Σe² as planes: step 3 reads them.
void PairMatcher::State::startChannel(int c, bool last, int cols) {
  Channel &ch = chan_[static_cast<size_t>(c)];
  ch.last = last;
  ch.cols = cols;
  ch.next = 0;
  ch.prod.startBoxMean(prod_, ch.side);
  ch.hess.startBoxMean(g2_, ch.side);
  if (last || ch.reach > 0) ch.res.startBoxMean(e2_, ch.side);
  if (last) {
    hess_[c].create(prod_.size(), CV_32F);
    resid_[c].create(prod_.size(), CV_32F);
  }
  ch.rowHess.resize(static_cast<size_t>(cols));
  ch.rowSol.resize(static_cast<size_t>(cols));
  if (ch.reach == 0) return;
  // The residual and solution rows in rings of 2·reach + 1 padded rows (+∞ and 0 beyond the row's ends),
  // and pass 1 of the choice (neighbourRowMin) for rows v + reach as row v is updated, in rings of as
  // many rows.
  const int span = 2 * ch.reach + 1;
  CV_Assert(span <= kMaxSpan);
  const size_t rowLen = paddedSize<float>(cols);
  for (auto *ring : {&ch.resRing, &ch.solRing, &ch.minRing, &ch.minSolRing})
    ring->resize(rowLen * static_cast<size_t>(span));
  for (int i = 0; i < span; ++i) {
    float *res = ch.padded(ch.resRing, i), *sol = ch.padded(ch.solRing, i);
    std::fill(res - ch.reach, res, std::numeric_limits<float>::infinity());
    std::fill(res + cols, res + cols + ch.reach, std::numeric_limits<float>::infinity());
    std::fill(sol - ch.reach, sol, 0.0f);
    std::fill(sol + cols, sol + cols + ch.reach, 0.0f);
  }
}

float *PairMatcher::State::Channel::slot(std::vector<float> &ring, int v) const {
  return ring.data() + static_cast<size_t>(v % (2 * reach + 1)) * paddedSize<float>(cols);
}
float *PairMatcher::State::Channel::padded(std::vector<float> &ring, int v) const {
  const auto at = reinterpret_cast<uintptr_t>(slot(ring, v));
  return reinterpret_cast<float *>((at + 63) & ~uintptr_t{63}) + kPad;
}

// Channel c's sums of row w; its solution into q, its residual into res (when not null).
void PairMatcher::State::channelSums(int c, int w, float *q, float *res) {
  Channel &ch = chan_[static_cast<size_t>(c)];
  float *h = ch.last ? hess_[c].ptr<float>(w) : ch.rowHess.data();
  ch.prod.nextBoxMean(q);
  ch.hess.nextBoxMean(h);
  if (res != nullptr) ch.res.nextBoxMean(res);
  solveRow(q, h, ch.cols);
}

// Channel c's refined disparity of row v (rows in order); reads prod_, g2_, e2_ down to row v + the
// window's radius + the choice's reach.
void PairMatcher::State::channelRow(int c, int v) {
  Channel &ch = chan_[static_cast<size_t>(c)];
  const int rows = prod_.rows, cols = ch.cols, reach = ch.reach;
  const bool last = ch.last;
  const float *f = fused_.ptr<float>(v);
  const float *e = err_.ptr<float>(v);
  float *dp = disp_[c].ptr<float>(v);
  if (reach == 0) { // every pixel keeps its own window (and the residual is needed only at the last)
    channelSums(c, v, ch.rowSol.data(), last ? resid_[c].ptr<float>(v) : nullptr);
    const float *q = ch.rowSol.data();
    for (int u = 0; u < cols; ++u) dp[u] = refined(q[u], f[u], e[u]);
    return;
  }
  for (; ch.next <= std::min(rows - 1, v + reach); ++ch.next) {
    const int w = ch.next;
    float *res = ch.padded(ch.resRing, w), *sol = ch.padded(ch.solRing, w);
    if (last) {
      channelSums(c, w, sol, resid_[c].ptr<float>(w));
      std::copy_n(resid_[c].ptr<float>(w), cols, res);
    } else {
      channelSums(c, w, sol, res);
    }
    neighbourRowMin(res, sol, reach, cols, ch.slot(ch.minRing, w), ch.slot(ch.minSolRing, w));
  }
  const float *hr[kMaxSpan], *hs[kMaxSpan];
  int nRows = 0;
  for (int vv = std::max(0, v - reach); vv <= std::min(rows - 1, v + reach); ++vv, ++nRows) {
    hr[nRows] = ch.slot(ch.minRing, vv);
    hs[nRows] = ch.slot(ch.minSolRing, vv);
  }
  neighbourUpdate(ch.padded(ch.resRing, v), ch.padded(ch.solRing, v), hr, hs, nRows, cols, f, e, dp);
}

ICI_SIMD_CLONES void PairMatcher::State::match(const cv::Mat &ref, const cv::Mat &refGradV, const cv::Mat &tgt,
                                               double shiftPx, const cv::Mat &prediction, int lo, int hi,
                                               PairEstimate &out) {
  CV_Assert(ref.type() == CV_32F && tgt.type() == CV_32F && ref.size() == tgt.size());
  CV_Assert(hi >= lo);
  const int rows = ref.rows;
  const int cols = ref.cols;
  const int nCh = static_cast<int>(params_.windows.size());
  const float shift = static_cast<float>(shiftPx);

  // 1. Integer search (search): per channel and offset, the window mean of the absolute difference, then
  // per pixel the best offset and a parabola through its neighbours. Streamed row by row (no cost volume
  // in memory) unless the image is too small for that or the reference is asked for (useCostVolume).
  search(ref, tgt, shiftPx, prediction, lo, hi);

  // 2. Lucas–Kanade refinement along v on the Lanczos-interpolated target: removes the pixel-locking
  // bias of the parabola fit and brings the estimate to about a hundredth of a pixel. The gradient is
  // the reference's, at whole pixels (inverse-compositional form): a gradient taken from the warped
  // target would correlate with the target's interpolated noise and bias d by a few hundredths of a
  // pixel on weak texture, depending on the fractional shift. The channels share
  // one warp per iteration (at their fused disparity) and differ only in the window of their normal
  // equations, so m channels cost one warp, not m.
  fused_.create(ref.size(), CV_32F);
  // The per-channel planes by element index (all continuous, of ref's size), so that the per-pixel loops
  // over channels below read plain arrays.
  const size_t pixels = static_cast<size_t>(rows) * static_cast<size_t>(cols);
  dispAt_.resize(static_cast<size_t>(nCh));
  confAt_.resize(static_cast<size_t>(nCh));
  for (int c = 0; c < nCh; ++c) {
    CV_Assert(disp_[c].isContinuous() && conf_[c].isContinuous());
    dispAt_[static_cast<size_t>(c)] = disp_[c].ptr<float>();
    confAt_[static_cast<size_t>(c)] = conf_[c].ptr<float>();
  }
  float *const *dispAt = dispAt_.data();
  const float *const *confAt = confAt_.data();
  hess_.resize(nCh);
  resid_.resize(nCh);
  rowDisp_.resize(static_cast<size_t>(nCh));
  rowConf_.resize(static_cast<size_t>(nCh));
  fuseChannelsOf(dispAt, confAt, nCh, pixels, fused_.ptr<float>());
  err_.create(ref.size(), CV_32F);
  prod_.create(ref.size(), CV_32F);
  g2_.create(ref.size(), CV_32F);
  e2_.create(ref.size(), CV_32F);
  warped_.resize(static_cast<size_t>(cols));
  CV_Assert(tgt.step1() * static_cast<size_t>(rows) < static_cast<size_t>(std::numeric_limits<int32_t>::max()));
  // One iteration is one pass down the rows: the target row warped and linearised as far ahead as the
  // largest window (and its choice) will read, every channel's window sums, solutions and choice for row
  // v, then the next iteration's estimate for row v. The planes err_, prod_, g2_, e2_ are written just
  // before the channels read them back (from cache). fused_ row v is overwritten only after every channel
  // has read it and the warp of every row ≥ v has been made.
  chan_.resize(static_cast<size_t>(nCh));
  int lookahead = 0; // source rows beyond v that row v needs: the window's radius and the choice's reach
  for (int c = 0; c < nCh; ++c) {
    Channel &ch = chan_[static_cast<size_t>(c)];
    ch.side = params_.windows[c];
    // Shiftable windows in the refinement too: each pixel takes the solution of the window, among
    // those containing it, whose residual is lowest (the one that does not straddle an edge).
    ch.reach = (params_.shiftableWindows && ch.side >= 5) ? (ch.side / 2 + 1) / 2 : 0;
    lookahead = std::max(lookahead, ch.side / 2 + ch.reach);
  }
  for (int it = 0; it < std::max(1, params_.refineIterations); ++it) {
    const bool last = it + 1 >= params_.refineIterations;
    int made = 0; // the next row to warp and linearise
    auto makeRows = [&](int upTo) {
      for (; made <= std::min(rows - 1, upTo); ++made) {
        const int v = made;
        // The target warped to the current estimate, tgt(v + shift + f, u), one row at a time into a
        // buffer that stays in cache.
        warpRow(tgt.ptr<float>(), tgt.step1(), rows, cols, static_cast<float>(v) + shift, fused_.ptr<float>(v),
                warped_.data());
        linearizeRow(ref.ptr<float>(v), warped_.data(), refGradV.ptr<float>(v), fused_.ptr<float>(v), cols,
                     err_.ptr<float>(v), prod_.ptr<float>(v), g2_.ptr<float>(v), e2_.ptr<float>(v));
      }
    };
    makeRows(lookahead);
    for (int c = 0; c < nCh; ++c) startChannel(c, last, cols);
    for (int v = 0; v < rows; ++v) {
      makeRows(v + lookahead);
      for (int c = 0; c < nCh; ++c) channelRow(c, v);
      if (!last) { // the next iteration's estimate (step 3 fuses the channels itself)
        const auto at = static_cast<size_t>(v) * static_cast<size_t>(cols);
        for (int c = 0; c < nCh; ++c) {
          rowDisp_[static_cast<size_t>(c)] = dispAt[c] + at;
          rowConf_[static_cast<size_t>(c)] = confAt[c] + at;
        }
        fuseChannelsOf(rowDisp_.data(), rowConf_.data(), nCh, static_cast<size_t>(cols), fused_.ptr<float>(v));
      }
    }
    if (last)
      noiseSigma_ = std::max(kMinNoiseSigma, robustSigma(err_, sample_, sampleHist_, sampleBucket_) / std::sqrt(2.0));
  }

  // 3. Per-channel confidence from the noise model, then fusion over channels (DESIGN §4.3).
  const float var2 = static_cast<float>(2.0 * noiseSigma_ * noiseSigma_);
  out.disparity.create(ref.size(), CV_32F);
  out.confidence.create(ref.size(), CV_32F);
  out.sigmaPx.create(ref.size(), CV_32F);
  hessAt_.resize(static_cast<size_t>(nCh));
  residAt_.resize(static_cast<size_t>(nCh));
  areaOf_.resize(static_cast<size_t>(nCh));
  for (int c = 0; c < nCh; ++c) {
    CV_Assert(hess_[c].isContinuous() && resid_[c].isContinuous() && hess_[c].size() == ref.size() &&
              resid_[c].size() == ref.size());
    hessAt_[static_cast<size_t>(c)] = hess_[c].ptr<float>();
    residAt_[static_cast<size_t>(c)] = resid_[c].ptr<float>();
    areaOf_[static_cast<size_t>(c)] = static_cast<float>(params_.windows[c] * params_.windows[c]);
  }
  CV_Assert(out.disparity.isContinuous() && out.confidence.isContinuous() && out.sigmaPx.isContinuous());
  const FusionInputs in{.disp = dispAt,
                        .conf = confAt,
                        .hess = hessAt_.data(),
                        .resid = residAt_.data(),
                        .area = areaOf_.data(),
                        .nCh = nCh,
                        .var2 = var2,
                        .agreePx = static_cast<float>(params_.agreePx)};
  fuseEstimate(in, pixels, out.disparity.ptr<float>(), out.confidence.ptr<float>(), out.sigmaPx.ptr<float>());
}

} // namespace ici
