// ici-sub --out DIR [--count N] [--timeout S] [options]
// Subscribes to icid's DDS topics (docs/dds.md) and assembles each scan's tiles into DIR/<scan id>/, the
// result directory of DESIGN §3 (the same files as the daemon's own output). Prints a line per scan;
// a scan that ends without all its tiles is written as failed and the missing tiles are named.

#include <signal.h>
#include <time.h>

#include <algorithm>
#include <atomic>
#include <chrono>
#include <cmath>
#include <cstring>
#include <iostream>
#include <map>
#include <optional>
#include <string>
#include <thread>
#include <vector>

#include <fmt/format.h>

#include "drivers/dds/dds_entities.h"
#include "drivers/dds/sample_check.h"
#include "icid/v1/health.h"
#include "icid/v1/scan_event.h"
#include "icid/v1/tile.h"
#include "tools/sub/scan_assembler.h"

namespace {

constexpr const char *kUsage = R"(usage: ici-sub --out DIR [--count N] [--timeout S] [options]

  --out DIR            write each scan to DIR/<scan id>/ (DESIGN §3 result + scan.json + tiles/)
  --count N            exit after N scans were written (0: run until SIGINT/SIGTERM; default 0)
  --timeout S          give up after S seconds (exit 3 when fewer than N scans were written)
  --domain D           DDS domain id (default 0)
  --dds-config FILE    Cyclone DDS XML; default: CYCLONEDDS_URI when set, else the built-in loopback XML
  --source NAME        only this daemon (its dds.source); default: every daemon
  --grace S            after a scan's end, wait this long for tiles still on their way (default 2)
  --depth N            tile reader history: tiles buffered while this process is busy (default 64)
  --events             also print every scan event and each change of a daemon's health
  --stats              at exit, print tiles received and the publish-to-receipt latency (p50/p99)
  --no-write           receive and check only, write nothing (benchmarks)
  --delay-ms MS        sleep this long after each tile (to play a slow subscriber in tests)
  --help

exit status: 0 every scan written was complete, 1 a scan was incomplete, 2 usage or DDS error,
3 timeout before N scans.
)";

std::atomic<bool> stopRequested{false};
void onSignal(int) { stopRequested.store(true); }

int64_t realNs() {
  timespec ts{};
  clock_gettime(CLOCK_REALTIME, &ts);
  return static_cast<int64_t>(ts.tv_sec) * 1'000'000'000 + ts.tv_nsec;
}

int64_t monoNs() {
  timespec ts{};
  clock_gettime(CLOCK_MONOTONIC, &ts);
  return static_cast<int64_t>(ts.tv_sec) * 1'000'000'000 + ts.tv_nsec;
}

struct Options {
  std::string out;
  int count = 0;
  double timeoutS = 0.0;
  int domain = 0;
  std::string ddsConfig;
  std::string source;
  double graceS = 2.0;
  int depth = 64;
  bool events = false, stats = false, write = true;
  int delayMs = 0;
};

// Complains about a peer's bad sample once per distinct message, then counts silently.
class Complaints {
public:
  void operator()(const std::string &what) {
    ++total_;
    if (seen_.size() < 64 && seen_.emplace(what, 0).second) std::cerr << "ici-sub: rejected " << what << "\n";
  }
  [[nodiscard]] uint64_t total() const { return total_; }

private:
  std::map<std::string, int> seen_;
  uint64_t total_ = 0;
};

std::string text(const char *s, size_t cap) { return {s, strnlen(s, cap)}; }

} // namespace

