#pragma once
// TGV² regularisation (Bredies, Kunisch, Pock 2010) with a confidence-weighted L2 data term, solved by
// the Chambolle–Pock primal–dual method (DESIGN §4.6). Stateless functions; reentrant.
//
//   min_{u,w}  α1 Σ |∇u − w|₂ + α0 Σ |E(w)|_F + λ/2 Σ c · (u − f)² + β/2 Σ r · |w − g|²
//
// on a grid of unit pitch. The last term (optional, a TgvGuide) ties w, the field ∇u follows, to a
// measured gradient g with reliability r: the photometric normals' −(nx, ny)/nz (depth and normal
// fusion, Antensteiner et al.), so that where f is missing or weak the shape comes from the normals. The caller chooses the units of f (the reconstruction passes heights
// divided by a geometry-derived height unit so the same weights work for every optical set-up).

#include <opencv2/core.hpp>

#include <cstddef>
#include <memory>
#include <string_view>
#include <vector>

namespace ici {

struct TgvParams {
  float alpha0 = 2.0f;  // weight of the second-order term |E(w)|
  float alpha1 = 1.0f;  // weight of the first-order term |∇u − w|
  float lambda = 4.0f;  // data weight multiplying the per-pixel confidence c
  int iterations = 300; // primal–dual iterations
  int tileSize = 256;   // core tile side in pixels (tiled solver)
  int halo = 32;        // overlap on each side of a tile (tiled solver)
  // Optional early stop on the primal–dual gap: end once gap ÷ primal energy ≤ tolerance, checked
  // at the end of the first block of fused iterations (TgvSolver::setSweepBlock; up to 16) at or past
  // every 64 iterations and after the last, with `iterations` as the cap. The gap is the one of the
  // problem restricted to a box that holds the solution (tgv.cpp, TgvSolver::gap); it starts at 1
  // (duals at 0) and vanishes at the solution. 0 always runs `iterations`, except on a map without
  // known pixels, whose start is the solution. Either way the result is a deterministic function of
  // the input.
  float tolerance = 0.0f;
  float normalWeight = 0.0f; // β of the guide term β/2 Σ r |w − g|² (0 or no guide: plain TGV²)
};

// The gradient guide: g = (gx, gy) in units of f per grid cell along columns (x) and rows (y), r ≥ 0
// its reliability (0 or non-finite g: no term there). All CV_32FC1 of f's size, or weight empty: none.
struct TgvGuide {
  cv::Mat gx, gy, weight;
  // Optional, with or without the gradient guide: how much each cell's data counts in the start (the
  // affine and push–pull fill that u begins from), in [0, 1]; empty = fully wherever c > 0. It changes
  // where the iterations start, not the problem: a cell the start ignores still has its data term.
  cv::Mat start;
  // Whether the gradient guide (gx, gy, weight) is absent.
  [[nodiscard]] bool empty() const { return weight.empty(); }
};

// f: CV_32FC1 data (NaN where unknown: treated as c = 0); c: CV_32FC1 weights ≥ 0, same size.
// Returns CV_32FC1 of the same size, finite everywhere (unknown pixels are filled by the regulariser).
// An empty c means c = 1 wherever f is finite. Non-finite or negative c counts as 0. An all-unknown
// input yields zeros. Invalid parameters or mismatched sizes throw std::invalid_argument.
cv::Mat tgvSolve(const cv::Mat &f, const cv::Mat &c, const TgvParams &params);
// The same with the gradient guide (mismatched sizes throw std::invalid_argument).
cv::Mat tgvSolve(const cv::Mat &f, const cv::Mat &c, const TgvGuide &guide, const TgvParams &params);

// The same problem solved tile by tile: each tile of tileSize² is solved on tileSize + 2·halo and only
// its core is kept. Matches tgvSolve within a small tolerance for a sufficient halo.
cv::Mat tgvSolveTiled(const cv::Mat &f, const cv::Mat &c, const TgvParams &params);

// Solves one tile region [roi] of the problem with its halo (used by the streaming tiler): returns the
// solution on roi only. roi must lie inside f.
cv::Mat tgvSolveTile(const cv::Mat &f, const cv::Mat &c, const cv::Rect &roi, const TgvParams &params);

// What one solve did.
struct TgvStats {
  int iterations = 0; // iterations run (< params.iterations only with a tolerance)
  float gap = 0.0f;   // relative primal–dual gap after the last of them (0 unless tolerance > 0)
};

// The seam for other implementations of the same solver (a CUDA one, say): what the tiler needs of a
// TGV² backend. Implementations must solve the problem of tgvSolve with the semantics of TgvSolver's
// methods below (within float rounding of it) and are thread-bound like it.
class TgvBackend {
public:
  virtual ~TgvBackend() = default;
  [[nodiscard]] virtual const char *name() const = 0;
  virtual TgvStats solve(const cv::Mat &f, const cv::Mat &c, const TgvGuide &guide, const TgvParams &params,
                         cv::Mat &out) = 0;
  virtual TgvStats solveTile(const cv::Mat &f, const cv::Mat &c, const TgvGuide &guide, const cv::Rect &roi,
                             const TgvParams &params, cv::Mat &out) = 0;
  // Without a guide.
  TgvStats solve(const cv::Mat &f, const cv::Mat &c, const TgvParams &params, cv::Mat &out) {
    return solve(f, c, TgvGuide{}, params, out);
  }
  TgvStats solveTile(const cv::Mat &f, const cv::Mat &c, const cv::Rect &roi, const TgvParams &params, cv::Mat &out) {
    return solveTile(f, c, TgvGuide{}, roi, params, out);
  }
};

// The backend of that name: "cpu" (TgvSolver), the only one built today. Throws std::invalid_argument
// naming an unknown one.
std::unique_ptr<TgvBackend> makeTgvBackend(std::string_view name);

// The solver behind the functions above, with its working memory kept between solves: once it has
// solved a map of a given size, further solves up to that size reuse its buffers (only the internal
// scratch of the OpenCV filters in the initial fill is still allocated per solve). Thread-bound: one
// instance per thread; distinct instances are independent.
class TgvSolver final : public TgvBackend {
public:
  TgvSolver() = default;

