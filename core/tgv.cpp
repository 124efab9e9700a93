// TGV² by preconditioned Chambolle–Pock. Discretisation (unit grid, Neumann boundaries):
//   ∇u   forward differences; the last column has no ∂u component and the last row no ∂v component
//        (those rows of K are absent, their duals stay 0), so affine u with constant w costs nothing
//        right up to the border;
//   E(w) = (Dx w1, Dy w2, (Dy w1 + Dx w2)/√2): the off-diagonal row is scaled by 1/√2 so that the
//        Frobenius norm |E(w)|_F = sqrt(e11² + e22² + 2·e12²) becomes the plain 2-norm of the triple
//        and its dual ball a plain ball of radius α0;
//   K    = [[∇, −I], [0, E]] acting on (u, w), dual (p, q) with |p| ≤ α1, |q| ≤ α0.
// The adjoints are written out with the boundary terms of the forward differences, so ⟨Kx, y⟩ = ⟨x, Kᵀy⟩
// exactly and the iteration is the textbook one.
//
// Diagonal preconditioning (Pock & Chambolle 2011, α = 1): τ_j = 1/Σ_i|K_ij|, σ_i = 1/Σ_j|K_ij|, which
// gives ‖Σ^½ K T^½‖ ≤ 1 for any image, so no step size needs tuning. Within the q block we take the
// smallest σ of its rows, because the projection onto a ball needs one step for all its components.
//
// Each iteration is one sweep over rows: the dual update of row r reads the extrapolated primal of rows
// r and r+1, the primal update of row r reads the dual of rows r and r−1. Doing dual(r) then primal(r)
// row by row therefore gives exactly the two-pass (Jacobi) result while every row is still in cache.
// Rows are swept in column chunks that fit in L1, and several iterations share one pass over the planes
// (temporal blocking, TgvSolver::iterate): both reorder the same operations without changing them.

#include "core/tgv.h"

#include <opencv2/imgproc.hpp>

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <limits>
#include <stdexcept>
#include <string>

#include "core/simd_clones.h"

