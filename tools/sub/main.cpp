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
#include <memory>
#include <optional>
#include <string>
#include <thread>
#include <vector>

#include <fmt/format.h>

#include "drivers/dds/subscriber.h"
#include "tools/sub/sample_handler.h"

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
  --max-scan-mib N     memory for one scan's assembled result rasters: a larger scan is written as
                       failed, its tiles kept (default 4096; a cell of 4 lights with normals is 53 bytes)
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
  double maxScanMib = 4096;
};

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
      } else if (a == "--max-scan-mib") {
        o.maxScanMib = number(i, "--max-scan-mib");
        if (o.maxScanMib < 1 || o.maxScanMib > 1 << 24) throw std::invalid_argument("--max-scan-mib: expected 1..16777216");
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

  std::unique_ptr<ici::dds::Subscriber> bus;
  try {
    bus = std::make_unique<ici::dds::Subscriber>(o.domain, o.ddsConfig, o.depth);
  } catch (const std::exception &e) {
    std::cerr << "ici-sub: " << e.what() << "\n";
    return 2;
  }
  const std::string &origin = bus->origin();
  std::cout << fmt::format("ici-sub: domain {}, {}; writing to {}{}\n", o.domain, origin, o.write ? o.out : "(nothing)",
                           o.source.empty() ? "" : ", source " + o.source)
            << std::flush;

  ici::SubOptions so;
  so.out = o.out.empty() ? "." : o.out;
  so.source = o.source;
  so.graceS = o.graceS;
  so.events = o.events;
  so.write = o.write;
  so.maxScanBytes = static_cast<uint64_t>(o.maxScanMib * 1048576.0);
  ici::SubSampleHandler handler(so, std::cout, std::cerr);
  const int64_t t0 = monoNs();
  int64_t firstTileNs = 0, lastTileNs = 0;
  while (!stopRequested.load()) {
    if (o.count > 0 && handler.written() >= o.count) break;
    if (o.timeoutS > 0 && static_cast<double>(monoNs() - t0) / 1e9 >= o.timeoutS) break;
    bus->wait(50);

    // Events first: a start creates the scan its tiles then join.
    bus->takeScanEvents([&](const uint8_t *d, size_t n) { handler.onScanEventPayload(d, n, monoNs()); });
    bus->takeTiles([&](const uint8_t *d, size_t n) {
      if (!handler.onTilePayload(d, n, realNs(), monoNs())) return;
      if (!firstTileNs) firstTileNs = monoNs();
      lastTileNs = monoNs();
      if (o.delayMs > 0) std::this_thread::sleep_for(std::chrono::milliseconds(o.delayMs));
    });
    bus->takeHealth([&](const uint8_t *d, size_t n) { handler.onHealthPayload(d, n); });

    handler.poll(monoNs());
  }
  if (stopRequested.load()) handler.flush();
  std::vector<double> latencyMs = handler.latencyMs();
  const uint64_t tilesIn = handler.tilesIn(), bytesIn = handler.bytesIn();
  if (o.stats) {
    std::sort(latencyMs.begin(), latencyMs.end());
    auto q = [&](double p) {
      return latencyMs.empty() ? 0.0 : latencyMs[std::min(latencyMs.size() - 1, static_cast<size_t>(p * latencyMs.size()))];
    };
    const double spanS = lastTileNs > firstTileNs ? static_cast<double>(lastTileNs - firstTileNs) / 1e9 : 0.0;
    std::cout << fmt::format("ici-sub: {} tiles, {:.1f} MB, latency p50 {:.3f} ms p99 {:.3f} ms, {:.1f} tiles/s, "
                             "{:.1f} MB/s, {} rejected ({} undecodable), {} duplicates\n",
                             tilesIn, static_cast<double>(bytesIn) / 1e6, q(0.5), q(0.99),
                             spanS > 0 ? static_cast<double>(tilesIn - 1) / spanS : 0.0,
                             spanS > 0 ? static_cast<double>(bytesIn) / 1e6 / spanS : 0.0, handler.rejected(), handler.undecodable(),
                             handler.assembler().duplicateTiles());
  }
  if (o.count > 0 && handler.written() < o.count) {
    std::cerr << fmt::format("ici-sub: timeout: {} of {} scans written\n", handler.written(), o.count);
    return 3;
  }
  return handler.incomplete() ? 1 : 0;
}
