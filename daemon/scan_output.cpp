#include "daemon/scan_output.h"

#include <algorithm>
#include <charconv>
#include <chrono>
#include <cmath>
#include <ctime>
#include <optional>
#include <string_view>

#include <fmt/format.h>
#include <spdlog/spdlog.h>
#include <yaml-cpp/yaml.h>

#include "core/clock.h"
#include "core/io/result_io.h"
#include "core/io/scan_io.h"
#include "core/io/tile_dirs.h"
#include "core/result_assembler.h"
#include "daemon/control/json.h"
#include "daemon/pipeline.h"

namespace ici {

namespace {

// A summary value (core/result.h keeps them as text) as a number when the whole text is one ("nan" and
// "inf" included: the builder writes those as null).
std::optional<double> summaryNumber(std::string_view v) {
  while (!v.empty() && v.front() == ' ') v.remove_prefix(1);
  while (!v.empty() && v.back() == ' ') v.remove_suffix(1);
  if (v.empty()) return std::nullopt;
  const std::string text(v);
  char *end = nullptr;
  const double d = std::strtod(text.c_str(), &end);
  if (end != text.c_str() + text.size()) return std::nullopt;
  return d;
}

// "[1, 2, 4, 8]" as the JSON array [1,2,4,8] when every item is a finite number, so that a reader gets a
// list (issue 23: lists are lists), as result.yaml writes it (core/result.h); anything else stays a string.
std::optional<std::string> summaryNumberList(std::string_view v) {
  const auto items = summaryListItems(v);
  if (!items || items->empty()) return std::nullopt;
  std::string out = "[";
  for (const std::string_view item : *items) {
    const auto d = summaryNumber(item);
    if (!d || !std::isfinite(*d)) return std::nullopt;
    char buf[32];
    const auto r = std::to_chars(buf, buf + sizeof buf, *d);
    if (out.size() > 1) out += ',';
    out.append(buf, r.ptr);
  }
  return out + "]";
}

std::string isoUtc(int64_t realNs) {
  const std::time_t secs = static_cast<std::time_t>(realNs / 1'000'000'000);
  std::tm tm{};
  gmtime_r(&secs, &tm);
  char buf[32];
  std::strftime(buf, sizeof buf, "%Y-%m-%dT%H:%M:%S", &tm);
  return fmt::format("{}.{:03d}Z", buf, static_cast<int>((realNs / 1'000'000) % 1000));
}


void addVerdictSummary(Result &result, const ScanContext &scan) {
  result.summary["recipe_index"] = std::to_string(scan.recipeIndex);
  result.summary["recipe"] = scan.recipeName;
  result.summary["verdict"] = verdictName(scan.verdict.result);
  std::string reasons;
  for (const auto &r : scan.verdict.reasons) reasons += (reasons.empty() ? "" : "; ") + r;
  result.summary["verdict_reasons"] = reasons;
}

// Temporary names of writeFileAtomic (".NAME.tmp.PID.N"): what a write cut short by a kill leaves.
bool isTemporaryName(const std::string &name) {
  return name.size() > 1 && name[0] == '.' && name.find(".tmp.") != std::string::npos;
}

void removeTemporaries(const std::filesystem::path &dir) {
  std::error_code ec;
  for (auto it = std::filesystem::recursive_directory_iterator(dir, ec);
       !ec && it != std::filesystem::recursive_directory_iterator(); it.increment(ec))
    if (it->is_regular_file(ec) && isTemporaryName(it->path().filename().string())) std::filesystem::remove(it->path(), ec);
}

} // namespace

void ScanOutput::writeClosedAsFailed(const ClosedScan &c) {
  removeTemporaries(c.dir);
  Result result;
  result.grid.pitchMm = 1.0;
  result.status = "failed";
  result.failure = c.message;
  result.summary["recipe_index"] = std::to_string(c.recipeIndex);
  result.summary["recipe"] = c.recipeName;
  result.summary["verdict"] = "fail";
  result.summary["verdict_reasons"] = "scan failed: " + c.message;
  writeResult(c.dir, result);
  json::ObjectBuilder fault;
  fault.add("code", static_cast<int>(c.code)).add("name", faultName(c.code)).add("message", c.message);
  json::ObjectBuilder recipe;
  recipe.add("index", c.recipeIndex).add("name", c.recipeName);
  json::ObjectBuilder doc;
  doc.add("format", "icid-scan/1")
      .add("scan_id", c.dir.filename().string())
      .add("part_id", c.partId)
      .add("status", "failed")
      .addRaw("recipe", recipe.str())
      .addRaw("verdict", verdictJson(failedScanVerdict("failed", c.message)))
      .addRaw("fault", fault.str())
      .add("started_at", c.startedAt)
      .add("recovered", true);
  writeFileAtomic(c.dir / "scan.json", doc.str() + "\n");
  std::filesystem::remove(c.dir / kScanRunningMarker);
}

std::vector<std::string> recoverInterruptedScans(const std::filesystem::path &root) {
  std::vector<std::string> closed;
  std::error_code ec;
  if (!std::filesystem::is_directory(root, ec)) return closed;
  std::vector<std::filesystem::path> dirs;
  for (const auto &e : std::filesystem::directory_iterator(root, ec))
    if (e.is_directory(ec)) dirs.push_back(e.path());
  std::sort(dirs.begin(), dirs.end());
  for (const auto &dir : dirs) {
    const bool marker = std::filesystem::exists(dir / kScanRunningMarker, ec);
    // A directory of a daemon without the marker: tiles but no scan.json is a scan it never finished.
    const bool unfinished = marker || (std::filesystem::is_directory(dir / "tiles", ec) &&
                                       !std::filesystem::exists(dir / "scan.json", ec));
    if (!unfinished) continue;
    const std::string id = dir.filename().string();
    uint32_t partId = 0;
    uint16_t recipeIndex = 0;
    std::string recipeName = "default", startedAt;
    if (marker) {
      try { // written by begin() (JSON, which YAML reads); a torn or foreign one leaves the defaults
        const YAML::Node m = YAML::LoadFile((dir / kScanRunningMarker).string());
        partId = m["part_id"].as<uint32_t>(0);
        recipeIndex = m["recipe"]["index"].as<uint16_t>(0);
        recipeName = m["recipe"]["name"].as<std::string>("default");
        startedAt = m["started_at"].as<std::string>("");
      } catch (const std::exception &e) {
        spdlog::warn("{}: unreadable ({}); closing the scan without its ids", (dir / kScanRunningMarker).string(), e.what());
      }
    }
    ScanOutput::ClosedScan c{dir, partId, recipeIndex, recipeName, startedAt, FaultCode::Interrupted,
                             "interrupted: the daemon stopped during the scan"};
    try {
      ScanOutput::writeClosedAsFailed(c);
    } catch (const std::exception &e) {
      throw std::runtime_error(fmt::format("cannot close the interrupted scan {}: {}", dir.string(), e.what()));
    }
    spdlog::warn("scan {} (part {}) was interrupted: the daemon stopped during the scan; closed as failed", id, partId);
    closed.push_back(id);
  }
  return closed;
}

std::string verdictJson(const Verdict &v) {
  std::string reasons = "[";
  for (size_t i = 0; i < v.reasons.size(); ++i) reasons += (i ? "," : "") + json::quote(v.reasons[i]);
  reasons += "]";
  std::string checks = "[";
  for (size_t i = 0; i < v.checks.size(); ++i) {
    const VerdictCheck &c = v.checks[i];
    json::ObjectBuilder o;
    o.add("name", c.name).add("value", c.value).add("limit", c.limit).add("ok", c.ok);
    checks += (i ? "," : "") + o.str();
  }
  checks += "]";
  json::ObjectBuilder w;
  w.add("result", verdictName(v.result)).addRaw("reasons", reasons).addRaw("checks", checks);
  return w.str();
}

ScanOutput::ScanOutput(std::filesystem::path root, bool keepTiles) : root_(std::move(root)), keepTiles_(keepTiles) {}

void ScanOutput::begin(const ScanContext &scan) {
  if (unclosed_) { // the last scan's failed result could not be written (disk full): try again now
    try {
      writeClosedAsFailed(*unclosed_);
      spdlog::info("scan {}: its failed result is written now (fault {}: {})", unclosed_->dir.filename().string(),
                   faultName(unclosed_->code), unclosed_->message);
      unclosed_.reset();
    } catch (const std::exception &e) {
      spdlog::warn("scan {}: its failed result still cannot be written: {}", unclosed_->dir.filename().string(), e.what());
    }
  }
  tiles_.clear();
  lights_ = scan.setup.info.lights;
  lightNames_.clear();
  for (const auto &l : lights_) lightNames_.push_back(l.name);
  const auto dir = scanDir(scan) / "tiles";
  tileDir_ = dir;
  std::error_code ec;
  std::filesystem::create_directories(dir, ec);
  if (ec) throw std::runtime_error(fmt::format("cannot create {}: {}", dir.string(), ec.message()));
  // The marker recoverInterruptedScans() reads after a kill: the ids the scan would otherwise lose.
  json::ObjectBuilder recipe;
  recipe.add("index", scan.recipeIndex).add("name", scan.recipeName);
  json::ObjectBuilder marker;
  marker.add("format", "icid-scan/1")
      .add("scan_id", scan.id)
      .add("part_id", scan.partId)
      .add("status", "running")
      .addRaw("recipe", recipe.str())
      .add("started_at", isoUtc(scan.startRealNs));
  writeFileAtomic(scanDir(scan) / kScanRunningMarker, marker.str() + "\n", Durability::kNoSync);
}

void ScanOutput::addTile(const Tile &tile) {
  const auto out = tileDirOf(tileDir_, tile.tileRow, tile.tileCol);
  writeTileDir(out, tile, lightNames_);
  tiles_.push_back(out);
}

void ScanOutput::finish(ScanContext &scan, bool aborted, const std::vector<StageSnapshot> &stages,
                        const LatencyHistogram &tileLatency) {
  try {
    writeFinished(scan, aborted, stages, tileLatency);
  } catch (const std::exception &e) {
    // Remembered so that the directory is closed as failed, with this reason, once writing works again
    // (the next begin()); until then nothing in it looks complete (no scan.json, result.yaml removed).
    unclosed_ = ClosedScan{scanDir(scan), scan.partId, scan.recipeIndex, scan.recipeName, isoUtc(scan.startRealNs),
                           scan.failed() ? scan.code() : FaultCode::Output, // the first cause, as the daemon reports it
                           scan.failed() ? scan.failure() : std::string(e.what())};
    throw;
  }
}

void ScanOutput::writeFinished(ScanContext &scan, bool aborted, const std::vector<StageSnapshot> &stages,
                               const LatencyHistogram &tileLatency) {
  const auto dir = scanDir(scan);
  std::filesystem::create_directories(dir);
  const int64_t rows = scan.rows.load();
  const Grid grid = scan.setup.grid.resultGrid(std::max<int64_t>(rows, 0));
  const bool ok = !aborted && !scan.failed() && rows > 0;
  Result result;
  if (ok) {
    const bool normals = scan.setup.params.photometric.enabled && lights_.size() >= 3;
    result = emptyResult(grid, lights_, normals);
    placeTileDirs(result, tiles_);
    summarize(result, scan.setup.heightUnitMm);
    ReconStats stats;
    stats.framesIn = scan.framesMatched.load();
    stats.tiles = scan.tilesWritten.load();
    stats.tgvSolves = scan.tgvSolves.load();
    stats.tgvIterations = scan.tgvIterations.load();
    stats.tgvGapMedian = scan.tgvGapMedian.load();
    stats.normalsOnlyCells = scan.normalsOnlyCells.load();
    stats.normalOutliers = scan.normalOutliers.load();
    stats.unanchoredCells = scan.unanchoredCells.load();
    addReconSummary(result, scan.setup, stats);
    result.summary.erase("pairs_matched");
    result.summary.erase("rows_matched_per_frame"); // counted per stack, which the daemon does not gather
  } else {
    result.grid = grid;
    if (!(result.grid.pitchMm > 0)) result.grid.pitchMm = 1.0;
    result.status = "failed";
    result.failure = scan.failed() ? scan.failure() : (aborted ? "aborted" : "no grid rows were completed");
  }
  const std::string status = ok ? "ok" : (scan.code() == FaultCode::Aborted || (aborted && !scan.failed())) ? "aborted" : "failed";
  // One pass over the recipe's region of the assembled rasters; a scan that did not complete never passes.
  scan.verdict = ok ? judge(result.height, result.confidence, result.grid, scan.tolerances)
                    : failedScanVerdict(status, result.failure);
  addVerdictSummary(result, scan);
  writeResult(dir, result);
  if (ok && !keepTiles_) std::filesystem::remove_all(dir / "tiles");

  // scan.json: everything a person or a line system wants to know about the scan, in one file.
  const int64_t now = monotonicNs();
  json::ObjectBuilder counters;
  counters.add("frames_acquired", static_cast<int64_t>(scan.framesAcquired.load()))
      .add("frames_dropped", static_cast<int64_t>(scan.framesDropped.load()))
      .add("frames_matched", static_cast<int64_t>(scan.framesMatched.load()))
      .add("estimates_integrated", static_cast<int64_t>(scan.estimatesIntegrated.load()))
      .add("rows", rows)
      .add("tiles", static_cast<int64_t>(scan.tilesWritten.load()))
      .add("frames_recorded", static_cast<int64_t>(scan.framesRecorded.load()))
      .add("record_dropped", static_cast<int64_t>(scan.recordDropped.load()))
      .add("light_mismatches", static_cast<int64_t>(scan.lightMismatches.load()))
      .add("encoder_fallback_frames", static_cast<int64_t>(scan.encoderFallbackFrames.load()))
      .add("encoder_origin_mm", scan.encoderOriginMm.load())
      .add("tgv_tiles_helped", static_cast<int64_t>(scan.tgvTilesHelped.load()));
  json::ObjectBuilder summary;
  for (const auto &[k, v] : result.summary) {
    if (const auto d = summaryNumber(v))
      summary.add(k, *d);
    else if (const auto list = summaryNumberList(v))
      summary.addRaw(k, *list);
    else
      summary.add(k, v);
  }
  const std::string stageJson = stagesJson(stages);
  json::ObjectBuilder g;
  g.add("origin_x_mm", grid.x0Mm).add("origin_y_mm", grid.y0Mm).add("pitch_mm", grid.pitchMm);
  g.add("width", grid.width).add("height", grid.height);
  json::ObjectBuilder fault;
  fault.add("code", static_cast<int>(scan.code())).add("name", faultName(scan.code())).add("message", scan.failure());
  json::ObjectBuilder latency; // last frame that sees a tile → the tile written
  latency.add("count", static_cast<int64_t>(tileLatency.count()))
      .add("p50_ms", tileLatency.quantileMs(0.5))
      .add("p99_ms", tileLatency.quantileMs(0.99));
  json::ObjectBuilder recipe;
  recipe.add("index", scan.recipeIndex).add("name", scan.recipeName);
  const int64_t acqEnd = scan.acquisitionEndMonoNs.load();
  json::ObjectBuilder doc;
  doc.add("format", "icid-scan/1")
      .add("scan_id", scan.id)
      .add("part_id", scan.partId)
      .add("status", status)
      .addRaw("recipe", recipe.str())
      .addRaw("verdict", verdictJson(scan.verdict))
      .addRaw("fault", fault.str())
      .add("started_at", isoUtc(scan.startRealNs))
      .add("acquisition_s", acqEnd > 0 ? static_cast<double>(acqEnd - scan.startMonoNs) / 1e9 : 0.0)
      .add("duration_s", static_cast<double>(now - scan.startMonoNs) / 1e9)
      .addRaw("counters", counters.str())
      .addRaw("grid", g.str())
      .addRaw("summary", summary.str())
      .addRaw("stages", stageJson)
      .addRaw("tile_latency", latency.str())
      .add("recording", scan.recording ? scan.id : "");
  writeFileAtomic(dir / "scan.json", doc.str() + "\n");
  // What the scan event at the end repeats (DDS): the same result, so a subscriber writes the same files.
  ScanOutcome &o = scan.outcome;
  o.status = status;
  o.failure = result.failure;
  o.grid = result.grid;
  o.normals = !result.normals.empty();
  o.lights.clear();
  for (const auto &l : result.lights) o.lights.push_back(l.name);
  o.summary = result.summary;
  o.scanJson = doc.str() + "\n";
  std::error_code ec; // the scan is complete now: a marker that cannot be removed must not fail it
  std::filesystem::remove(dir / kScanRunningMarker, ec);
  if (ec) spdlog::warn("scan {}: cannot remove {}: {}", scan.id, (dir / kScanRunningMarker).string(), ec.message());
  spdlog::info("scan {} {}: {} frames ({} dropped), {} tiles{}{}", scan.id, status, scan.framesAcquired.load(),
               scan.framesDropped.load(), scan.tilesWritten.load(), ok ? "" : ": ", ok ? "" : result.failure);
}

} // namespace ici
