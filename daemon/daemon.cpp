#include "daemon/daemon.h"

#include <time.h>

#include <ctime>
#include <fstream>
#include <sstream>

#include <fmt/format.h>
#include <spdlog/spdlog.h>

#include "core/clock.h"
#include "core/io/result_io.h"
#include "daemon/control/json.h"
#include "daemon/journal.h"
#include "daemon/scan_output.h"

namespace ici {

namespace {

double parseOr(const std::map<std::string, std::string> &m, const std::string &key) {
  const auto it = m.find(key);
  if (it == m.end()) return 0.0;
  try {
    return std::stod(it->second);
  } catch (const std::exception &) {
    return 0.0;
  }
}

} // namespace

const char *stateName(DaemonState s) {
  switch (s) {
  case DaemonState::Idle: return "idle";
  case DaemonState::Scanning: return "scanning";
  case DaemonState::Processing: return "processing";
  case DaemonState::Fault: return "fault";
  }
  return "unknown";
}

Daemon::Daemon(const DaemonConfig &config, std::unique_ptr<Camera> camera, PipelineDevices devices)
    : config_(config),
      pipeline_(config, std::move(camera),
                PipelineCallbacks{[this](ScanContext &s) { onAcquisitionEnded(s); },
                                  [this](ScanContext &s) { onScanFinished(s); }, nullptr,
                                  [this] { return healthInfo(); }},
                std::move(devices)),
      startMonoNs_(monotonicNs()) {}

Daemon::~Daemon() { shutdown(std::chrono::seconds(5)); }

void Daemon::startPipeline() { pipeline_.start(); }

void Daemon::shutdown(std::chrono::milliseconds timeout) {
  {
    std::lock_guard lock(mutex_);
    if (state_ == DaemonState::Scanning || state_ == DaemonState::Processing) {
      if (current_) current_->fail(FaultCode::Aborted, "daemon shutting down");
      pipeline_.abortScan("daemon shutting down");
    }
  }
  if (!waitIdle(timeout)) spdlog::warn("shutdown: the running scan did not finish within {} ms", timeout.count());
  pipeline_.shutdown();
}

CommandOutcome Daemon::reject(const char *command, Refusal refusal, const std::string &why) {
  ++rejected_;
  spdlog::warn("{} rejected: {}", command, why);
  return {false, refusal, why};
}

std::string Daemon::newScanId() {
  const int64_t ns = realtimeNs();
  const std::time_t secs = static_cast<std::time_t>(ns / 1'000'000'000);
  std::tm tm{};
  gmtime_r(&secs, &tm);
  char buf[32];
  std::strftime(buf, sizeof buf, "%Y%m%dT%H%M%SZ", &tm);
  return fmt::format("{}-{:04d}", buf, scans_ % 10000);
}

ReconSetup Daemon::setupFor(const Recipe &recipe, std::string &error) const {
  const auto sensor = pipeline_.sensor();
  if (!sensor) {
    error = "camera not connected: " + pipeline_.cameraError();
    return {};
  }
  ReconParams params = config_.recon;
  if (recipe.heightRangeMm) params.match.heightRangeMm = recipe.heightRangeMm; // the matcher searches the recipe's range
  try {
    if (const auto src = pipeline_.sourceScan()) return makeReconSetup(src->info, src->plan, params);
    const ScanInfo info = liveScanInfo(config_, *sensor);
    std::vector<int> pattern = config_.geometry.sequence;
    if (pattern.empty())
      for (int l = 0; l < static_cast<int>(info.lights.size()); ++l) pattern.push_back(l);
    ScanPlan plan{LightSequence(pattern), config_.transport.frameStepMm, 0.0};
    if (plan.frameStepMm == 0.0) {
      const double fps = nominalFrameRateHz(config_.camera);
      if (!(fps > 0)) {
        error = "transport.frame_step_mm is 0 and the camera has no configured frame rate: set one of them";
        return {};
      }
      plan.frameStepMm = config_.transport.speedMmS / fps;
    }
    return makeReconSetup(info, plan, params);
  } catch (const std::exception &e) {
    error = std::string("cannot reconstruct with this set-up: ") + e.what();
    return {};
  }
}

CommandOutcome Daemon::start(std::optional<uint32_t> partId, uint16_t recipeIndex) {
  std::lock_guard lock(mutex_);
  if (recipeIndex >= recipeCount())
    return reject("start", Refusal::UnknownRecipe,
                  fmt::format("no recipe {} (the config has {})", recipeIndex,
                              config_.recipes.empty() ? std::string("only the implicit recipe 0")
                                                      : fmt::format("recipes 0..{}", config_.recipes.size() - 1)));
  if (state_ != DaemonState::Idle)
    return reject("start", Refusal::WrongState, fmt::format("not idle (state {}{})", stateName(state_),
                              state_ == DaemonState::Fault ? ": reset first" : ""));
  if (!pipeline_.cameraConnected()) return reject("start", Refusal::Unavailable, "camera not connected: " + pipeline_.cameraError());
  if (const Encoder *enc = pipeline_.encoder(); enc && !enc->fresh() && config_.transport.encoder.fallback == "fault")
    return reject("start", Refusal::Unavailable, enc->status());
  const Recipe recipe = recipeAt(config_, recipeIndex);
  std::string error;
  ReconSetup setup = setupFor(recipe, error);
  if (!error.empty()) return reject("start", Refusal::Unavailable, error);
  auto scan = std::make_unique<ScanContext>();
  scan->id = newScanId();
  scan->partId = partId.value_or(defaultPart_);
  scan->recipeIndex = recipeIndex;
  scan->recipeName = recipe.name;
  scan->tolerances = recipe.tolerances();
  scan->setup = std::move(setup);
  scan->recording = !config_.record.dir.empty();
  scan->startRealNs = realtimeNs();
  scan->startMonoNs = monotonicNs();
  scan->terminalStagesLeft.store(1 + (scan->recording ? 1 : 0) + (pipeline_.publishing() ? 1 : 0));
  ++scans_;
  ++accepted_;
  state_ = DaemonState::Scanning;
  current_ = std::move(scan);
  {
    const std::string line = fmt::format("scan {} started (part {}, recipe {} '{}')", current_->id, current_->partId,
                                         recipeIndex, recipe.name);
    spdlog::info("{}", line);
    journal::send(journal::kInfo, line,
                  {{"SCAN_ID", current_->id}, {"PART_ID", std::to_string(current_->partId)}, {"RECIPE", recipe.name}});
  }
  pipeline_.beginScan(current_.get());
  pipeline_.requestHealth();
  changed_.notify_all();
  return {};
}

CommandOutcome Daemon::stop() {
  std::lock_guard lock(mutex_);
  if (state_ != DaemonState::Scanning) return reject("stop", Refusal::WrongState, fmt::format("not scanning (state {})", stateName(state_)));
  ++accepted_;
  pipeline_.stopScan();
  return {};
}

CommandOutcome Daemon::abort(const std::string &why) {
  std::lock_guard lock(mutex_);
  if (state_ != DaemonState::Scanning && state_ != DaemonState::Processing)
    return reject("abort", Refusal::WrongState, fmt::format("no scan running (state {})", stateName(state_)));
  ++accepted_;
  if (current_) current_->fail(FaultCode::Aborted, why);
  pipeline_.abortScan(why);
  return {};
}

CommandOutcome Daemon::reset() {
  std::lock_guard lock(mutex_);
  if (state_ != DaemonState::Fault) return reject("reset", Refusal::WrongState, fmt::format("no fault to reset (state {})", stateName(state_)));
  ++accepted_;
  state_ = DaemonState::Idle;
  faultCode_ = FaultCode::None;
  faultMessage_.clear();
  pipeline_.requestHealth();
  changed_.notify_all();
  spdlog::info("fault reset");
  return {};
}

void Daemon::onAcquisitionEnded(ScanContext &scan) {
  std::lock_guard lock(mutex_);
  if (current_.get() == &scan && state_ == DaemonState::Scanning) {
    state_ = DaemonState::Processing;
    pipeline_.requestHealth();
    changed_.notify_all();
  }
}

void Daemon::onScanFinished(ScanContext &scan) {
  // Results (and the recording) are complete: read the summary the output stage wrote.
  std::lock_guard lock(mutex_);
  ScanReport r;
  r.id = scan.id;
  r.partId = scan.partId;
  r.frames = scan.framesAcquired.load();
  r.dropped = scan.framesDropped.load();
  r.tiles = scan.tilesWritten.load();
  r.status = scan.failed() ? (scan.code() == FaultCode::Aborted ? "aborted" : "failed") : "ok";
  r.recipeIndex = scan.recipeIndex;
  r.recipeName = scan.recipeName;
  // The output stage judged the result; a stage that failed the scan after it (the recorder) overrules.
  r.verdict = scan.failed() ? failedScanVerdict(r.status, scan.failure()) : scan.verdict;
  try { // result.yaml only: the summary, not the rasters
    const auto path = std::filesystem::path(config_.output.dir) / scan.id / "result.yaml";
    std::ifstream in(path);
    std::stringstream text;
    text << in.rdbuf();
    const Result res = parseResultYaml(text.str(), path.string());
    r.meanConfidence = parseOr(res.summary, "mean_confidence");
    r.coverage = parseOr(res.summary, "coverage");
  } catch (const std::exception &) {
    // A failed scan may have no summary: its report keeps zeros.
  }
  std::string reasons;
  for (const auto &why : r.verdict.reasons) reasons += (reasons.empty() ? " (" : "; ") + why;
  if (!reasons.empty()) reasons += ")";
  const std::string verdictLine = fmt::format("scan {} part {} recipe {} '{}': verdict {}{}", r.id, r.partId,
                                              r.recipeIndex, r.recipeName, verdictName(r.verdict.result), reasons);
  spdlog::info("{}", verdictLine);
  journal::send(journal::kInfo, verdictLine,
                {{"SCAN_ID", r.id},
                 {"PART_ID", std::to_string(r.partId)},
                 {"RECIPE", r.recipeName},
                 {"VERDICT", verdictName(r.verdict.result)},
                 {"SCAN_STATUS", r.status}});
  last_ = r;
  ++finishedScans_;
  if (scan.failed()) {
    ++failedScans_;
    // An abort is a person's decision, not a fault of the line: back to idle.
    if (scan.code() == FaultCode::Aborted) {
      state_ = DaemonState::Idle;
    } else {
      state_ = DaemonState::Fault;
      faultCode_ = scan.code();
      faultMessage_ = scan.failure();
      const std::string line = fmt::format("scan {} failed: {} ({})", scan.id, faultMessage_, faultName(faultCode_));
      spdlog::error("{}", line);
      journal::send(journal::kError, line,
                    {{"SCAN_ID", scan.id},
                     {"PART_ID", std::to_string(scan.partId)},
                     {"FAULT", faultName(faultCode_)},
                     {"FAULT_CODE", std::to_string(static_cast<int>(faultCode_))},
                     {"FAULT_MESSAGE", faultMessage_}});
    }
  } else {
    state_ = DaemonState::Idle;
  }
  if (current_.get() == &scan) retired_.push_back(std::move(current_));
  // Stages drop their pointer to a scan when they pass its End; two scans back nobody holds it.
  while (retired_.size() > 2) retired_.pop_front();
  pipeline_.requestHealth();
  changed_.notify_all();
}

DaemonState Daemon::state() const {
  std::lock_guard lock(mutex_);
  return state_;
}

bool Daemon::waitIdle(std::chrono::milliseconds timeout) const {
  std::unique_lock lock(mutex_);
  return changed_.wait_for(lock, timeout, [&] {
    return state_ == DaemonState::Idle || state_ == DaemonState::Fault;
  });
}

uint64_t Daemon::acceptedCommands() const {
  std::lock_guard lock(mutex_);
  return accepted_;
}

uint64_t Daemon::rejectedCommands() const {
  std::lock_guard lock(mutex_);
  return rejected_;
}

std::optional<ScanReport> Daemon::lastScan() const {
  std::lock_guard lock(mutex_);
  return last_;
}

DaemonCounters Daemon::counters() const {
  std::lock_guard lock(mutex_);
  DaemonCounters c;
  c.state = state_;
  c.acceptedCommands = accepted_;
  c.rejectedCommands = rejected_;
  c.faultCode = faultCode_;
  if (const ScanContext *s = current_.get()) {
    c.partId = s->partId;
    c.recipe = s->recipeIndex; // verdict stays None until this scan has finished
    c.framesAcquired = s->framesAcquired.load();
    c.framesDropped = s->framesDropped.load();
    c.tiles = s->tilesWritten.load();
  } else if (last_) {
    c.partId = last_->partId;
    c.recipe = last_->recipeIndex;
    c.verdict = last_->verdict.result;
    c.framesAcquired = last_->frames;
    c.framesDropped = last_->dropped;
    c.tiles = last_->tiles;
  }
  if (last_) {
    c.meanConfidence = last_->meanConfidence;
    c.coverage = last_->coverage;
  }
  c.cameraConnected = pipeline_.cameraConnected();
  c.uptimeS = static_cast<double>(monotonicNs() - startMonoNs_) / 1e9;
  c.scansCompleted = finishedScans_;
  return c;
}

std::string Daemon::statusJson() const {
  std::lock_guard lock(mutex_);
  json::ObjectBuilder w;
  w.add("state", stateName(state_));
  const ScanContext *s = current_.get();
  if (s) {
    w.add("scan_id", s->id).add("part_id", s->partId).add("recipe", s->recipeIndex);
    w.add("frames", static_cast<int64_t>(s->framesAcquired.load()))
        .add("dropped", static_cast<int64_t>(s->framesDropped.load()))
        .add("tiles", static_cast<int64_t>(s->tilesWritten.load()));
  } else if (last_) {
    w.add("scan_id", last_->id).add("part_id", last_->partId).add("recipe", last_->recipeIndex);
    w.add("frames", static_cast<int64_t>(last_->frames))
        .add("dropped", static_cast<int64_t>(last_->dropped))
        .add("tiles", static_cast<int64_t>(last_->tiles));
  } else {
    w.addNull("scan_id").addNull("part_id").addNull("recipe").add("frames", 0).add("dropped", 0).add("tiles", 0);
  }
  if (faultCode_ != FaultCode::None) {
    json::ObjectBuilder f;
    f.add("code", static_cast<int>(faultCode_)).add("name", faultName(faultCode_)).add("message", faultMessage_);
    w.addRaw("fault", f.str());
  } else {
    w.addNull("fault");
  }
  if (last_) {
    json::ObjectBuilder l;
    l.add("scan_id", last_->id)
        .add("part_id", last_->partId)
        .add("status", last_->status)
        .add("frames", static_cast<int64_t>(last_->frames))
        .add("dropped", static_cast<int64_t>(last_->dropped))
        .add("tiles", static_cast<int64_t>(last_->tiles))
        .add("mean_confidence", last_->meanConfidence)
        .add("coverage", last_->coverage);
    json::ObjectBuilder recipe;
    recipe.add("index", last_->recipeIndex).add("name", last_->recipeName);
    l.addRaw("recipe", recipe.str()).addRaw("verdict", verdictJson(last_->verdict));
    w.addRaw("last_scan", l.str());
  } else {
    w.addNull("last_scan");
  }
  w.add("camera_connected", pipeline_.cameraConnected());
  w.add("scans", static_cast<int64_t>(scans_)).add("failed_scans", static_cast<int64_t>(failedScans_));
  w.add("commands_accepted", static_cast<int64_t>(accepted_))
      .add("commands_rejected", static_cast<int64_t>(rejected_));
  w.add("uptime_s", static_cast<double>(monotonicNs() - startMonoNs_) / 1e9);
  return w.str();
}

std::string Daemon::healthJson() const {
  const CameraHealth c = pipeline_.cameraHealth();
  json::ObjectBuilder cam;
  cam.add("connected", pipeline_.cameraConnected())
      .add("frames_completed", static_cast<int64_t>(c.framesCompleted))
      .add("frames_incomplete", static_cast<int64_t>(c.framesIncomplete))
      .add("underruns", static_cast<int64_t>(c.underruns))
      .add("missing_packets", static_cast<int64_t>(c.missingPackets))
      .add("resent_packets", static_cast<int64_t>(c.resentPackets))
      .add("reconnects", static_cast<int64_t>(c.reconnects))
      .add("last_error", pipeline_.cameraError().empty() ? c.lastError : pipeline_.cameraError());
  const std::string stages = stagesJson(pipeline_.stages());
  json::ObjectBuilder tl;
  tl.add("count", static_cast<int64_t>(pipeline_.tileLatency().count()))
      .add("p50_ms", pipeline_.tileLatency().quantileMs(0.5))
      .add("p99_ms", pipeline_.tileLatency().quantileMs(0.99));
  json::ObjectBuilder w;
  w.add("state", stateName(state())).addRaw("camera", cam.str()).addRaw("stages", stages).addRaw("tile_latency", tl.str());
  if (const Encoder *enc = pipeline_.encoder()) {
    const EncoderHealth e = enc->health();
    json::ObjectBuilder j;
    j.add("connected", e.connected)
        .add("stale", e.stale)
        .add("samples", static_cast<int64_t>(e.samples))
        .add("errors", static_cast<int64_t>(e.errors))
        .add("discarded", static_cast<int64_t>(e.discarded))
        .add("reconnects", static_cast<int64_t>(e.reconnects))
        .add("age_ms", e.ageMs)
        .add("position_mm", e.positionMm)
        .add("round_trip_us_max", e.roundTripUsMax)
        .add("status", enc->status())
        .add("last_error", e.lastError);
    w.addRaw("encoder", j.str());
  }
  if (const Strobe *st = pipeline_.strobe()) {
    const StrobeHealth h = st->health();
    json::ObjectBuilder j;
    j.add("backend", st->name())
        .add("armed", h.armed)
        .add("pulses", static_cast<int64_t>(h.pulses))
        .add("errors", static_cast<int64_t>(h.errors))
        .add("late", static_cast<int64_t>(pipeline_.strobeLate()))
        .add("last_counter", h.lastCounter)
        .add("last_error", h.lastError);
    w.addRaw("strobe", j.str());
  }
  if (pipeline_.publishing()) {
    const PublishCounters p = pipeline_.publishCounters();
    json::ObjectBuilder d;
    d.add("tiles_published", static_cast<int64_t>(p.tilesPublished))
        .add("tiles_dropped", static_cast<int64_t>(p.tilesDropped))
        .add("write_timeouts", static_cast<int64_t>(p.writeTimeouts))
        .add("bytes_published", static_cast<int64_t>(p.bytesPublished))
        .add("tile_readers", static_cast<int64_t>(p.tileReaders));
    w.addRaw("dds", d.str());
  }
  return w.str();
}

HealthInfo Daemon::healthInfo() const {
  const DaemonCounters c = counters();
  HealthInfo h;
  h.timeNs = realtimeNs();
  h.state = stateName(c.state);
  h.faultCode = static_cast<uint16_t>(c.faultCode);
  {
    std::lock_guard lock(mutex_);
    h.faultMessage = faultMessage_;
    if (current_) h.scanId = current_->id;
    else if (last_) h.scanId = last_->id;
  }
  h.uptimeS = c.uptimeS;
  h.commandsAccepted = c.acceptedCommands;
  h.commandsRejected = c.rejectedCommands;
  h.scansCompleted = c.scansCompleted;
  h.partId = c.partId;
  h.framesAcquired = c.framesAcquired;
  h.framesDropped = c.framesDropped;
  h.tiles = c.tiles;
  h.meanConfidence = c.meanConfidence;
  h.coverage = c.coverage;
  const CameraHealth cam = pipeline_.cameraHealth();
  h.cameraConnected = c.cameraConnected;
  h.cameraFramesCompleted = cam.framesCompleted;
  h.cameraFramesIncomplete = cam.framesIncomplete;
  h.cameraMissingPackets = cam.missingPackets;
  h.cameraReconnects = cam.reconnects;
  const PublishCounters p = pipeline_.publishCounters();
  h.tilesPublished = p.tilesPublished;
  h.tilesDropped = p.tilesDropped;
  h.writeTimeouts = p.writeTimeouts;
  h.bytesPublished = p.bytesPublished;
  h.tileReaders = p.tileReaders;
  h.tileLatencyP50Ms = pipeline_.tileLatency().quantileMs(0.5);
  h.tileLatencyP99Ms = pipeline_.tileLatency().quantileMs(0.99);
  for (const auto &s : pipeline_.stages())
    h.stages.push_back({s.name, s.in, s.out, s.drops, s.ringHighWater, s.latencyP50Ms, s.latencyP99Ms});
  return h;
}

} // namespace ici
