#include "tools/web/live_view.h"

#include <algorithm>
#include <cmath>
#include <cstring>

#include "daemon/control/json.h"
#include "drivers/dds/sample_check.h"

namespace ici::web {

namespace {

std::string text(const char *s, size_t cap) { return {s, strnlen(s, cap)}; }

std::string base64(const uint8_t *p, size_t n) {
  static constexpr char kAlphabet[] = "ABCDEFGHIJKLMNOPQRSTUVWXYZabcdefghijklmnopqrstuvwxyz0123456789+/";
  std::string out;
  out.reserve((n + 2) / 3 * 4);
  size_t i = 0;
  for (; i + 3 <= n; i += 3) {
    const uint32_t v = (uint32_t{p[i]} << 16) | (uint32_t{p[i + 1]} << 8) | p[i + 2];
    for (int k = 18; k >= 0; k -= 6) out += kAlphabet[(v >> k) & 63];
  }
  if (i < n) {
    const uint32_t v = (uint32_t{p[i]} << 16) | (i + 1 < n ? uint32_t{p[i + 1]} << 8 : 0);
    out += kAlphabet[(v >> 18) & 63];
    out += kAlphabet[(v >> 12) & 63];
    out += i + 1 < n ? kAlphabet[(v >> 6) & 63] : '=';
    out += '=';
  }
  return out;
}

std::string jsonArray(const std::vector<std::string> &items) {
  std::string out = "[";
  for (size_t i = 0; i < items.size(); ++i) out += (i ? "," : "") + items[i];
  return out + "]";
}

// The verdict's reasons: "; "-separated in the event (drivers/dds/publisher.h).
std::vector<std::string> reasonsOf(const std::string &r) {
  std::vector<std::string> out;
  size_t pos = 0;
  while (pos < r.size()) {
    size_t end = r.find("; ", pos);
    if (end == std::string::npos) end = r.size();
    if (end > pos) out.push_back(json::quote(r.substr(pos, end - pos)));
    pos = end + 2;
  }
  return out;
}

double summaryNumber(const ScanEventInfo &e, const char *key) {
  const auto it = e.summary.find(key);
  if (it == e.summary.end()) return std::nan("");
  char *end = nullptr;
  const double v = std::strtod(it->second.c_str(), &end);
  return end && *end == '\0' ? v : std::nan("");
}

} // namespace

LiveView::LiveView(const WebConfig &c, std::filesystem::path dataDir) : c_(c), dataDir_(std::move(dataDir)) {
  adoptEarlierScans();
}

// Scans an earlier run assembled: listed (newest first, by scan id, which starts with its UTC time),
// and beyond recent_scans deleted, so the data directory stays bounded across restarts.
void LiveView::adoptEarlierScans() {
  std::error_code ec;
  std::vector<std::filesystem::path> dirs;
  for (const auto &d : std::filesystem::directory_iterator(dataDir_, ec))
    if (d.is_directory() && dds::plainName(d.path().filename().string())) dirs.push_back(d.path());
  std::sort(dirs.begin(), dirs.end(), std::greater<>());
  for (size_t i = 0; i < dirs.size(); ++i) {
    if (i < static_cast<size_t>(c_.recentScans)) {
      RecentScan r;
      r.scanId = dirs[i].filename().string();
      r.status = "earlier";
      r.verdict = "none";
      r.complete = std::filesystem::exists(dirs[i] / "result.yaml");
      r.dir = dirs[i];
      recent_.push_back(std::move(r));
    } else {
      std::filesystem::remove_all(dirs[i], ec);
    }
  }
}

void LiveView::publish(const std::string &event, const std::string &json) {
  push(std::make_shared<const std::string>("event: " + event + "\ndata: " + json + "\n\n"));
}

void LiveView::push(Message m) {
  windowBytes_ += m->size();
  window_.emplace_back(nextSeq_++, std::move(m));
  while (window_.size() > kWindowEvents || (windowBytes_ > kWindowBytes && window_.size() > 1)) {
    windowBytes_ -= window_.front().second->size();
    window_.pop_front();
  }
  changed_.notify_all();
}

void LiveView::startScan(const std::string &source, const std::string &scanId, uint32_t partId, int64_t startedAtNs) {
  scanSource_ = source;
  scanId_ = scanId;
  scanTiles_.clear();
  scanTileBytes_ = 0;
  scanTilesReceived_ = 0;
  scanEnd_.reset();
  json::ObjectBuilder w;
  w.add("source", source).add("scan_id", scanId).add("part_id", partId).add("started_at_ns", startedAtNs);
  scanStart_ = std::make_shared<const std::string>("event: scan\ndata: " + w.str() + "\n\n");
  publish("scan", w.str());
}

void LiveView::onScanEvent(const std::string &source, const ScanEventInfo &e, const icid_v1_ScanEvent &) {
  std::lock_guard lock(mutex_);
  if (e.kind == ScanEventKind::Started) {
    if (!(source == scanSource_ && e.scanId == scanId_)) startScan(source, e.scanId, e.partId, e.startedAtNs);
    return;
  }
  const double durationS = e.startedAtNs > 0 && e.timeNs >= e.startedAtNs
                               ? static_cast<double>(e.timeNs - e.startedAtNs) / 1e9
                               : std::nan("");
  // A late-joining ici-web gets the last event of each daemon (transient-local): count only the
  // scans it saw start or whose tiles it received.
  const bool seen = source == scanSource_ && e.scanId == scanId_;
  if (seen) {
    Totals &t = totals_[source];
    t.frames += e.framesAcquired;
    t.framesDropped += e.framesDropped;
    ++t.scans[{e.status, verdictName(e.verdict)}];
    scanDurationS_.observe(durationS);
  }
  json::ObjectBuilder w;
  w.add("source", source)
      .add("scan_id", e.scanId)
      .add("part_id", e.partId)
      .add("status", e.status)
      .add("verdict", verdictName(e.verdict))
      .addRaw("reasons", jsonArray(reasonsOf(e.verdictReason)))
      .add("fault_code", static_cast<int>(e.faultCode))
      .add("fault_name", e.faultName)
      .add("fault_message", e.faultMessage)
      .add("frames", e.framesAcquired)
      .add("dropped", e.framesDropped)
      .add("tiles_written", e.tilesWritten)
      .add("tiles_published", e.tilesPublished)
      .add("tiles_dropped", e.tilesDropped)
      .add("duration_s", durationS)
      .add("mean_confidence", summaryNumber(e, "mean_confidence"))
      .add("coverage", summaryNumber(e, "coverage"))
      .add("ended_at_ns", e.timeNs)
      .add("seen", seen);
  lastVerdictJson_ = w.str();
  if (seen) scanEnd_ = std::make_shared<const std::string>("event: end\ndata: " + lastVerdictJson_ + "\n\n");
  if (ends_.size() >= static_cast<size_t>(c_.recentScans) * 2 + 64) ends_.erase(ends_.begin());
  ends_[{source, e.scanId}] = e;
  publish("end", lastVerdictJson_);
}

void LiveView::onTile(const std::string &source, const icid_v1_Tile &s, const Tile &view, int64_t realNs) {
  std::lock_guard lock(mutex_);
  const std::string scanId = text(s.scan_id, sizeof s.scan_id);
  if (!(source == scanSource_ && scanId == scanId_)) startScan(source, scanId, s.part_id, 0);
  ++totals_[source].tilesReceived;
  ++scanTilesReceived_;
  tileLatencyS_.observe((static_cast<double>(realNs) - static_cast<double>(s.publish_time_ns)) / 1e9);

  const int side = static_cast<int>(s.tile_side);
  const int step = std::max(1, (side + c_.maxTilePx - 1) / c_.maxTilePx);
  const int w = (view.height.cols + step - 1) / step, h = (view.height.rows + step - 1) / step;
  std::vector<float> height(static_cast<size_t>(w) * h);
  std::vector<uint8_t> conf(height.size());
  for (int r = 0; r < h; ++r) {
    const float *hr = view.height.ptr<float>(r * step);
    const float *cr = view.confidence.ptr<float>(r * step);
    for (int q = 0; q < w; ++q) {
      height[static_cast<size_t>(r) * w + q] = hr[q * step];
      const float cv = cr[q * step];
      conf[static_cast<size_t>(r) * w + q] =
          std::isfinite(cv) ? static_cast<uint8_t>(std::lround(std::clamp(cv, 0.0f, 1.0f) * 255.0f)) : 0;
    }
  }
  json::ObjectBuilder o;
  o.add("scan_id", scanId)
      .add("row", static_cast<int64_t>(s.tile_row))
      .add("col", static_cast<int64_t>(s.tile_col))
      .add("side", side)
      .add("step", step)
      .add("x0_mm", view.grid.x0Mm)
      .add("y0_mm", view.grid.y0Mm)
      .add("pitch_mm", view.grid.pitchMm)
      .add("cols", view.height.cols)
      .add("rows", view.height.rows)
      .add("w", w)
      .add("h", h)
      .add("publish_ms", static_cast<double>(s.publish_time_ns) / 1e6)
      .add("frame", static_cast<int64_t>(s.last_frame.index))
      .add("height", base64(reinterpret_cast<const uint8_t *>(height.data()), height.size() * sizeof(float)))
      .add("confidence", base64(conf.data(), conf.size()));
  const std::string body = o.str();
  auto m = std::make_shared<const std::string>("event: tile\ndata: " + body + "\n\n");
  if (scanTiles_.size() < static_cast<size_t>(c_.maxLiveTiles) && scanTileBytes_ + m->size() <= kMaxLiveBytes) {
    scanTileBytes_ += m->size();
    scanTiles_.push_back(m);
  }
  push(std::move(m));
}

void LiveView::onHealth(const std::string &source, const icid_v1_Health &h) {
  std::lock_guard lock(mutex_);
  if (!daemons_.count(source) && daemons_.size() >= 64) return; // dds::kMaxSources
  Daemon &d = daemons_[source];
  d.seenNs = nowNs_;
  d.health = h;
  d.health.stages = {}; // borrowed buffers of the sample: not kept
  d.state = text(h.state, sizeof h.state);
  json::ObjectBuilder w;
  w.add("source", source)
      .add("state", d.state)
      .add("fault_code", static_cast<int>(h.fault_code))
      .add("fault_message", text(h.fault_message, sizeof h.fault_message))
      .add("uptime_s", h.uptime_s)
      .add("scans_completed", h.scans_completed)
      .add("scan_id", text(h.scan_id, sizeof h.scan_id))
      .add("part_id", h.part_id)
      .add("frames", h.frames_acquired)
      .add("dropped", h.frames_dropped)
      .add("tiles", h.tiles)
      .add("mean_confidence", h.mean_confidence)
      .add("coverage", h.coverage)
      .add("camera_connected", static_cast<bool>(h.camera_connected))
      .add("camera_frames_completed", h.camera_frames_completed)
      .add("camera_frames_incomplete", h.camera_frames_incomplete)
      .add("camera_missing_packets", h.camera_missing_packets)
      .add("camera_reconnects", h.camera_reconnects)
      .add("dds_tiles_published", h.dds_tiles_published)
      .add("dds_tiles_dropped", h.dds_tiles_dropped)
      .add("dds_write_timeouts", h.dds_write_timeouts)
      .add("dds_tile_readers", h.dds_tile_readers)
      .add("tile_latency_p50_ms", h.tile_latency_p50_ms)
      .add("tile_latency_p99_ms", h.tile_latency_p99_ms)
      .add("commands_accepted", h.commands_accepted)
      .add("commands_rejected", h.commands_rejected);
  d.json = w.str();
  d.json.pop_back(); // reopened in statusJsonLocked to add alive and age_s
  lastStatusNs_ = nowNs_;
  publish("status", statusJsonLocked());
}

void LiveView::tick(int64_t monoNs) {
  std::lock_guard lock(mutex_);
  nowNs_ = monoNs;
  // A daemon that went silent: the page learns it once a second.
  if (monoNs - lastStatusNs_ >= 1'000'000'000) {
    lastStatusNs_ = monoNs;
    publish("status", statusJsonLocked());
  }
}

void LiveView::onWritten(const AssembledScan &a) {
  std::lock_guard lock(mutex_);
  RecentScan r;
  r.source = a.source;
  r.scanId = a.scanId;
  r.partId = a.partId;
  r.status = a.status;
  r.complete = a.complete && !a.tooLarge;
  r.tilesReceived = a.tilesReceived;
  r.tilesExpected = a.tilesExpected;
  r.dir = dataDir_ / a.scanId;
  r.verdict = "none";
  if (const auto it = ends_.find({a.source, a.scanId}); it != ends_.end()) {
    r.verdict = verdictName(it->second.verdict);
    r.reasons = it->second.verdictReason;
    r.endedAtNs = it->second.timeNs;
  }
  recent_.erase(
      std::remove_if(recent_.begin(), recent_.end(), [&](const RecentScan &x) { return x.scanId == a.scanId; }),
      recent_.end());
  recent_.push_front(std::move(r));
  while (recent_.size() > static_cast<size_t>(c_.recentScans)) {
    std::error_code ec;
    std::filesystem::remove_all(recent_.back().dir, ec);
    recent_.pop_back();
  }
  publish("scans", scansJsonLocked());
}

void LiveView::onRejected(const std::string &) {
  std::lock_guard lock(mutex_);
  ++rejected_;
}

std::string LiveView::statusJsonLocked() const {
  std::vector<std::string> daemons;
  for (const auto &[source, d] : daemons_) {
    const double ageS = static_cast<double>(nowNs_ - d.seenNs) / 1e9;
    json::ObjectBuilder extra;
    extra.add("alive", ageS < c_.staleAfterS).add("age_s", std::max(0.0, ageS));
    daemons.push_back(d.json + "," + extra.str().substr(1));
  }
  json::ObjectBuilder w;
  w.addRaw("daemons", jsonArray(daemons))
      .addRaw("last_verdict", lastVerdictJson_)
      .add("scan_id", scanId_)
      .add("scan_source", scanSource_)
      .add("scan_tiles_received", static_cast<uint64_t>(scanTilesReceived_))
      .add("samples_rejected", rejected_)
      .add("streams", counters_.streamsOpen.load())
      .add("max_clients", c_.maxClients);
  return w.str();
}

std::string LiveView::statusJson() const {
  std::lock_guard lock(mutex_);
  return statusJsonLocked();
}

std::string LiveView::scansJsonLocked() const {
  std::vector<std::string> items;
  for (const auto &r : recent_) {
    json::ObjectBuilder w;
    w.add("source", r.source)
        .add("scan_id", r.scanId)
        .add("part_id", r.partId)
        .add("status", r.status)
        .add("verdict", r.verdict)
        .add("reasons", r.reasons)
        .add("complete", r.complete)
        .add("tiles_received", static_cast<uint64_t>(r.tilesReceived))
        .add("tiles_expected", static_cast<uint64_t>(r.tilesExpected))
        .add("ended_at_ns", r.endedAtNs);
    items.push_back(w.str());
  }
  return jsonArray(items);
}

std::string LiveView::scansJson() const {
  std::lock_guard lock(mutex_);
  return scansJsonLocked();
}

std::optional<RecentScan> LiveView::recentScan(const std::string &scanId) const {
  std::lock_guard lock(mutex_);
  for (const auto &r : recent_)
    if (r.scanId == scanId) return r;
  return std::nullopt;
}

void LiveView::snapshot(std::vector<Message> &out, uint64_t &cursor) const {
  std::lock_guard lock(mutex_);
  out.push_back(std::make_shared<const std::string>("event: reset\ndata: {}\n\n"));
  out.push_back(std::make_shared<const std::string>("event: status\ndata: " + statusJsonLocked() + "\n\n"));
  out.push_back(std::make_shared<const std::string>("event: scans\ndata: " + scansJsonLocked() + "\n\n"));
  if (scanStart_) out.push_back(scanStart_);
  out.insert(out.end(), scanTiles_.begin(), scanTiles_.end());
  if (scanEnd_) out.push_back(scanEnd_);
  out.push_back(std::make_shared<const std::string>("event: live\ndata: {}\n\n")); // what follows is new
  cursor = nextSeq_;
}

bool LiveView::next(uint64_t &cursor, std::vector<Message> &out, std::chrono::milliseconds timeout) const {
  std::unique_lock lock(mutex_);
  changed_.wait_for(lock, timeout, [&] { return stopped_ || nextSeq_ > cursor; });
  if (stopped_) return false;
  if (nextSeq_ <= cursor) return true;                                 // nothing new: the caller sends a keep-alive
  if (window_.empty() || window_.front().first > cursor) return false; // fell behind the window
  for (const auto &[seq, m] : window_)
    if (seq >= cursor) out.push_back(m);
  cursor = nextSeq_;
  return true;
}

void LiveView::stop() {
  std::lock_guard lock(mutex_);
  stopped_ = true;
  changed_.notify_all();
}

bool LiveView::stopped() const {
  std::lock_guard lock(mutex_);
  return stopped_;
}

std::string LiveView::metricsText() const {
  std::lock_guard lock(mutex_);
  std::string out;
  auto family = [&](const char *name, const char *type, const char *help) { metricFamily(out, name, type, help); };
  auto src = [](const std::string &s) { return labelText("source", s); };

  family("icid_up", "gauge", "1 while the daemon's Health arrives (within stale_after_s), else 0");
  for (const auto &[s, d] : daemons_)
    metricSample(out, "icid_up", src(s), static_cast<double>(nowNs_ - d.seenNs) / 1e9 < c_.staleAfterS ? 1 : 0);
  family("icid_state", "gauge", "1 for the daemon's state in its last Health (idle, scanning, processing, fault)");
  for (const auto &[s, d] : daemons_) metricSample(out, "icid_state", src(s) + "," + labelText("state", d.state), 1);
  // The daemon's own counters, as its last Health sample reported them.
  struct HealthMetric {
    const char *name, *type, *help;
    double (*value)(const icid_v1_Health &);
  };
  static const HealthMetric kHealth[] = {
      {"icid_fault_code", "gauge", "the daemon's fault code (0 none)",
       [](const icid_v1_Health &h) { return double(h.fault_code); }},
      {"icid_scan_frames", "gauge", "frames acquired in the current or last scan",
       [](const icid_v1_Health &h) { return double(h.frames_acquired); }},
      {"icid_scan_frames_dropped", "gauge", "frames dropped in the current or last scan",
       [](const icid_v1_Health &h) { return double(h.frames_dropped); }},
      {"icid_scan_tiles", "gauge", "tiles written in the current or last scan",
       [](const icid_v1_Health &h) { return double(h.tiles); }},
      {"icid_scans_completed_total", "counter", "scans the daemon completed since it started",
       [](const icid_v1_Health &h) { return double(h.scans_completed); }},
      {"icid_camera_connected", "gauge", "1 while the camera is connected",
       [](const icid_v1_Health &h) { return h.camera_connected ? 1.0 : 0.0; }},
      {"icid_camera_frames_incomplete_total", "counter", "camera frames that arrived incomplete (camera errors)",
       [](const icid_v1_Health &h) { return double(h.camera_frames_incomplete); }},
      {"icid_camera_missing_packets_total", "counter", "camera stream packets missing (camera errors)",
       [](const icid_v1_Health &h) { return double(h.camera_missing_packets); }},
      {"icid_camera_reconnects_total", "counter", "times the daemon reconnected its camera",
       [](const icid_v1_Health &h) { return double(h.camera_reconnects); }},
      {"icid_dds_tiles_published_total", "counter", "tiles the daemon published on DDS",
       [](const icid_v1_Health &h) { return double(h.dds_tiles_published); }},
      {"icid_dds_tiles_dropped_total", "counter",
       "tiles the daemon could not publish (DDS errors: queue full or write timed out)",
       [](const icid_v1_Health &h) { return double(h.dds_tiles_dropped); }},
      {"icid_dds_write_timeouts_total", "counter", "tile writes that timed out waiting for a reader (DDS errors)",
       [](const icid_v1_Health &h) { return double(h.dds_write_timeouts); }},
      {"icid_dds_tile_readers", "gauge", "DDS readers matched on the tile topic",
       [](const icid_v1_Health &h) { return double(h.dds_tile_readers); }},
      {"icid_tile_latency_p50_seconds", "gauge", "daemon: tile final to written, median of the current scan",
       [](const icid_v1_Health &h) { return h.tile_latency_p50_ms / 1e3; }},
      {"icid_tile_latency_p99_seconds", "gauge", "daemon: tile final to written, 99th percentile of the current scan",
       [](const icid_v1_Health &h) { return h.tile_latency_p99_ms / 1e3; }},
  };
  for (const auto &m : kHealth) {
    family(m.name, m.type, m.help);
    for (const auto &[s, d] : daemons_) metricSample(out, m.name, src(s), m.value(d.health));
  }
  family("icid_scans_total", "counter", "scans that ended while ici-web watched, by status and verdict");
  for (const auto &[s, t] : totals_)
    for (const auto &[k, n] : t.scans)
      metricSample(out, "icid_scans_total",
                   src(s) + "," + labelText("status", k.first) + "," + labelText("verdict", k.second),
                   static_cast<double>(n));
  family("icid_frames_total", "counter", "frames acquired in the scans that ended while ici-web watched");
  for (const auto &[s, t] : totals_) metricSample(out, "icid_frames_total", src(s), static_cast<double>(t.frames));
  family("icid_frames_dropped_total", "counter", "frames dropped in the scans that ended while ici-web watched");
  for (const auto &[s, t] : totals_)
    metricSample(out, "icid_frames_dropped_total", src(s), static_cast<double>(t.framesDropped));
  family("icid_scan_duration_seconds", "histogram", "scan start to end event, per scan ici-web watched");
  scanDurationS_.write(out, "icid_scan_duration_seconds", "");
  family("ici_web_tiles_received_total", "counter", "tiles ici-web received and accepted");
  for (const auto &[s, t] : totals_)
    metricSample(out, "ici_web_tiles_received_total", src(s), static_cast<double>(t.tilesReceived));
  family("ici_web_tile_latency_seconds", "histogram", "a tile's publication by the daemon to its receipt by ici-web");
  tileLatencyS_.write(out, "ici_web_tile_latency_seconds", "");
  family("ici_web_samples_rejected_total", "counter", "DDS samples ici-web refused: undecodable or failing the checks");
  metricSample(out, "ici_web_samples_rejected_total", "", static_cast<double>(rejected_));
  family("ici_web_streams", "gauge", "live event streams (browsers) open now");
  metricSample(out, "ici_web_streams", "", static_cast<double>(counters_.streamsOpen.load()));
  family("ici_web_streams_served_total", "counter", "live event streams accepted");
  metricSample(out, "ici_web_streams_served_total", "", static_cast<double>(counters_.streamsServed.load()));
  family("ici_web_streams_refused_total", "counter", "live event streams refused with 503 (max_clients open)");
  metricSample(out, "ici_web_streams_refused_total", "", static_cast<double>(counters_.streamsRefused.load()));
  family("ici_web_streams_dropped_total", "counter", "live event streams ended by a failed or late write");
  metricSample(out, "ici_web_streams_dropped_total", "", static_cast<double>(counters_.streamsDropped.load()));
  family("ici_web_requests_total", "counter", "HTTP requests answered");
  metricSample(out, "ici_web_requests_total", "", static_cast<double>(counters_.requests.load()));
  return out;
}

} // namespace ici::web