  [[nodiscard]] const char *name() const override { return "cpu"; }
  using TgvBackend::solve;
  using TgvBackend::solveTile;

  // Solves the problem of tgvSolve on f, c (ROIs of larger maps are fine) into out, which is
  // (re)allocated to CV_32FC1 of f's size only if it is not already.
  TgvStats solve(const cv::Mat &f, const cv::Mat &c, const TgvGuide &guide, const TgvParams &params,
                 cv::Mat &out) override;

  // solve() on roi expanded by params.halo (clipped to f); writes only roi's part into out (roi.size()).
  TgvStats solveTile(const cv::Mat &f, const cv::Mat &c, const TgvGuide &guide, const cv::Rect &roi,
                     const TgvParams &params, cv::Mat &out) override;

  // Iterations fused into one pass over the working planes (temporal blocking; results do not depend
  // on it). 0 (default) picks one from the map width so that the rows in flight fit in cache; 1 is one
  // plain sweep per iteration, the reference the blocked sweep is tested against. Clamped to
  // [1, kMaxSweepBlock]. With a tolerance, the stop is checked once per block.
  static constexpr int kMaxSweepBlock = 16;
  // With a tolerance the gap is checked at the end of the first block at or past every kGapEvery
  // iterations: one check costs about 3 iterations (bench_tgv tgvGapCheck), so the rule costs ~4 %.
  static constexpr int kGapEvery = 64;
  void setSweepBlock(int n) { sweepBlock_ = n; }
  // Columns per chunk of a row sweep (results do not depend on it); 0 (default) = 256, which keeps a
  // chunk's row pieces in L1. A chunk ≥ the width sweeps whole rows, as the solver did before.
  void setSweepChunk(int columns) { sweepChunk_ = columns; }

private:
  void prepare(const cv::Mat &f, const cv::Mat &c, const TgvGuide &guide, const TgvParams &params);
  void affineFill();
  void initialFill();
  void finishInit();
  void sweepRow(int i, float invAlpha1, float invAlpha0);
  void iterate(const TgvParams &params, int n);
  [[nodiscard]] double gap(const cv::Mat &f, const cv::Mat &c, const TgvParams &params, double *primal);

  int sweepBlock_ = 0;
  int sweepChunk_ = 0;

  int width_ = 0;
  int height_ = 0;
  float dataRange_ = 0.0f;    // max − min of the known data (units of f)
  float dataLo_ = 0.0f;       // min of the known data
  bool anyKnown_ = false;     // some pixel has data (c > 0 and f finite)
  bool guided_ = false;       // the guide term is on: kw_, mw1_, mw2_ hold its prox
  std::vector<float> buffer_; // all planes below, width_ × height_ each, row stride width_
  // Primal u, w = (w1, w2) with their extrapolations ub, wb; dual p (for ∇u − w), q (for E(w));
  // k, m encode the data prox u = k·ũ + m, i.e. k = 1/(1 + τλc), m = τλc·f·k.
  float *u_ = nullptr, *ub_ = nullptr, *w1_ = nullptr, *w2_ = nullptr, *wb1_ = nullptr, *wb2_ = nullptr;
  float *p1_ = nullptr, *p2_ = nullptr, *q11_ = nullptr, *q22_ = nullptr, *q12_ = nullptr;
  float *k_ = nullptr, *m_ = nullptr, *scratch_ = nullptr;
  // The guide's prox w = kw·w̃ + mw, kw = 1/(1 + τβr), mw = τβr·g·kw (only when guided_).
  float *kw_ = nullptr, *mw1_ = nullptr, *mw2_ = nullptr;
  // Push–pull pyramid of the initial fill: weighted data and weight per level, reused between solves.
  std::vector<cv::Mat> pyrData_, pyrWeight_;
  cv::Mat tileOut_; // solveTile's solution on the whole region
  std::vector<float> gapRows_; // gap(): ℓ, energy and conjugate terms of one row
};

} // namespace ici
