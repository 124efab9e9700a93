#pragma once
// ici-eval: scores a result directory against the scan's ground truth and against a two-view
// StereoSGBM baseline built from the same scan (docs/eval.md). Functions here are reentrant; the
// SGBM baseline uses worker threads internally.

#include <array>
#include <filesystem>
#include <optional>
#include <string>
#include <vector>

#include <opencv2/core.hpp>

#include "core/geometry.h"
#include "core/io/scan_io.h"
#include "core/io/truth_io.h"

namespace ici::eval {

inline constexpr double kCompleteConfidence = 0.1; // completeness: finite and confidence >= this
inline constexpr double kHighConfidence = 0.5;     // "honest confidence" split
inline constexpr double kMaxFillDistanceCells =
    64.0; // a reported height farther than this from a measured cell is "far"

struct EvalOptions {
  std::optional<double> tolMm;                            // bad-pixel tolerance; default from the optics (docs/eval.md)
  bool sgbm = true;                                       // compute the SGBM baseline
  int sgbmStride = 1;                                     // use every n-th frame of each light as the SGBM reference
  int threads = 0;                                        // SGBM worker threads, 0 = hardware concurrency
  std::optional<std::pair<double, double>> heightRangeMm; // overrides truth height_range_mm for SGBM
};

// The evaluation region on the object (mm) and its lattice.
struct Region {
  double xMinMm = 0.0, xMaxMm = 0.0; // middle third of the columns at h = 0
  double yMinMm = 0.0, yMaxMm = 0.0; // points that cross the whole middle third of the rows
  Grid lattice;   // result-grid lattice (same pitch and phase) covering the region and all step rectangles
  cv::Mat mask;   // CV_8UC1 on lattice, 255 inside the region
  int pixels = 0; // region pixels with a finite truth
  cv::Mat hidden; // CV_8UC1 on lattice, 255 where no view of the middle third sees the point (markHidden); may be empty
  int hiddenPixels = 0; // region pixels with a finite truth marked hidden
};

struct StepMetrics {
  std::string name;
  double depthMm = 0.0;    // truth
  double measuredMm = NAN; // median(reference) − median(floor)
  double errorMm = NAN;    // measured − depth
  // The same depth from each light's own heights (the result's lights/ planes, before the lights are
  // fused and TGV runs), in the result's light order; NaN where a light has no height on floor or
  // reference. Shows whether a depth error is in the matching or after it. Filled for ours only.
  std::vector<double> lightMeasuredMm;
};

// One confidence decile of the reliability table: cells with confidence in [lo, lo + 0.1) (the last
// decile includes 1), their mean confidence and the fraction of them whose |error| <= tolerance.
struct ReliabilityBin {
  int cells = 0;
  double meanConfidence = NAN;
  double withinFraction = NAN;
};
inline constexpr int kReliabilityBins = 10;

// Reliability of the confidence as a probability of |error| <= tolerance, over the completeness cells
// with a finite height (docs/eval.md: region, finite truth, not hidden, finite height; any confidence;
// a non-finite confidence counts as 0, values are clamped to [0, 1]).
struct Reliability {
  std::array<ReliabilityBin, kReliabilityBins> bins;
  int cells = 0;
  double ece = NAN; // Σ cells_b / cells · |mean confidence_b − within fraction_b|
};

// Builds the table from (confidence, within tolerance) pairs.
Reliability reliabilityOf(const std::vector<std::pair<float, bool>> &cells);

struct MethodMetrics {
  int regionPixels = 0;                                              // region pixels with finite truth
  int seenPixels = 0;                                                // ... of which not hidden (completeness base)
  int finitePixels = 0;                                              // ... of which the method's height is finite
  double completenessPct = NAN;                                      // finite and confidence >= 0.1, % of seenPixels
  double rmseMm = NAN, maeMm = NAN, biasMm = NAN, medianAbsMm = NAN; // over finite pixels
  double badPct = NAN;                                               // |error| > tolerance, % of finite pixels
  std::vector<StepMetrics> steps;
  int normalPixels = 0;
  double normalMeanDeg = NAN, normalMedianDeg = NAN;
  int highConfPixels = 0, midConfPixels = 0; // c >= 0.5, 0.1 <= c < 0.5 (finite heights)
  double highConfBadPct = NAN, midConfBadPct = NAN;
  Reliability reliability;
  std::vector<std::pair<float, bool>> reliabilityCells; // its cells: (confidence, |error| <= tolerance)
  // Distance (result cells, Euclidean) from each region cell with a finite height to the nearest measured
  // cell (finite height, confidence >= 0.1, anywhere on the lattice): its maximum, and the cells farther
  // than kMaxFillDistanceCells. NaN when nothing was measured.
  double maxFillDistanceCells = NAN;
  int farFilledPixels = 0;
};

struct SgbmInfo {
  int pairs = 0;        // stereo pairs computed
  double shiftPx = 0.0; // mean |ΔT/p| of the pairs
  int minDisparity = 0; // in SGBM's convention (see docs/eval.md)
  int numDisparities = 0;
  double seconds = 0.0;
};

// Our heights on the result grid beyond the region: the rest of what a user gets (the field's outer thirds,
// the scan's ends). No hidden points are left out and there is no SGBM baseline there; it shows heights
// wrong at a high confidence where the region does not look.
struct BeyondRegion {
  int truthPixels = 0;         // result cells outside the region with a finite truth
  int finitePixels = 0;        // of those, with a finite height
  int highConfPixels = 0;      // of those, with confidence >= 0.5
  double highConfBadPct = NAN; // of those, |error| > the tolerance
};

struct EvalReport {
  std::string scanPath, resultPath;
  Sensor sensor;
  Optics optics;
  int frames = 0, lights = 0;
  double transportMinMm = 0.0, transportMaxMm = 0.0;
  Grid resultGrid;
  std::string resultStatus;
  double tolMm = 0.0;
  std::string tolSource; // "optics" or "--tol-mm"
  std::string scene;
  double heightMinMm = 0.0, heightMaxMm = 0.0;
  Region region;
  MethodMetrics ours;
  std::vector<std::string> lightNames; // the result's lights, the order of StepMetrics::lightMeasuredMm
  BeyondRegion beyond; // ours
  std::optional<MethodMetrics> sgbm;
  SgbmInfo sgbmInfo;
};

struct RepeatReport {
  std::string scanA, resultA, scanB, resultB;
  int pixels = 0, sgbmPixels = 0;
  double oursNoiseMm = NAN; // std((hA − hB) / √2) over the region of A
  double sgbmNoiseMm = NAN;
};

// --- building blocks (exposed for tests) ---

// Height tolerance of 0.25 px disparity at a baseline of H/3 px: |heightFromDisparity(0.25, H/3)|.
double defaultToleranceMm(const ScanInfo &info);

// Region of DESIGN-conform evaluation. Throws std::runtime_error if it is empty.
Region evalRegion(const ScanInfo &info, const std::vector<FrameRecord> &frames, const Grid &resultGrid,
                  const std::vector<TruthStep> &steps);

// Marks in region.hidden the pixels that the scene hides from every view of the middle third of the
// field of view: for views at rows H/3 … 2H/3 (kHiddenViews of them, evenly spaced), the ray from the
// truth surface point towards the camera (DESIGN §1) is marched over the truth height map; a pixel is
// hidden when the surface rises above every one of its rays. Such a point is not "seen by the middle
// third" and no method can measure it, so completeness does not count it; a height a method reports
// there is still scored (docs/eval.md). truthL: the truth resampled on region.lattice.
inline constexpr int kHiddenViews = 9;
void markHidden(Region &region, const ScanInfo &info, const std::vector<FrameRecord> &frames, const Truth &truth,
                const cv::Mat &truthL);

// Bilinear resampling of src (on srcGrid) at the pixel centres of dst. NaN outside src or where a
// contributing (non-zero weight) neighbour is NaN.
cv::Mat resampleBilinear(const cv::Mat &src, const Grid &srcGrid, const Grid &dstGrid);

// Normals (nx, ny, nz) of a height map by central differences: n ∝ (−∂h/∂X, −∂h/∂Y, 1).
cv::Mat normalsFromHeight(const cv::Mat &heightMm, double pitchMm);

// Metrics of one method on the region lattice. height/confidence/normals are on region.lattice;
// normals may be empty.
MethodMetrics computeMetrics(const Region &region, const cv::Mat &truthMm, const cv::Mat &heightMm,
                             const cv::Mat &confidence, const cv::Mat &normals, const cv::Mat &truthNormals,
                             double tolMm, const std::vector<TruthStep> &steps);

// A step's measured depth on `lattice`: median(height over its references) − median(height over its floor),
// finite heights only; NaN where either has none.
double stepDepthMm(const Grid &lattice, const cv::Mat &heightMm, const TruthStep &step);

// Two-view StereoSGBM baseline on `lattice` (docs/eval.md). Returns CV_32FC1 heights, NaN where no
// estimate landed.
cv::Mat sgbmBaseline(const ScanReader &scan, const Grid &lattice, double heightMinMm, double heightMaxMm,
                     const EvalOptions &opts, SgbmInfo *info = nullptr);

// --- whole evaluations ---

EvalReport evaluate(const std::filesystem::path &scan, const std::filesystem::path &result,
                    const EvalOptions &opts = {});
RepeatReport evaluateRepeat(const std::filesystem::path &scanA, const std::filesystem::path &resultA,
                            const std::filesystem::path &scanB, const std::filesystem::path &resultB,
                            const EvalOptions &opts = {});

std::string formatTable(const EvalReport &r);
std::string formatTable(const RepeatReport &r);
std::string toJson(const EvalReport &r);
std::string toJson(const RepeatReport &r);

} // namespace ici::eval