namespace ici {
namespace {

constexpr float kInvSqrt2 = 0.70710678118654752f;
// Pock–Chambolle steps scaled by τ·kBalance, σ/kBalance: the product τσ, and with it the convergence
// guarantee, is unchanged. 1/4 converged fastest on a 200×160 piecewise-affine map with noise and holes
// in height units of order 1 (max error to a 20000-iteration reference after 300 iterations: 0.17 at 1,
// 0.06 at 1/4, 0.06 at 1/8, 0.46 at 1/16).
constexpr float kBalance = 0.25f;
constexpr float kTauU = kBalance / 4.0f;                 // u: 2 rows of Dx and 2 of Dy
constexpr float kTauW = kBalance / (3.0f + 1.41421356f); // w: −I (1), Dx or Dy (2), off-diagonal (2/√2)
constexpr float kSigmaP = 1.0f / (3.0f * kBalance);      // ∇u − w: two entries of u, one of w
constexpr float kSigmaQ = 1.0f / (2.0f * 1.41421356f * kBalance); // off-diagonal: four entries of 1/√2
// Gaussian scale (px) of the affine normalised convolution that starts u: small enough that the start
// of a tile core does not depend on data beyond the halo (support ±3σ), large enough for small holes.
constexpr double kFillSigmaPx = 4.0;
// Confidence above this is a hard constraint already; clamping keeps k, m finite for c = +inf.
constexpr float kMaxWeight = 1e20f;
// Columns per chunk of a row sweep: its 20 row pieces of 1 KiB fit in a 32 KiB L1 data cache.
constexpr int kChunk = 256;
// Layout of the working planes (TgvSolver::prepare).
constexpr std::size_t kLineBytes = 64;
constexpr std::size_t kLineFloats = kLineBytes / sizeof(float);
constexpr std::size_t kPageFloats = 4096 / sizeof(float);
constexpr std::size_t kStaggerFloats = 5 * kLineFloats;

// Iterations per pass over memory for a map of this width: the n + 2 rows in flight of the 13 solver
// planes should stay within a megabyte (the L2 of current x86 cores). On a 1024-wide map (16 rows in
// flight) 16 iterations per pass cost 10 % less than 8 and a third less than one sweep per iteration
// (bench_tgv tgvBlock, AMD EPYC Zen 4).
int autoSweepBlock(int width) {
  constexpr std::size_t kBudgetBytes = 1024 * 1024;
  const std::size_t rowBytes = 13 * sizeof(float) * static_cast<std::size_t>(std::max(width, 1));
  return static_cast<int>(std::clamp<std::size_t>(kBudgetBytes / rowBytes, 3, 18)) - 2;
}

void validate(const TgvParams &params) {
  const auto bad = [](const std::string &what) { throw std::invalid_argument("tgv: " + what); };
  if (!(params.alpha0 > 0.0f) || !std::isfinite(params.alpha0))
    bad("alpha0 must be finite and > 0");
  if (!(params.alpha1 > 0.0f) || !std::isfinite(params.alpha1))
    bad("alpha1 must be finite and > 0");
  if (!(params.lambda >= 0.0f) || !std::isfinite(params.lambda))
    bad("lambda must be finite and >= 0");
  if (params.iterations < 0)
    bad("iterations must be >= 0");
  if (params.tileSize < 1)
    bad("tileSize must be >= 1");
  if (params.halo < 0)
    bad("halo must be >= 0");
  if (!(params.tolerance >= 0.0f))
    bad("tolerance must be >= 0");
  if (!(params.normalWeight >= 0.0f) || !std::isfinite(params.normalWeight))
    bad("normalWeight must be finite and >= 0");
}

void validateGuide(const cv::Mat &f, const TgvGuide &guide) {
  if (!guide.start.empty() && (guide.start.type() != CV_32FC1 || guide.start.size() != f.size()))
    throw std::invalid_argument("tgv: the start's certainty must be CV_32FC1 of f's size");
  if (guide.empty()) return;
  for (const cv::Mat *m : {&guide.gx, &guide.gy, &guide.weight}) {
    if (m->type() != CV_32FC1) throw std::invalid_argument("tgv: the guide's gx, gy and weight must be CV_32FC1");
    if (m->size() != f.size()) throw std::invalid_argument("tgv: the guide and f differ in size");
  }
}

void validateInput(const cv::Mat &f, const cv::Mat &c) {
  if (!f.empty() && f.type() != CV_32FC1)
    throw std::invalid_argument("tgv: f must be CV_32FC1");
  if (c.empty())
    return;
  if (c.type() != CV_32FC1)
    throw std::invalid_argument("tgv: c must be CV_32FC1");
  if (c.size() != f.size())
    throw std::invalid_argument("tgv: c and f differ in size");
}

// The data weight of a pixel: its confidence, 0 where f or the confidence is not usable (NaN included),
// clamped to kMaxWeight.
inline float dataWeight(float f, float c) {
  return std::isfinite(f) && c > 0.0f ? std::min(c, kMaxWeight) : 0.0f;
}

// The kernels take raw row pointers as __restrict parameters (not struct members: GCC does not carry
// restrict through members, and a float member could alias the float stores); both row loops then
// vectorise. Row pointers for "next" (r+1) point at row r itself on the last row, those for "previous"
// (r−1) at row r on the first row, where a zero flag cancels them.

// Dual step of one pixel: the ascent y + σ·K·x̄, then the projection onto the balls |p| ≤ α1, |q| ≤ α0
// (multiplication by 1 / max(1, |y| / α)). jn = j + 1, or j on the last column (forward differences
// vanish there). hasX / hasY = 0 on the last column / row: no ∇u component across the border exists, so
// neither is w compared with one (that row of K is absent and its dual stays 0). Comparing w with the
// zero difference instead would pull w to 0 at the border and bend planes near it. tgv.cpp is compiled
// with -fno-math-errno (core/CMakeLists.txt), without which std::sqrt's errno path keeps GCC from
// vectorising the row loop.
inline __attribute__((always_inline)) void
ascendPixel(int j, int jn, float hasX, float hasY, const float *__restrict ub, const float *__restrict ubN,
            const float *__restrict wb1, const float *__restrict wb1N, const float *__restrict wb2,
            const float *__restrict wb2N, float *__restrict p1, float *__restrict p2, float *__restrict q11,
            float *__restrict q22, float *__restrict q12, float invAlpha1, float invAlpha0) {
  const float a = hasX * (p1[j] + kSigmaP * (ub[jn] - ub[j] - wb1[j]));
  const float b = hasY * (p2[j] + kSigmaP * (ubN[j] - ub[j] - wb2[j]));
  const float sp = 1.0f / std::max(1.0f, std::sqrt(a * a + b * b) * invAlpha1);
  p1[j] = a * sp;
  p2[j] = b * sp;
  const float x = q11[j] + kSigmaQ * (wb1[jn] - wb1[j]);
  const float y = q22[j] + kSigmaQ * (wb2N[j] - wb2[j]);
  const float z = q12[j] + kSigmaQ * kInvSqrt2 * (wb1N[j] - wb1[j] + wb2[jn] - wb2[j]);
  const float sq = 1.0f / std::max(1.0f, std::sqrt(x * x + y * y + z * z) * invAlpha0);
  q11[j] = x * sq;
  q22[j] = y * sq;
  q12[j] = z * sq;
}

// The row kernels are cloned for AVX-512 and AVX2 (ICI_TGV_CLONES, core/simd_clones.h).
ICI_TGV_CLONES __attribute__((noinline)) void dualRow(const float *__restrict ub, const float *__restrict ubN,
                                                     const float *__restrict wb1, const float *__restrict wb1N,
                                                     const float *__restrict wb2, const float *__restrict wb2N,
                                                     float *__restrict p1, float *__restrict p2,
                                                     float *__restrict q11, float *__restrict q22,
                                                     float *__restrict q12, int width, bool last, float hasY,
                                                     float invAlpha1, float invAlpha0) {
#define ICI_TGV_ASCEND(j, jn, hasX)                                                                          \
  ascendPixel(j, jn, hasX, hasY, ub, ubN, wb1, wb1N, wb2, wb2N, p1, p2, q11, q22, q12, invAlpha1, invAlpha0)
  for (int j = 0; j < width - 1; ++j)
    ICI_TGV_ASCEND(j, j + 1, 1.0f);
  if (last)
    ICI_TGV_ASCEND(width - 1, width - 1, 0.0f);
  else
    ICI_TGV_ASCEND(width - 1, width, 1.0f);
#undef ICI_TGV_ASCEND
}

// Primal descent x − τ·Kᵀy of one pixel, the data prox, and the extrapolation x̄ = 2x⁺ − x.
// Dᵀa at j along u is colPrev·a[jp] − colCur·a[j] (jp = j − 1, or j on the first column), along v
// rowPrev·a[r−1] − rowCur·a[r].
// Guided: then the guide's prox w = kw·w̃ + mw follows the descent of w.
template <bool Guided>
inline __attribute__((always_inline)) void
descendPixel(int j, int jp, float colPrev, float colCur, float rowPrev, float rowCur, const float *__restrict p1,
             const float *__restrict p2, const float *__restrict p2P, const float *__restrict q11,
             const float *__restrict q22, const float *__restrict q22P, const float *__restrict q12,
             const float *__restrict q12P, const float *__restrict k, const float *__restrict m, float *__restrict u,
             float *__restrict ub, float *__restrict w1, float *__restrict w2, float *__restrict wb1,
             float *__restrict wb2, const float *__restrict kw, const float *__restrict mw1,
             const float *__restrict mw2) {
  // u ← prox_G(u − τ ∇ᵀp), ∇ᵀp = Dxᵀp1 + Dyᵀp2.
  const float gradT = colPrev * p1[jp] - colCur * p1[j] + rowPrev * p2P[j] - rowCur * p2[j];
  const float u0 = u[j];
  const float u1 = (u0 - kTauU * gradT) * k[j] + m[j];
  ub[j] = 2.0f * u1 - u0;
  u[j] = u1;
  // w ← w − τ (−p + Eᵀq).
  const float et1 = colPrev * q11[jp] - colCur * q11[j] + (rowPrev * q12P[j] - rowCur * q12[j]) * kInvSqrt2;
  const float et2 = rowPrev * q22P[j] - rowCur * q22[j] + (colPrev * q12[jp] - colCur * q12[j]) * kInvSqrt2;
  const float w10 = w1[j];
  const float w20 = w2[j];
  float w11 = w10 + kTauW * (p1[j] - et1);
  float w21 = w20 + kTauW * (p2[j] - et2);
  if constexpr (Guided) {
    w11 = w11 * kw[j] + mw1[j];
    w21 = w21 * kw[j] + mw2[j];
  }
  wb1[j] = 2.0f * w11 - w10;
  wb2[j] = 2.0f * w21 - w20;
  w1[j] = w11;
  w2[j] = w21;
}

template <bool Guided>
inline __attribute__((always_inline)) void
primalRowBody(const float *__restrict p1, const float *__restrict p2, const float *__restrict p2P,
              const float *__restrict q11, const float *__restrict q22, const float *__restrict q22P,
              const float *__restrict q12, const float *__restrict q12P, const float *__restrict k,
              const float *__restrict m, float *__restrict u, float *__restrict ub, float *__restrict w1,
              float *__restrict w2, float *__restrict wb1, float *__restrict wb2, const float *__restrict kw,
              const float *__restrict mw1, const float *__restrict mw2, int width, bool first, bool last, float rowPrev,
              float rowCur) {
#define ICI_TGV_DESCEND(j, jp, colPrev, colCur)                                                                        \
  descendPixel<Guided>(j, jp, colPrev, colCur, rowPrev, rowCur, p1, p2, p2P, q11, q22, q22P, q12, q12P, k, m, u, ub,   \
                       w1, w2, wb1, wb2, kw, mw1, mw2)
  if (width == 1) {
    ICI_TGV_DESCEND(0, first ? 0 : -1, first ? 0.0f : 1.0f, last ? 0.0f : 1.0f);
    return;
  }
  if (first)
    ICI_TGV_DESCEND(0, 0, 0.0f, 1.0f);
  else
    ICI_TGV_DESCEND(0, -1, 1.0f, 1.0f);
  for (int j = 1; j < width - 1; ++j)
    ICI_TGV_DESCEND(j, j - 1, 1.0f, 1.0f);
  ICI_TGV_DESCEND(width - 1, width - 2, 1.0f, last ? 0.0f : 1.0f);
#undef ICI_TGV_DESCEND
}

#define ICI_TGV_PRIMAL_PARAMS                                                                                          \
  const float *__restrict p1, const float *__restrict p2, const float *__restrict p2P, const float *__restrict q11,    \
      const float *__restrict q22, const float *__restrict q22P, const float *__restrict q12,                          \
      const float *__restrict q12P, const float *__restrict k, const float *__restrict m, float *__restrict u,         \
      float *__restrict ub, float *__restrict w1, float *__restrict w2, float *__restrict wb1, float *__restrict wb2,  \
      const float *__restrict kw, const float *__restrict mw1, const float *__restrict mw2, int width, bool first,     \
      bool last, float rowPrev, float rowCur
ICI_TGV_CLONES __attribute__((noinline)) void primalRow(ICI_TGV_PRIMAL_PARAMS) {
  primalRowBody<false>(p1, p2, p2P, q11, q22, q22P, q12, q12P, k, m, u, ub, w1, w2, wb1, wb2, kw, mw1, mw2, width,
                       first, last, rowPrev, rowCur);
}
ICI_TGV_CLONES __attribute__((noinline)) void primalRowGuided(ICI_TGV_PRIMAL_PARAMS) {
  primalRowBody<true>(p1, p2, p2P, q11, q22, q22P, q12, q12P, k, m, u, ub, w1, w2, wb1, wb2, kw, mw1, mw2, width, first,
                      last, rowPrev, rowCur);
}
#undef ICI_TGV_PRIMAL_PARAMS

// One row of the primal–dual gap's terms (TgvSolver::gap): the primal energy of each pixel, from K(u, w)
// as the dual step forms it, and the box-restricted conjugate terms, from Kᵀ(p, q) as the primal step
// forms it. Same boundary flags as the sweeps (jn, jp, colPrev, colCur, rowPrev, rowCur).
struct GapBox {
  float lo, hi; // u ∈ [lo, hi]
  float w;      // |w1|, |w2| ≤ w
};
inline __attribute__((always_inline)) void
gapPixel(int j, int jn, int jp, float colPrev, float colCur, float rowPrev, float rowCur, const float *__restrict u,
         const float *__restrict uN, const float *__restrict w1, const float *__restrict w1N,
         const float *__restrict w2, const float *__restrict w2N, const float *__restrict p1,
         const float *__restrict p2, const float *__restrict p2P, const float *__restrict q11,
         const float *__restrict q22, const float *__restrict q22P, const float *__restrict q12,
         const float *__restrict q12P, const float *__restrict f, const float *__restrict ell,
         float *__restrict energy, float *__restrict conj, float alpha1, float alpha0, float boxLo, float boxHi,
         float boxW) {
  const float a = colCur * (u[jn] - u[j] - w1[j]);
  const float b = rowCur * (uN[j] - u[j] - w2[j]);
  const float e11 = w1[jn] - w1[j], e22 = w2N[j] - w2[j];
  const float e12 = kInvSqrt2 * (w1N[j] - w1[j] + w2[jn] - w2[j]);
  const float l = ell[j];
  const float fj = f[j];
  const bool known = l > 0.0f;
  const float fv = known ? fj : 0.0f;
  const float du = u[j] - fv;
  energy[j] = alpha1 * std::sqrt(a * a + b * b) + alpha0 * std::sqrt(e11 * e11 + e22 * e22 + e12 * e12) +
              0.5f * l * du * du;
  const float gradT = colPrev * p1[jp] - colCur * p1[j] + rowPrev * p2P[j] - rowCur * p2[j];
  const float et1 = colPrev * q11[jp] - colCur * q11[j] + (rowPrev * q12P[j] - rowCur * q12[j]) * kInvSqrt2;
  const float et2 = rowPrev * q22P[j] - rowCur * q22[j] + (colPrev * q12[jp] - colCur * q12[j]) * kInvSqrt2;
  // g*(z) = sup over u in the box of z·u − ℓ/2 (u − f)², at z = −∇ᵀp.
  const float z = -gradT;
  const float x = std::min(std::max(fv + z / (known ? l : 1.0f), boxLo), boxHi);
  const float inBox = z * x - 0.5f * l * (x - fv) * (x - fv);
  const float g = known ? inBox : std::max(z * boxLo, z * boxHi);
  conj[j] = g + boxW * (std::fabs(et1 - p1[j]) + std::fabs(et2 - p2[j]));
}

ICI_TGV_CLONES __attribute__((noinline)) void
gapRow(const float *__restrict u, const float *__restrict uN, const float *__restrict w1,
       const float *__restrict w1N, const float *__restrict w2, const float *__restrict w2N,
       const float *__restrict p1, const float *__restrict p2, const float *__restrict p2P,
       const float *__restrict q11, const float *__restrict q22, const float *__restrict q22P,
       const float *__restrict q12, const float *__restrict q12P, const float *__restrict f,
       const float *__restrict ell, float *__restrict energy, float *__restrict conj, int width, float rowPrev,
       float rowCur, float alpha1, float alpha0, const GapBox &box) {
  const float boxLo = box.lo, boxHi = box.hi, boxW = box.w;
#define ICI_TGV_GAP(j, jn, jp, colPrev, colCur)                                                                \
  gapPixel(j, jn, jp, colPrev, colCur, rowPrev, rowCur, u, uN, w1, w1N, w2, w2N, p1, p2, p2P, q11, q22, q22P,   \
           q12, q12P, f, ell, energy, conj, alpha1, alpha0, boxLo, boxHi, boxW)
  if (width == 1) {
    ICI_TGV_GAP(0, 0, 0, 0.0f, 0.0f);
    return;
  }
  ICI_TGV_GAP(0, 1, 0, 0.0f, 1.0f);
  for (int j = 1; j < width - 1; ++j)
    ICI_TGV_GAP(j, j + 1, j - 1, 1.0f, 1.0f);
  ICI_TGV_GAP(width - 1, width - 1, width - 2, 1.0f, 0.0f);
#undef ICI_TGV_GAP
}

} // namespace

void TgvSolver::prepare(const cv::Mat &f, const cv::Mat &c, const TgvGuide &guide, const TgvParams &params) {
  width_ = f.cols;
  height_ = f.rows;
  const std::size_t plane = static_cast<std::size_t>(width_) * static_cast<std::size_t>(height_);
  // 13 solver planes, a scratch plane, then the push–pull pyramid: two planes per level, each
  // level ≤ ¼ of the one above plus a row and a column of rounding.
  std::size_t pyramid = 0;
  for (cv::Size s(width_, height_); std::max(s.width, s.height) > 2;) {
    s = cv::Size((s.width + 1) / 2, (s.height + 1) / 2);
    pyramid += 2 * static_cast<std::size_t>(s.area());
  }
  // The planes start 5 cache lines apart modulo 4 KiB. The sweeps stream ~20 of them at the same index
  // j; with starts a multiple of 4 KiB apart (every map whose area is a multiple of 1024, such as the
  // 320² tiles and 1024² maps) those streams fall into one set of the L1 cache and their loads wait on the stores
  // to other planes (4K aliasing): a 1024² map cost 11 ns per pixel and iteration, a 1000² map 3.
  const std::size_t stride = (plane + kPageFloats - 1) / kPageFloats * kPageFloats + kStaggerFloats;
  guided_ = !guide.empty() && params.normalWeight > 0.0f;
  const std::size_t planes = guided_ ? 17 : 14;
  const std::size_t need = planes * stride + pyramid + kLineFloats;
  if (buffer_.size() < need)
    buffer_.resize(need);
  // Cache-line aligned, so a stagger of whole lines keeps every plane aligned too.
  const std::size_t misalign = reinterpret_cast<std::uintptr_t>(buffer_.data()) % kLineBytes / sizeof(float);
  float *next = buffer_.data() + (misalign > 0 ? kLineFloats - misalign : 0);
  for (float **ptr :
       {&u_, &ub_, &w1_, &w2_, &wb1_, &wb2_, &p1_, &p2_, &q11_, &q22_, &q12_, &k_, &m_, &scratch_}) {
    *ptr = next;
    next += stride;
  }
  kw_ = mw1_ = mw2_ = nullptr;
  if (guided_) {
    for (float **ptr : {&kw_, &mw1_, &mw2_}) {
      *ptr = next;
      next += stride;
    }
    const float tauBeta = kTauW * params.normalWeight;
    for (int i = 0; i < height_; ++i) {
      const float *gx = guide.gx.ptr<float>(i), *gy = guide.gy.ptr<float>(i), *r = guide.weight.ptr<float>(i);
      const std::size_t at = static_cast<std::size_t>(i) * width_;
      for (int j = 0; j < width_; ++j) {
        const bool usable = std::isfinite(gx[j]) && std::isfinite(gy[j]) && r[j] > 0.0f;
        const float t = usable ? tauBeta * std::min(r[j], kMaxWeight) : 0.0f;
        const float kv = 1.0f / (1.0f + t);
        kw_[at + j] = kv;
        mw1_[at + j] = usable ? gx[j] * (t * kv) : 0.0f;
        mw2_[at + j] = usable ? gy[j] * (t * kv) : 0.0f;
      }
    }
  }
  float *pyrNext = next;

  // Level 0 of the fill: data × certainty in u_, certainty in ub_ (1 where c > 0 unless guide.start says less).
  float lo = std::numeric_limits<float>::infinity();
  float hi = -lo;
  const float tauLambda = kTauU * params.lambda;
  for (int i = 0; i < height_; ++i) {
    const float *fr = f.ptr<float>(i);
    const float *cr = c.empty() ? nullptr : c.ptr<float>(i);
    const float *st = guide.start.empty() ? nullptr : guide.start.ptr<float>(i);
    float *data = u_ + static_cast<std::size_t>(i) * width_;
    float *mask = ub_ + static_cast<std::size_t>(i) * width_;
    float *kr = k_ + static_cast<std::size_t>(i) * width_;
    float *mr = m_ + static_cast<std::size_t>(i) * width_;
    for (int j = 0; j < width_; ++j) {
      const float fv = fr[j];
      const float weight = dataWeight(fv, cr ? cr[j] : 1.0f);
      const bool known = weight > 0.0f;
      // The start counts a cell by its certainty (normalised convolution): 1 without a start plane.
      const float cert = known ? (st ? std::clamp(st[j], 0.0f, 1.0f) : 1.0f) : 0.0f;
      data[j] = known ? cert * fv : 0.0f;
      mask[j] = cert;
      if (known) {
        lo = std::min(lo, fv);
        hi = std::max(hi, fv);
      }
      const float t = tauLambda * weight;
      const float kv = 1.0f / (1.0f + t);
      kr[j] = kv;
      mr[j] = known ? fv * (t * kv) : 0.0f;
    }
  }
  dataRange_ = hi >= lo ? hi - lo : 0.0f;
  dataLo_ = hi >= lo ? lo : 0.0f;
  anyKnown_ = hi >= lo;

  // Headers onto the buffer: cv::pyrDown / pyrUp keep a destination whose size and type already match,
  // so the pyramid itself lives in buffer_.
  pyrData_.clear();
  pyrWeight_.clear();
  pyrData_.emplace_back(height_, width_, CV_32FC1, u_);
  pyrWeight_.emplace_back(height_, width_, CV_32FC1, ub_);
  while (std::max(pyrData_.back().cols, pyrData_.back().rows) > 2) {
    const cv::Size s((pyrData_.back().cols + 1) / 2, (pyrData_.back().rows + 1) / 2);
    cv::Mat data(s, CV_32FC1, pyrNext);
    pyrNext += s.area();
    cv::Mat weight(s, CV_32FC1, pyrNext);
    pyrNext += s.area();
    cv::pyrDown(pyrData_.back(), data, s);
    cv::pyrDown(pyrWeight_.back(), weight, s);
    pyrData_.push_back(data);
    pyrWeight_.push_back(weight);
  }
  affineFill();
  initialFill();
  finishInit();
}

// Push–pull fill (Gortler et al. 1996 style), the fallback of affineFill() in large holes: the top level
// is the normalised average; each finer level keeps its own normalised average where it has data and
// blends toward the upsampled coarser level where it has little, v = F + (1 − W)·up (F = smoothed s·f, W =
// smoothed certainty s ∈ [0, 1]). Pixels of level 0 with certainty 1 keep their value exactly, those with
// less blend toward the coarser level. Only the initial guess: TGV refines it.
void TgvSolver::initialFill() {
  const std::size_t top = pyrData_.size() - 1;
  {
    cv::Mat &data = pyrData_[top];
    const cv::Mat &weight = pyrWeight_[top];
    for (int i = 0; i < data.rows; ++i) {
      float *d = data.ptr<float>(i);
      const float *w = weight.ptr<float>(i);
      for (int j = 0; j < data.cols; ++j)
        d[j] = w[j] > 1e-12f ? d[j] / w[j] : 0.0f;
    }
    // A coarse cell without data takes the mean of those with data, so nothing stays at 0 needlessly.
    double sum = 0.0, count = 0.0;
    for (int i = 0; i < data.rows; ++i)
      for (int j = 0; j < data.cols; ++j)
        if (weight.at<float>(i, j) > 1e-12f) {
          sum += data.at<float>(i, j);
          count += 1.0;
        }
    const float mean = count > 0.0 ? static_cast<float>(sum / count) : 0.0f;
    for (int i = 0; i < data.rows; ++i)
      for (int j = 0; j < data.cols; ++j)
        if (!(weight.at<float>(i, j) > 1e-12f))
          data.at<float>(i, j) = mean;
  }
  for (std::size_t l = top; l-- > 0;) {
    cv::Mat &data = pyrData_[l];
    const cv::Mat &weight = pyrWeight_[l];
    cv::Mat up(data.size(), CV_32FC1, scratch_);
    cv::pyrUp(pyrData_[l + 1], up, data.size());
    for (int i = 0; i < data.rows; ++i) {
      float *d = data.ptr<float>(i);
      const float *w = weight.ptr<float>(i);
      const float *uprow = up.ptr<float>(i);
      for (int j = 0; j < data.cols; ++j) {
        const float wv = std::min(1.0f, std::max(0.0f, w[j]));
        d[j] = d[j] + (1.0f - wv) * uprow[j];
      }
    }
  }
}

// Affine normalised convolution (Knutsson & Westin 1993): per pixel, the plane a + b·dx + c·dy fitted to
// the known pixels under a Gaussian window. It reproduces planes exactly, also across holes, and gives
// w its slope directly, so affine regions start at the TGV optimum and only curved or stepped parts
// need iterations. The fit weighs each pixel by its certainty. Pixels of certainty 0 take a (the others
// keep the push–pull value); w takes (b, c). Where the window holds too little data for a plane (holes
// wider than about 2σ, a line of data) the push–pull value and ∇u stay. Reads the level-0 data (u_ =
// certainty × f, ub_ = certainty) before the push–pull overwrites u_.
void TgvSolver::affineFill() {
  const int radius = static_cast<int>(std::ceil(3.0 * kFillSigmaPx));
  cv::Mat g(2 * radius + 1, 1, CV_32FC1), tg(g.size(), CV_32FC1), ttg(g.size(), CV_32FC1);
  double gSum = 0.0;
  for (int t = -radius; t <= radius; ++t) {
    const double v = std::exp(-0.5 * t * t / (kFillSigmaPx * kFillSigmaPx));
    g.at<float>(t + radius) = static_cast<float>(v);
    tg.at<float>(t + radius) = static_cast<float>(t * v);
    ttg.at<float>(t + radius) = static_cast<float>(t * t * v);
    gSum += v;
  }
  const cv::Mat data(height_, width_, CV_32FC1, u_);
  const cv::Mat mask(height_, width_, CV_32FC1, ub_);
  // Moments Σ g·m·dxⁱ·dyʲ and Σ g·m·f·dxⁱ·dyʲ. sepFilter2D correlates, so the kernel tap t is dx = +t.
  // Outside the map nothing is known (BORDER_CONSTANT 0), which keeps the fit local.
  float *planes[9] = {p1_, p2_, q11_, q22_, q12_, wb1_, wb2_, w1_, w2_};
  const struct {
    const cv::Mat *src, *kx, *ky;
  } moments[9] = {{&mask, &g, &g},   {&mask, &tg, &g}, {&mask, &g, &tg}, {&mask, &ttg, &g}, {&mask, &tg, &tg},
                  {&mask, &g, &ttg}, {&data, &g, &g},  {&data, &tg, &g}, {&data, &g, &tg}};
  for (int n = 0; n < 9; ++n) {
    cv::Mat dst(height_, width_, CV_32FC1, planes[n]);
    cv::sepFilter2D(*moments[n].src, dst, CV_32F, *moments[n].kx, *moments[n].ky, cv::Point(-1, -1), 0.0,
                    cv::BORDER_CONSTANT);
  }
  const std::size_t plane = static_cast<std::size_t>(width_) * static_cast<std::size_t>(height_);
  // Trust a fit whose window holds ≥ 1 % of the full Gaussian mass (a hole in a map corner, 2σ from the
  // nearest data, still qualifies) and whose data spread is not degenerate (a line, a single pixel).
  const float minSupport = static_cast<float>(0.01 * gSum * gSum);
  const float minDet = static_cast<float>(0.01 * std::pow(kFillSigmaPx, 4.0));
  float *slopeX = scratch_; // b, NaN where the fit is not trusted; then copied into w1_ below
  for (std::size_t n = 0; n < plane; ++n) {
    const float s00 = p1_[n];
    slopeX[n] = std::numeric_limits<float>::quiet_NaN();
    if (!(s00 > minSupport))
      continue;
    const float inv = 1.0f / s00;
    const float mx = p2_[n] * inv, my = q11_[n] * inv;
    const float cxx = q22_[n] * inv - mx * mx, cxy = q12_[n] * inv - mx * my, cyy = wb1_[n] * inv - my * my;
    const float det = cxx * cyy - cxy * cxy;
    if (!(det > minDet))
      continue;
    const float fm = wb2_[n] * inv;
    const float fx = w1_[n] * inv - fm * mx, fy = w2_[n] * inv - fm * my;
    const float b = (cyy * fx - cxy * fy) / det;
    const float c = (cxx * fy - cxy * fx) / det;
    slopeX[n] = b;
    w2_[n] = c;
    q12_[n] = fm - b * mx - c * my; // a, the fitted value at the pixel itself
  }
  // Keep a where the pixel is unknown; the mask (ub_) tells. a and the slopes move to where
  // initialFill() expects them: a into p2_ (NaN = untrusted), b into w1_, c stays in w2_.
  for (std::size_t n = 0; n < plane; ++n) {
    const bool trusted = !std::isnan(slopeX[n]);
    p2_[n] = trusted && ub_[n] == 0.0f ? q12_[n] : std::numeric_limits<float>::quiet_NaN();
    w1_[n] = trusted ? slopeX[n] : std::numeric_limits<float>::quiet_NaN();
    if (!trusted)
      w2_[n] = std::numeric_limits<float>::quiet_NaN();
  }
}

void TgvSolver::finishInit() {
  const std::size_t plane = static_cast<std::size_t>(width_) * static_cast<std::size_t>(height_);
  // u_ holds the push–pull fill; the affine fit replaces it in unknown pixels where trusted.
  for (std::size_t n = 0; n < plane; ++n)
    if (!std::isnan(p2_[n]))
      u_[n] = p2_[n];
  // w: the fitted slope where trusted, else ∇u (last column / row: the neighbour's, as no difference
  // across the border exists). The extrapolations start at the iterates, the duals at 0.
  for (int i = 0; i < height_; ++i) {
    const float *ur = u_ + static_cast<std::size_t>(i) * width_;
    const float *un = i + 1 < height_ ? ur + width_ : (i > 0 ? ur - width_ : ur);
    const float sign = i + 1 < height_ ? 1.0f : -1.0f;
    float *w1 = w1_ + static_cast<std::size_t>(i) * width_;
    float *w2 = w2_ + static_cast<std::size_t>(i) * width_;
    for (int j = 0; j < width_; ++j) {
      if (std::isnan(w1[j])) {
        const int jn = j + 1 < width_ ? j + 1 : j - 1;
        w1[j] = jn >= 0 ? (ur[std::max(jn, j)] - ur[std::min(jn, j)]) : 0.0f;
      }
      if (std::isnan(w2[j]))
        w2[j] = sign * (un[j] - ur[j]);
    }
  }
  std::copy(u_, u_ + plane, ub_);
  std::copy(w1_, w1_ + plane, wb1_);
  std::copy(w2_, w2_ + plane, wb2_);
  for (float *dual : {p1_, p2_, q11_, q22_, q12_})
    std::fill(dual, dual + plane, 0.0f);
}

// One row of one iteration: the dual ascent of row i, then the primal descent of row i (see the file
// comment).
void TgvSolver::sweepRow(int i, float invAlpha1, float invAlpha0) {
  const std::size_t w = static_cast<std::size_t>(width_);
  const std::size_t at = static_cast<std::size_t>(i) * w;
  const std::size_t atN = i + 1 < height_ ? at + w : at;
  const std::size_t atP = i > 0 ? at - w : at;
  const float rowPrev = i > 0 ? 1.0f : 0.0f;
  const float rowCur = i + 1 < height_ ? 1.0f : 0.0f; // also: row i has a ∂v row in K
  // Column chunks that keep the row's working set in L1. The primal of a chunk reads the dual of the
  // column before it (already updated, as in the whole-row order) and the dual of a chunk the
  // extrapolation of the column after it (not yet overwritten): the same result as whole rows.
  const int chunk = sweepChunk_ > 0 ? sweepChunk_ : kChunk;
  for (int c0 = 0; c0 < width_; c0 += chunk) {
    const int n = std::min(chunk, width_ - c0);
    const bool first = c0 == 0;
    const bool last = c0 + n == width_;
    const std::size_t a = at + static_cast<std::size_t>(c0);
    const std::size_t aN = atN + static_cast<std::size_t>(c0);
    const std::size_t aP = atP + static_cast<std::size_t>(c0);
    dualRow(ub_ + a, ub_ + aN, wb1_ + a, wb1_ + aN, wb2_ + a, wb2_ + aN, p1_ + a, p2_ + a, q11_ + a, q22_ + a,
            q12_ + a, n, last, rowCur, invAlpha1, invAlpha0);
    if (guided_)
      primalRowGuided(p1_ + a, p2_ + a, p2_ + aP, q11_ + a, q22_ + a, q22_ + aP, q12_ + a, q12_ + aP, k_ + a, m_ + a,
                      u_ + a, ub_ + a, w1_ + a, w2_ + a, wb1_ + a, wb2_ + a, kw_ + a, mw1_ + a, mw2_ + a, n, first,
                      last, rowPrev, rowCur);
    else
      primalRow(p1_ + a, p2_ + a, p2_ + aP, q11_ + a, q22_ + a, q22_ + aP, q12_ + a, q12_ + aP, k_ + a, m_ + a, u_ + a,
                ub_ + a, w1_ + a, w2_ + a, wb1_ + a, wb2_ + a, nullptr, nullptr, nullptr, n, first, last, rowPrev,
                rowCur);
  }
}

// n iterations in one pass over the planes (temporal blocking). Iteration t + 1 may sweep row r once
// iteration t has swept row r + 1: its dual at r reads the extrapolated primal of rows r and r + 1, and
// overwriting the dual of row r is safe once iteration t's primal of row r + 1 (the last reader of
// it) is done. So at step s iteration t sweeps row s − t, for t = 0, 1, ... in that order; the rows in
// flight (n + 2) stay in cache and every plane streams through memory once per n iterations. Each
// value is computed from exactly the same operands as in n separate sweeps: the result is identical.
void TgvSolver::iterate(const TgvParams &params, int n) {
  const float invAlpha1 = 1.0f / params.alpha1;
  const float invAlpha0 = 1.0f / params.alpha0;
  for (int s = 0; s < height_ + n - 1; ++s)
    for (int t = std::max(0, s - height_ + 1); t < std::min(n, s + 1); ++t)
      sweepRow(s - t, invAlpha1, invAlpha0);
}

// The primal–dual gap of the current iterate (the stopping rule, TgvParams::tolerance). The conjugate of
// the data term is −∞ wherever the dual is not yet feasible (a pixel without data needs ∇ᵀp = 0 there,
// every pixel −p + Eᵀq = 0), so the gap of the problem as posed is infinite for every iterate short of
// the solution. As Chambolle & Pock (2011, §6) do for such problems, the gap is taken for the problem
// restricted to a box that holds the solution: u within the known data's range widened by that range
// on both sides, each component of w within ±(that widened range). On the box the conjugates are finite,
// the gap is ≥ 0 and it vanishes exactly at the saddle point; the box only weights how far the dual is
// from feasible. Returns the gap and (through primal) the primal energy, both in double.
//
//   P = α1 Σ|∇u − w| + α0 Σ|E(w)| + Σ ℓ/2 (u − f)²,          ℓ = λ·c
//   gap = P + Σ g*(−∇ᵀp) + W Σ (|Eᵀq − p|₁),                  g*(z) = sup_{u∈[L,H]} z·u − ℓ/2 (u − f)²
double TgvSolver::gap(const cv::Mat &f, const cv::Mat &c, const TgvParams &params, double *primal) {
  const float span = dataRange_ > 0.0f ? dataRange_ : 1.0f;
  const GapBox box{dataLo_ - span, dataLo_ + 2.0f * span, 3.0f * span};
  const std::size_t w = static_cast<std::size_t>(width_);
  gapRows_.resize(3 * w);
  float *ell = gapRows_.data(), *energyRow = ell + w, *conjRow = energyRow + w;
  double energy = 0.0, conj = 0.0;
  for (int i = 0; i < height_; ++i) {
    const std::size_t at = static_cast<std::size_t>(i) * w;
    const std::size_t atN = i + 1 < height_ ? at + w : at;
    const std::size_t atP = i > 0 ? at - w : at;
    const float *fr = f.ptr<float>(i);
    const float *cr = c.empty() ? nullptr : c.ptr<float>(i);
    for (int j = 0; j < width_; ++j) // ℓ = λ·c, 0 where unknown
      ell[j] = params.lambda * dataWeight(fr[j], cr ? cr[j] : 1.0f);
    gapRow(u_ + at, u_ + atN, w1_ + at, w1_ + atN, w2_ + at, w2_ + atN, p1_ + at, p2_ + at, p2_ + atP, q11_ + at,
           q22_ + at, q22_ + atP, q12_ + at, q12_ + atP, fr, ell, energyRow, conjRow, width_, i > 0 ? 1.0f : 0.0f,
           i + 1 < height_ ? 1.0f : 0.0f, params.alpha1, params.alpha0, box);
    for (int j = 0; j < width_; ++j) {
      energy += energyRow[j];
      conj += conjRow[j];
    }
  }
  if (primal != nullptr)
    *primal = energy;
  return energy + conj;
}

TgvStats TgvSolver::solve(const cv::Mat &f, const cv::Mat &c, const TgvGuide &guide, const TgvParams &params,
                          cv::Mat &out) {
  validate(params);
  validateInput(f, c);
  validateGuide(f, guide);
  out.create(f.size(), CV_32FC1);
  TgvStats stats;
  if (f.empty())
    return stats;
  prepare(f, c, guide, params);
  const int block = std::clamp(sweepBlock_ > 0 ? sweepBlock_ : autoSweepBlock(width_), 1, kMaxSweepBlock);
  // Without a known pixel the start (u = 0, w = 0, duals 0) is the solution and every iteration would
  // leave it as it is, bit for bit: none are run. Empty tiles beside the part are common.
  int nextCheck = kGapEvery;
  while (anyKnown_ && stats.iterations < params.iterations) {
    const int n = std::min(block, params.iterations - stats.iterations);
    iterate(params, n);
    stats.iterations += n;
    if (params.tolerance > 0.0f && (stats.iterations >= nextCheck || stats.iterations == params.iterations)) {
      nextCheck = stats.iterations + kGapEvery;
      double energy = 0.0;
      const double g = gap(f, c, params, &energy);
      stats.gap = static_cast<float>(g / std::max(energy, 1e-30));
      if (stats.gap <= params.tolerance)
        break;
    }
  }
  for (int i = 0; i < height_; ++i)
    std::copy(u_ + static_cast<std::size_t>(i) * width_, u_ + static_cast<std::size_t>(i + 1) * width_,
              out.ptr<float>(i));
  return stats;
}

TgvStats TgvSolver::solveTile(const cv::Mat &f, const cv::Mat &c, const TgvGuide &guide, const cv::Rect &roi,
                              const TgvParams &params, cv::Mat &out) {
  validate(params);
  validateInput(f, c);
  validateGuide(f, guide);
  const cv::Rect full(0, 0, f.cols, f.rows);
  if (roi.width < 0 || roi.height < 0 || (!roi.empty() && (roi & full) != roi))
    throw std::invalid_argument("tgv: tile roi outside the map");
  out.create(roi.size(), CV_32FC1);
  if (roi.empty())
    return {};
  const cv::Rect region = cv::Rect(roi.x - params.halo, roi.y - params.halo, roi.width + 2 * params.halo,
                                   roi.height + 2 * params.halo) &
                          full;
  TgvGuide sub = guide.empty() ? TgvGuide{} : TgvGuide{guide.gx(region), guide.gy(region), guide.weight(region)};
  if (!guide.start.empty()) sub.start = guide.start(region);
  const TgvStats stats = solve(f(region), c.empty() ? c : c(region), sub, params, tileOut_);
  tileOut_(roi - region.tl()).copyTo(out);
  return stats;
}

std::unique_ptr<TgvBackend> makeTgvBackend(std::string_view name) {
  if (name == "cpu")
    return std::make_unique<TgvSolver>();
  throw std::invalid_argument("tgv: unknown backend '" + std::string(name) + "' (known: cpu)");
}

cv::Mat tgvSolve(const cv::Mat &f, const cv::Mat &c, const TgvParams &params) {
  TgvSolver solver;
  cv::Mat out;
  solver.solve(f, c, params, out);
  return out;
}

cv::Mat tgvSolve(const cv::Mat &f, const cv::Mat &c, const TgvGuide &guide, const TgvParams &params) {
  TgvSolver solver;
  cv::Mat out;
  solver.solve(f, c, guide, params, out);
  return out;
}

cv::Mat tgvSolveTile(const cv::Mat &f, const cv::Mat &c, const cv::Rect &roi, const TgvParams &params) {
  TgvSolver solver;
  cv::Mat out;
  solver.solveTile(f, c, roi, params, out);
  return out;
}

cv::Mat tgvSolveTiled(const cv::Mat &f, const cv::Mat &c, const TgvParams &params) {
  validate(params);
  validateInput(f, c);
  cv::Mat result(f.size(), CV_32FC1);
  TgvSolver solver;
  const int t = params.tileSize;
  for (int y = 0; y < f.rows; y += t)
    for (int x = 0; x < f.cols; x += t) {
      const cv::Rect core(x, y, std::min(t, f.cols - x), std::min(t, f.rows - y));
      cv::Mat dst = result(core); // same size and type: solveTile writes into it in place
      solver.solveTile(f, c, core, params, dst);
    }
  return result;
}

} // namespace ici
