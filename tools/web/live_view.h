#pragma once
// ici-web's state: what the bus said (tools/sub/sample_handler.h hands it every accepted sample) and
// what the web side reads. The DDS thread writes (the SampleObserver calls); the HTTP threads read
// (status, recent scans, metrics, the live event stream). Thread-safe: one mutex guards the state, and
// stream waiters sleep on its condition variable. Everything it holds is bounded: the running scan's
// tiles (live.max_tiles), the event window (kWindowEvents / kWindowBytes), daemons (dds::kMaxSources),
// the recent scans (recent_scans, their directories deleted beyond it).
//
// The live stream is server-sent events (text/event-stream). Each event is pre-formatted once and
// shared by every stream: `scan` (a scan started), `tile` (one tile, its planes decimated to every
// step-th cell: height float32 little-endian and confidence ×255 as uint8, both base64), `end` (the
// scan's verdict and counters), `status` (the daemons' health), `scans` (the recent list changed),
// `reset` (start over: the stream fell behind the window, or a new stream begins), `live` (the snapshot
// is over: what follows arrives as it happens).

#include <chrono>
#include <condition_variable>
#include <cstdint>
#include <deque>
#include <filesystem>
#include <map>
#include <memory>
#include <mutex>
#include <optional>
#include <string>
#include <vector>

#include "tools/sub/sample_handler.h"
#include "tools/web/metrics.h"
#include "tools/web/web_config.h"

namespace ici::web {

using Message = std::shared_ptr<const std::string>; // one SSE event, "event: NAME\ndata: JSON\n\n"

struct RecentScan {
  std::string source, scanId;
  uint32_t partId = 0;
  std::string status, verdict, reasons; // status ok | failed | aborted; verdict pass | fail | none
  bool complete = false;                // every tile arrived
  size_t tilesReceived = 0, tilesExpected = 0;
  int64_t endedAtNs = 0; // CLOCK_REALTIME of the end event; 0 when not seen
  std::filesystem::path dir;
};

class LiveView : public SampleObserver {
public:
  static constexpr size_t kWindowEvents = 512;               // events a stream may lag before it is reset
  static constexpr size_t kWindowBytes = size_t{64} << 20;   // and their bytes
  static constexpr size_t kMaxLiveBytes = size_t{256} << 20; // the running scan's kept tiles, beside live.max_tiles

  LiveView(const WebConfig &c, std::filesystem::path dataDir);

  // SampleObserver: the DDS thread.
  void onScanEvent(const std::string &source, const ScanEventInfo &e, const icid_v1_ScanEvent &s) override;
  void onTile(const std::string &source, const icid_v1_Tile &s, const Tile &view, int64_t realNs) override;
  void onHealth(const std::string &source, const icid_v1_Health &h) override;
  void onWritten(const AssembledScan &a) override;
  void onRejected(const std::string &what) override;
  // The DDS thread's clock for health ages, and a `status` event once a second at most.
  void tick(int64_t monoNs);

  // HTTP threads.
  [[nodiscard]] std::string statusJson() const; // GET /api/status
  [[nodiscard]] std::string scansJson() const;  // GET /api/scans
  [[nodiscard]] std::optional<RecentScan> recentScan(const std::string &scanId) const;
  [[nodiscard]] std::string metricsText() const; // GET /metrics
  WebCounters &counters() { return counters_; }

  // A stream starts with snapshot(): a reset, the status, the recent list and the latest scan so far;
  // `cursor` is set to the first event after them. next() waits up to `timeout` for events after
  // `cursor` and appends them; it returns false when the stream fell out of the window (take a new
  // snapshot) or stop() was called.
  void snapshot(std::vector<Message> &out, uint64_t &cursor) const;
  bool next(uint64_t &cursor, std::vector<Message> &out, std::chrono::milliseconds timeout) const;
  void stop();
  [[nodiscard]] bool stopped() const;

private:
  struct Daemon {
    std::string json;   // the health fields, as an object without "alive" and "age_s"
    int64_t seenNs = 0; // monotonic receipt
    std::string state;
    icid_v1_Health health{}; // the last sample's numbers (its stages not kept)
  };
  void publish(const std::string &event, const std::string &json); // under the lock
  void push(Message m);
  std::string statusJsonLocked() const;
  std::string scansJsonLocked() const;
  void startScan(const std::string &source, const std::string &scanId, uint32_t partId, int64_t startedAtNs);
  void adoptEarlierScans();

  WebConfig c_;
  std::filesystem::path dataDir_;
  mutable std::mutex mutex_;
  mutable std::condition_variable changed_;
  bool stopped_ = false;
  int64_t nowNs_ = 0, lastStatusNs_ = 0;

  std::deque<std::pair<uint64_t, Message>> window_;
  size_t windowBytes_ = 0;
  uint64_t nextSeq_ = 1;

  // The latest scan: its start and its tiles so far (the snapshot a late browser gets).
  Message scanStart_, scanEnd_;
  std::string scanSource_, scanId_;
  std::vector<Message> scanTiles_;
  size_t scanTileBytes_ = 0;
  size_t scanTilesReceived_ = 0;

  std::map<std::string, Daemon> daemons_;
  std::string lastVerdictJson_ = "null";
  std::map<std::pair<std::string, std::string>, ScanEventInfo> ends_; // (source, scan id) → end event
  std::deque<RecentScan> recent_;                                     // newest first
  WebCounters counters_;
  // Metrics kept here: per daemon, from its scan events since ici-web started.
  struct Totals {
    uint64_t frames = 0, framesDropped = 0, tilesReceived = 0;
    std::map<std::pair<std::string, std::string>, uint64_t> scans; // (status, verdict) → count
  };
  std::map<std::string, Totals> totals_;
  Histogram tileLatencyS_{{0.001, 0.002, 0.005, 0.01, 0.02, 0.05, 0.1, 0.2, 0.5, 1, 2, 5}};
  Histogram scanDurationS_{{0.5, 1, 2, 5, 10, 20, 30, 60, 120, 300, 600}};
  uint64_t rejected_ = 0;
};

} // namespace ici::web
