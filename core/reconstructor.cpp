#include "core/reconstructor.h"

#include <algorithm>
#include <cmath>

#include <fmt/format.h>
#include <fmt/ranges.h>

namespace ici {

void addReconSummary(Result &result, const ReconSetup &setup, const ReconStats &stats) {
  auto num = [](double v) { return fmt::format("{:.6g}", v); };
  result.summary["frames"] = std::to_string(stats.framesIn);
  result.summary["pairs_matched"] = std::to_string(stats.pairsMatched);
  result.summary["tiles"] = std::to_string(stats.tiles);
  if (stats.tgvSolves > 0)
    result.summary["tgv_iterations_mean"] =
        num(static_cast<double>(stats.tgvIterations) / static_cast<double>(stats.tgvSolves));
  if (std::isfinite(stats.tgvGapMedian)) result.summary["tgv_gap_median"] = num(stats.tgvGapMedian);
  if (setup.params.tgvEnabled && setup.params.tgv.normalWeight > 0.0f && stats.normalsOnlyCells >= 0) {
    result.summary["cells_normals_only"] = std::to_string(stats.normalsOnlyCells);
    result.summary["normal_outliers"] = std::to_string(stats.normalOutliers);
  }
  if (setup.params.anchorLimitPx > 0 && stats.unanchoredCells >= 0)
    result.summary["cells_unanchored"] = std::to_string(stats.unanchoredCells);
  result.summary["baselines_frames"] = fmt::format("[{}]", fmt::join(setup.geometry.baselines, ", "));
  result.summary["oversampling"] =
      setup.geometry.full() ? std::string("full") : std::to_string(setup.geometry.oversampling);
  if (stats.framesIn > 0)
    result.summary["rows_matched_per_frame"] =
        num(static_cast<double>(stats.rowsMatched) / static_cast<double>(stats.framesIn));
  result.summary["search_height_range_mm"] =
      "[" + num(setup.geometry.rootMinMm) + ", " + num(setup.geometry.rootMaxMm) + "]";
}

namespace {

FinisherSetup finisherSetup(const ReconSetup &s) {
  return {s.info, s.grid, s.params, s.heightUnitMm, s.geometry.sigmaRefMm};
}

} // namespace

Reconstructor::Reconstructor(const ScanInfo &info, const ScanPlan &plan, const ReconParams &params)
    : setup_(makeReconSetup(info, plan, params)), assembler_(info.lights) {
  for (size_t l = 0; l < info.lights.size(); ++l)
    stacks_.push_back(std::make_unique<LightStack>(setup_.geometry, setup_.params));
  integrator_ = std::make_unique<FrameIntegrator>(setup_);
  finisher_ = std::make_unique<TileFinisher>(finisherSetup(setup_));
  stats_.baselines = setup_.geometry.baselines;
  stats_.hMinMm = setup_.geometry.hMinMm;
  stats_.hMaxMm = setup_.geometry.hMaxMm;
}

void Reconstructor::addFrame(const FrameRecord &record, const cv::Mat &raw) {
  if (raw.rows != setup_.info.sensor.height || raw.cols != setup_.info.sensor.width)
    throw ReconError("frame " + std::to_string(record.index) + ": size differs from the sensor");
  const LightSequence &seq = setup_.plan.sequence;
  const int light = seq.lightOf(record.index);
  if (light != record.light)
    throw ReconError("frame " + std::to_string(record.index) + ": light " + std::to_string(record.light) +
                     " differs from the strobe sequence (" + std::to_string(light) + ")");
  ++stats_.framesIn;
  const auto tileSink = [&](const Tile &t) {
    ++stats_.tiles;
    if (tileCallback_) tileCallback_(t);
    assembler_.add(t);
  };
  const auto rowSink = [&](const GridRow &row) { finisher_->addRow(row, tileSink); };
  stacks_[static_cast<size_t>(light)]->push(seq.ordinalOf(record.index), record, raw, [&](FrameEstimate &e) {
    integrator_->add(light, e, rowSink);
    ++stats_.framesIntegrated;
  });
}

Result Reconstructor::finish() {
  const auto tileSink = [&](const Tile &t) {
    ++stats_.tiles;
    if (tileCallback_) tileCallback_(t);
    assembler_.add(t);
  };
  const auto rowSink = [&](const GridRow &row) { finisher_->addRow(row, tileSink); };
  for (size_t l = 0; l < stacks_.size(); ++l) {
    stacks_[l]->flush([&](FrameEstimate &e) {
      integrator_->add(static_cast<int>(l), e, rowSink);
      ++stats_.framesIntegrated;
    });
    stats_.pairsMatched += stacks_[l]->pairsMatched();
    stats_.rowsMatched += stacks_[l]->rowsMatched();
  }
  integrator_->finish(rowSink);
  finisher_->finish(tileSink);
  stats_.tgvSolves = static_cast<uint64_t>(finisher_->tgvSolves());
  stats_.tgvIterations = static_cast<uint64_t>(finisher_->tgvIterations());
  stats_.tgvGapMedian = finisher_->tgvGapMedian();
  stats_.normalsOnlyCells = finisher_->normalsOnlyCells();
  stats_.normalOutliers = finisher_->normalOutliers();
  stats_.unanchoredCells = finisher_->unanchoredCells();
  Result result = assembler_.assemble(setup_.grid.resultGrid(finisher_->rowsReceived()));
  summarize(result, setup_.heightUnitMm);
  addReconSummary(result, setup_, stats_);
  return result;
}

} // namespace ici
