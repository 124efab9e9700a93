// ici-web [--config F] [--set key=value]... [--check]
// A live, read-only web view of icid fed over DDS (docs/web.md): subscribes to the daemon's tiles, scan
// events and health like ici-sub (the same per-sample handler: checks, source filter, assembly of each
// scan into data_dir/<scan id>/), and serves the page, the live event stream, /api/*, /metrics and the
// recent scans' files over HTTP, on 127.0.0.1:8080 by default. The daemon keeps its no-HTTP rule.
// Threads: main (DDS: waits, takes, hands samples to the handler and the LiveView) and the HTTP
// server's (tools/web/web_server.h).

#include <signal.h>
#include <time.h>

#include <atomic>
#include <filesystem>
#include <iostream>
#include <memory>
#include <optional>
#include <string>
#include <vector>

#include <fmt/format.h>

#include "drivers/dds/subscriber.h"
#include "tools/sub/sample_handler.h"
#include "tools/web/live_view.h"
#include "tools/web/web_config.h"
#include "tools/web/web_server.h"

namespace {

constexpr const char *kUsage = R"(usage: ici-web [--config FILE] [--set key=value]... [--check]

  --config FILE   ici-web's YAML config (docs/web.md); default: the built-in defaults
  --set k=v       override one key (value parsed as YAML), e.g. --set port=8081
  --check         validate the config and exit
  --print-config-reference   print the keys as a Markdown table and exit
  --help

Serves http://BIND:PORT/ (default 127.0.0.1:8080). exit status: 0 stopped by SIGINT/SIGTERM,
2 usage, config, DDS or bind error.
)";

std::atomic<bool> stopRequested{false};
void onSignal(int) { stopRequested.store(true); }

int64_t clockNs(clockid_t id) {
  timespec ts{};
  clock_gettime(id, &ts);
  return static_cast<int64_t>(ts.tv_sec) * 1'000'000'000 + ts.tv_nsec;
}

} // namespace

int main(int argc, char **argv) {
  namespace web = ici::web;
  std::optional<std::string> configPath;
  std::vector<std::string> overrides;
  bool checkOnly = false;
  for (int i = 1; i < argc; ++i) {
    const std::string a = argv[i];
    if (a == "--help" || a == "-h") {
      std::cout << kUsage;
      return 0;
    } else if (a == "--config" && i + 1 < argc) {
      configPath = argv[++i];
    } else if (a == "--set" && i + 1 < argc) {
      overrides.emplace_back(argv[++i]);
    } else if (a == "--check") {
      checkOnly = true;
    } else if (a == "--print-config-reference") {
      web::WebConfig c;
      ici::config::Schema s;
      web::declareWebConfig(s, &c);
      std::cout << s.reference();
      return 0;
    } else {
      std::cerr << "ici-web: unknown argument '" << a << "'\n" << kUsage;
      return 2;
    }
  }
  web::WebConfig c;
  try {
    c = web::loadWebConfig(configPath, overrides);
  } catch (const std::exception &e) {
    std::cerr << "ici-web: " << e.what() << "\n";
    return 2;
  }
  if (checkOnly) {
    std::cout << "ici-web: config ok\n";
    return 0;
  }
  const std::filesystem::path dataDir = web::resolveDataDir(c);
  std::error_code ec;
  std::filesystem::create_directories(dataDir, ec);
  if (ec || !std::filesystem::is_directory(dataDir)) {
    std::cerr << fmt::format("ici-web: data_dir {}: cannot create it ({})\n", dataDir.string(), ec.message());
    return 2;
  }
  signal(SIGINT, onSignal);
  signal(SIGTERM, onSignal);
  signal(SIGPIPE, SIG_IGN); // a browser that goes away mid-write is an error return, not a signal

  web::LiveView view(c, dataDir);
  ici::SubOptions so;
  so.out = dataDir;
  so.source = c.source;
  so.graceS = 2.0;
  so.write = true;
  so.maxScanBytes = uint64_t{1} << 30;
  so.observer = &view;
  so.tool = "ici-web";
  // ici-sub's lines (scans written, complaints about samples) go to the log.
  ici::SubSampleHandler handler(so, std::cout, std::cerr);
  std::unique_ptr<ici::dds::Subscriber> bus;
  web::WebServer server(c, view);
  try {
    bus = std::make_unique<ici::dds::Subscriber>(c.ddsDomain, c.ddsConfig, c.tileDepth);
    server.start();
  } catch (const std::exception &e) {
    std::cerr << "ici-web: " << e.what() << "\n";
    return 2;
  }
  std::cout << fmt::format("ici-web: serving http://{}:{}/ ; DDS domain {}, {}; scans in {}\n",
                           c.bind.find(':') != std::string::npos ? "[" + c.bind + "]" : c.bind, c.port, c.ddsDomain,
                           bus->origin(), dataDir.string())
            << std::flush;

  while (!stopRequested.load()) {
    bus->wait(50);
    const int64_t mono = clockNs(CLOCK_MONOTONIC);
    view.tick(mono);
    // Events first: a start creates the scan its tiles then join.
    bus->takeScanEvents([&](const uint8_t *d, size_t n) { handler.onScanEventPayload(d, n, mono); });
    bus->takeTiles([&](const uint8_t *d, size_t n) {
      handler.onTilePayload(d, n, clockNs(CLOCK_REALTIME), clockNs(CLOCK_MONOTONIC));
    });
    bus->takeHealth([&](const uint8_t *d, size_t n) { handler.onHealthPayload(d, n); });
    handler.poll(clockNs(CLOCK_MONOTONIC));
  }
  std::cout << "ici-web: stopping\n" << std::flush;
  server.stop();
  return 0;
}