int main(int argc, char **argv) {
  Options o;
  auto number = [&](int &i, const char *name) -> double {
    if (i + 1 >= argc) throw std::invalid_argument(std::string(name) + ": missing value");
    const std::string v = argv[++i];
    char *end = nullptr;
    const double d = std::strtod(v.c_str(), &end);
    if (v.empty() || *end != '\0' || !std::isfinite(d) || d < 0)
      throw std::invalid_argument(fmt::format("{}: '{}' (expected a number >= 0)", name, v));
    return d;
  };
  try {
    for (int i = 1; i < argc; ++i) {
      const std::string a = argv[i];
      if (a == "--help" || a == "-h") {
        std::cout << kUsage;
        return 0;
      } else if (a == "--out" && i + 1 < argc) {
        o.out = argv[++i];
      } else if (a == "--count") {
        o.count = static_cast<int>(number(i, "--count"));
      } else if (a == "--timeout") {
        o.timeoutS = number(i, "--timeout");
      } else if (a == "--domain") {
        o.domain = static_cast<int>(number(i, "--domain"));
        if (o.domain > 230) throw std::invalid_argument("--domain: expected 0..230");
      } else if (a == "--dds-config" && i + 1 < argc) {
        o.ddsConfig = argv[++i];
      } else if (a == "--source" && i + 1 < argc) {
        o.source = argv[++i];
      } else if (a == "--grace") {
        o.graceS = number(i, "--grace");
      } else if (a == "--depth") {
        o.depth = std::clamp(static_cast<int>(number(i, "--depth")), 1, 4096);
      } else if (a == "--delay-ms") {
        o.delayMs = static_cast<int>(number(i, "--delay-ms"));
      } else if (a == "--events") {
        o.events = true;
      } else if (a == "--stats") {
        o.stats = true;
      } else if (a == "--no-write") {
        o.write = false;
      } else {
        throw std::invalid_argument("unknown argument '" + a + "'");
      }
    }
    if (o.out.empty() && o.write) throw std::invalid_argument("--out DIR is required");
  } catch (const std::exception &e) {
    std::cerr << "ici-sub: " << e.what() << "\n" << kUsage;
    return 2;
  }
  signal(SIGINT, onSignal);
  signal(SIGTERM, onSignal);

  namespace dds = ici::dds;
  dds::Entity participant, tileTopic, eventTopic, healthTopic, tileReader, eventReader, healthReader;
  dds::Entity waitset;
  std::string origin;
  try {
    participant = dds::createParticipant(o.domain, o.ddsConfig, &origin);
    const dds_entity_t p = participant.get();
    auto topic = [&](const dds_topic_descriptor_t *d, const char *name) {
      return dds::Entity(dds::check(dds_create_topic(p, d, name, nullptr, nullptr), std::string("DDS topic ") + name));
    };
    tileTopic = topic(&icid_v1_Tile_desc, dds::kTileTopic);
    eventTopic = topic(&icid_v1_ScanEvent_desc, dds::kScanEventTopic);
    healthTopic = topic(&icid_v1_Health_desc, dds::kHealthTopic);
    const dds::Qos tq = dds::tileQos(o.depth, 100), eq = dds::stateQos(16, 100), hq = dds::stateQos(2, 100);
    auto reader = [&](const dds::Entity &t, const dds::Qos &q, const char *name) {
      return dds::Entity(dds::check(dds_create_reader(p, t.get(), q.get(), nullptr), std::string("DDS reader ") + name));
    };
    tileReader = reader(tileTopic, tq, dds::kTileTopic);
    eventReader = reader(eventTopic, eq, dds::kScanEventTopic);
    healthReader = reader(healthTopic, hq, dds::kHealthTopic);
    waitset = dds::Entity(dds::check(dds_create_waitset(p), "DDS waitset"));
    for (const dds::Entity *r : {&tileReader, &eventReader, &healthReader}) {
      dds::check(dds_set_status_mask(r->get(), DDS_DATA_AVAILABLE_STATUS), "DDS status mask");
      dds::check(dds_waitset_attach(waitset.get(), r->get(), r->get()), "DDS waitset attach");
    }
  } catch (const std::exception &e) {
    std::cerr << "ici-sub: " << e.what() << "\n";
    return 2;
  }
  std::cout << fmt::format("ici-sub: domain {}, {}; writing to {}{}\n", o.domain, origin, o.write ? o.out : "(nothing)",
                           o.source.empty() ? "" : ", source " + o.source)
            << std::flush;

  ici::ScanAssembler assembler(o.out.empty() ? "." : o.out, o.graceS, o.write);
  Complaints complain;
  std::map<std::string, std::string> lastHealth; // per source: what was printed last
  std::vector<double> latencyMs;
  uint64_t tilesIn = 0, bytesIn = 0;
  int written = 0;
  bool incomplete = false;
  const int64_t t0 = monoNs();
  int64_t firstTileNs = 0, lastTileNs = 0;
  constexpr int kBatch = 16;
  void *samples[kBatch];
  dds_sample_info_t infos[kBatch];

  auto report = [&](std::vector<ici::AssembledScan> done) {
    for (const auto &a : done) {
      std::cout << a.line << "\n" << std::flush;
      ++written;
      if (!a.complete) incomplete = true;
    }
  };
  auto wanted = [&](const std::string &source) { return o.source.empty() || source == o.source; };

  while (!stopRequested.load()) {
    if (o.count > 0 && written >= o.count) break;
    if (o.timeoutS > 0 && static_cast<double>(monoNs() - t0) / 1e9 >= o.timeoutS) break;
    dds_waitset_wait(waitset.get(), nullptr, 0, DDS_MSECS(50));

    // Events first: a start creates the scan its tiles then join.
    std::fill(std::begin(samples), std::end(samples), nullptr);
    int n = dds_take(eventReader.get(), samples, infos, kBatch, kBatch);
    for (int i = 0; i < n; ++i) {
      if (!infos[i].valid_data) continue;
      const auto &s = *static_cast<const icid_v1_ScanEvent *>(samples[i]);
      const std::string source = text(s.source, sizeof s.source);
      if (!wanted(source)) continue;
      if (const std::string bad = dds::checkScanEvent(s); !bad.empty()) {
        complain(fmt::format("scan event from '{}': {}", source, bad));
        continue;
      }
      const ici::ScanEventInfo e = dds::scanEventOf(s);
      if (o.events)
        std::cout << fmt::format("event {} {}: scan {} part {} {}{}\n", source,
                                 e.kind == ici::ScanEventKind::Started ? "started"
                                 : e.kind == ici::ScanEventKind::Ended ? "ended"
                                                                       : "failed",
                                 e.scanId, e.partId, e.status,
                                 e.kind == ici::ScanEventKind::Started
                                     ? ""
                                     : fmt::format(", {} tiles written, {} published, {} dropped", e.tilesWritten,
                                                   e.tilesPublished, e.tilesDropped))
                  << std::flush;
      const std::string line = e.kind == ici::ScanEventKind::Started ? assembler.onStarted(source, e, monoNs())
                                                                     : assembler.onEnded(source, e, monoNs());
      if (!line.empty()) std::cout << line << "\n" << std::flush;
    }
    if (n > 0) dds_return_loan(eventReader.get(), samples, n);

    std::fill(std::begin(samples), std::end(samples), nullptr);
    n = dds_take(tileReader.get(), samples, infos, kBatch, kBatch);
    for (int i = 0; i < n; ++i) {
      if (!infos[i].valid_data) continue;
      const auto &s = *static_cast<const icid_v1_Tile *>(samples[i]);
      const int64_t now = realNs();
      const std::string source = text(s.source, sizeof s.source);
      if (!wanted(source)) continue;
      if (const std::string bad = dds::checkTile(s); !bad.empty()) {
        complain(fmt::format("tile from '{}': {}", source, bad));
        continue;
      }
      ++tilesIn;
      latencyMs.push_back(static_cast<double>(now - s.publish_time_ns) / 1e6);
      bytesIn += (s.height._length + s.confidence._length + s.normals._length) * sizeof(float) + s.texture._length;
      for (uint32_t l = 0; l < s.lights._length; ++l)
        bytesIn += (s.lights._buffer[l].height._length + s.lights._buffer[l].confidence._length) * sizeof(float);
      if (!firstTileNs) firstTileNs = monoNs();
      lastTileNs = monoNs();
      try {
        const std::string line = assembler.onTile(source, text(s.scan_id, sizeof s.scan_id), s.part_id,
                                                  static_cast<int>(s.tile_side), dds::tileView(s), dds::lightNames(s),
                                                  monoNs());
        if (!line.empty()) std::cout << line << "\n" << std::flush;
      } catch (const std::exception &e) {
        complain(fmt::format("tile from '{}': {}", source, e.what()));
      }
      if (o.delayMs > 0) std::this_thread::sleep_for(std::chrono::milliseconds(o.delayMs));
    }
    if (n > 0) dds_return_loan(tileReader.get(), samples, n);

    std::fill(std::begin(samples), std::end(samples), nullptr);
    n = dds_take(healthReader.get(), samples, infos, kBatch, kBatch);
    for (int i = 0; i < n; ++i) {
      if (!infos[i].valid_data) continue;
      const auto &h = *static_cast<const icid_v1_Health *>(samples[i]);
      const std::string source = text(h.source, sizeof h.source);
      if (!wanted(source) || !o.events) continue;
      const std::string line = fmt::format("health {}: state {}, scans {}, last scan {}, tiles published {}, dropped {}, "
                                           "readers {}{}",
                                           source, text(h.state, sizeof h.state), h.scans_completed,
                                           text(h.scan_id, sizeof h.scan_id), h.dds_tiles_published,
                                           h.dds_tiles_dropped, h.dds_tile_readers,
                                           h.fault_code == 0 ? std::string()
                                                             : fmt::format(", fault {}: {}", h.fault_code,
                                                                           text(h.fault_message, sizeof h.fault_message)));
      if (lastHealth[source] != line) {
        std::cout << line << "\n" << std::flush;
        lastHealth[source] = line;
      }
    }
    if (n > 0) dds_return_loan(healthReader.get(), samples, n);

    try {
      report(assembler.poll(monoNs()));
    } catch (const std::exception &e) {
      std::cerr << "ici-sub: cannot write a scan: " << e.what() << "\n";
      incomplete = true;
    }
  }
  try {
    if (stopRequested.load()) report(assembler.flush());
  } catch (const std::exception &e) {
    std::cerr << "ici-sub: cannot write a scan: " << e.what() << "\n";
  }
  if (o.stats) {
    std::sort(latencyMs.begin(), latencyMs.end());
    auto q = [&](double p) {
      return latencyMs.empty() ? 0.0 : latencyMs[std::min(latencyMs.size() - 1, static_cast<size_t>(p * latencyMs.size()))];
    };
    const double spanS = lastTileNs > firstTileNs ? static_cast<double>(lastTileNs - firstTileNs) / 1e9 : 0.0;
    std::cout << fmt::format("ici-sub: {} tiles, {:.1f} MB, latency p50 {:.3f} ms p99 {:.3f} ms, {:.1f} tiles/s, "
                             "{:.1f} MB/s, {} rejected, {} duplicates\n",
                             tilesIn, static_cast<double>(bytesIn) / 1e6, q(0.5), q(0.99),
                             spanS > 0 ? static_cast<double>(tilesIn - 1) / spanS : 0.0,
                             spanS > 0 ? static_cast<double>(bytesIn) / 1e6 / spanS : 0.0, complain.total(),
                             assembler.duplicateTiles());
  }
  if (o.count > 0 && written < o.count) {
    std::cerr << fmt::format("ici-sub: timeout: {} of {} scans written\n", written, o.count);
    return 3;
  }
  return incomplete ? 1 : 0;
}
