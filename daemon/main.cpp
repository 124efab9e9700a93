// icid --config F [--set key=value]... [--check] [--once [--part N] [--recipe R]]
// The inline computational imaging daemon (DESIGN §5–7): builds the camera and the pipeline from the
// config, serves the control socket, tells systemd how it is doing, and runs until SIGTERM.

#include <malloc.h>
#include <signal.h>
#include <unistd.h>

#include <algorithm>
#include <atomic>
#include <cmath>
#include <chrono>
#include <cstdio>
#include <filesystem>
#include <iostream>
#include <optional>
#include <string>
#include <thread>
#include <vector>

#include <fmt/format.h>
#include <spdlog/spdlog.h>

#include "core/huge_pages.h"
#include "daemon/control/control_server.h"
#include "daemon/daemon.h"
#include "daemon/daemon_config.h"
#include "daemon/devices.h"
#include "daemon/notify.h"
#include "daemon/scan_output.h"
#include "drivers/plc/modbus_server.h"

namespace {

constexpr const char *kUsage = R"(usage: icid [--config FILE] [--set key=value]... [--check] [--once [--part N] [--recipe R]]

  --config FILE              the daemon config (YAML); default: the embedded config/icid.yaml
  --set key=value            override any config key (value parsed as YAML), repeatable
  --check                    validate the config, print what it sets up, and exit (0 valid, 2 not)
  --once                     run one scan as soon as the camera is ready, print its summary, exit
                             (0 when the scan succeeded, 1 when it failed)
  --part N                   part id of the --once scan
  --recipe R                 recipe index of the --once scan (default 0; docs/modbus.md)
  --print-config-reference   print the config key reference (Markdown) and exit
  --print-default-config     print the embedded config/icid.yaml and exit
  --help
)";

// The control socket's commands, forwarded to the daemon.
class ControlAdapter : public ici::ControlHandler {
public:
  explicit ControlAdapter(ici::Daemon &d) : daemon_(d) {}
  ici::CommandResult start(std::optional<uint32_t> part) override { return of(daemon_.start(part)); }
  ici::CommandResult startWithRecipe(std::optional<uint32_t> part, uint16_t recipe) override {
    return of(daemon_.start(part, recipe));
  }
  ici::CommandResult stop() override { return of(daemon_.stop()); }
  ici::CommandResult abort() override { return of(daemon_.abort("abort command (control socket)")); }
  ici::CommandResult reset() override { return of(daemon_.reset()); }
  std::string statusJson() override { return daemon_.statusJson(); }
  std::string healthJson() override {
    std::string h = daemon_.healthJson();
    if (const ici::ModbusServer *m = modbus_.load()) {
      h.pop_back(); // the closing brace: append the PLC server's counters
      h += ",\"modbus\":" + m->statsJson() + "}";
    }
    return h;
  }
  // Set once the Modbus server runs (after this adapter already serves the control socket).
  void attach(const ici::ModbusServer *m) { modbus_.store(m); }

private:
  static ici::CommandResult of(const ici::CommandOutcome &o) {
    return o.ok ? ici::CommandResult::accepted() : ici::CommandResult::rejected(o.error);
  }
  ici::Daemon &daemon_;
  std::atomic<const ici::ModbusServer *> modbus_{nullptr};
};

// The PLC's Modbus commands and registers, from the daemon. Holding 3 selects one of the config's
// recipes (recipe 0, the config itself, when it has none); input 14 is the verdict of the scan in 4–5.
class PlcAdapter : public ici::PlcHandler {
public:
  explicit PlcAdapter(ici::Daemon &d) : daemon_(d) {}
  ici::PlcCommandResult start(uint32_t partId, uint16_t recipe) override { return of(daemon_.start(partId, recipe)); }
  ici::PlcCommandResult stop() override { return of(daemon_.stop()); }
  ici::PlcCommandResult abort() override { return of(daemon_.abort("abort command (Modbus)")); }
  ici::PlcCommandResult reset() override { return of(daemon_.reset()); }
  ici::PlcSnapshot snapshot() override {
    const ici::DaemonCounters c = daemon_.counters();
    ici::PlcSnapshot s;
    s.state = static_cast<int>(c.state);
    s.acceptedCommands = c.acceptedCommands;
    s.faultCode = static_cast<uint16_t>(c.faultCode);
    s.partId = c.partId;
    s.framesAcquired = c.framesAcquired;
    s.framesDropped = c.framesDropped;
    s.tilesPublished = c.tiles;
    s.meanConfidenceMilli = static_cast<uint16_t>(std::lround(std::clamp(c.meanConfidence, 0.0, 1.0) * 1000));
    s.coveragePermille = static_cast<uint16_t>(std::lround(std::clamp(c.coverage, 0.0, 1.0) * 1000));
    s.cameraConnected = c.cameraConnected;
    s.uptimeS = static_cast<uint32_t>(c.uptimeS);
    s.scansCompleted = static_cast<uint32_t>(c.scansCompleted);
    s.verdict = static_cast<uint16_t>(c.verdict);
    s.recipe = c.recipe;
    return s;
  }
  bool recipeExists(uint16_t recipe) override { return recipe < daemon_.recipeCount(); }

private:
  static ici::PlcCommandResult of(const ici::CommandOutcome &o) {
    if (o.ok) return ici::PlcCommandResult::accepted();
    switch (o.refusal) {
    case ici::Refusal::Unavailable: return ici::PlcCommandResult::rejected(ici::PlcResult::Unavailable, o.error);
    case ici::Refusal::UnknownRecipe: return ici::PlcCommandResult::rejected(ici::PlcResult::UnknownRecipe, o.error);
    default: return ici::PlcCommandResult::rejected(ici::PlcResult::WrongState, o.error);
    }
  }
  ici::Daemon &daemon_;
};

int runOnce(ici::Daemon &daemon, const ici::DaemonConfig &cfg, std::optional<uint32_t> part, uint16_t recipe) {
  using namespace std::chrono_literals;
  const auto deadline = std::chrono::steady_clock::now() + 30s;
  while (!daemon.cameraConnected() && std::chrono::steady_clock::now() < deadline) std::this_thread::sleep_for(20ms);
  const ici::CommandOutcome o = daemon.start(part, recipe);
  if (!o.ok) {
    std::cerr << "icid: cannot start the scan: " << o.error << "\n";
    return 1;
  }
  while (daemon.state() == ici::DaemonState::Scanning || daemon.state() == ici::DaemonState::Processing) {
    daemon.waitIdle(1s);
    const ici::DaemonState st = daemon.state();
    if (st == ici::DaemonState::Scanning || st == ici::DaemonState::Processing) {
      const auto h = daemon.pipeline().stages();
      auto stage = [&](const char *name) {
        for (const auto &s : h)
          if (s.name == name) return s;
        return ici::StageSnapshot{};
      };
      spdlog::info("{}: {} frames in, {} estimates integrated, {} tiles written", ici::stateName(st),
                   h.front().in, stage("integrate").in, stage("output").out);
    }
  }
  const auto last = daemon.lastScan();
  if (!last) return 1;
  const auto dir = std::filesystem::path(cfg.output.dir) / last->id;
  std::string reasons;
  for (const auto &why : last->verdict.reasons) reasons += (reasons.empty() ? " (" : "; ") + why;
  if (!reasons.empty()) reasons += ")";
  std::cout << fmt::format("icid: scan {} {}: {} frames ({} dropped), {} tiles, coverage {:.1f}%, mean confidence "
                           "{:.3f}\n  recipe {} '{}': verdict {}{}\n  result: {}\n  scan.json: {}\n",
                           last->id, last->status, last->frames, last->dropped, last->tiles, 100.0 * last->coverage,
                           last->meanConfidence, last->recipeIndex, last->recipeName,
                           ici::verdictName(last->verdict.result), reasons, dir.string(),
                           (dir / "scan.json").string());
  return last->status == "ok" ? 0 : 1;
}

} // namespace

int main(int argc, char **argv) {
  // Large buffers (per scan and per tile) always mapped, and unmapped when freed: fixing the threshold
  // turns off glibc's dynamic one, which rose with every large buffer freed and let the peak RSS creep
  // up over the first scans (docs/daemon.md). A threshold of 4 MiB (per-tile buffers from the heap) with a
  // 64 MiB trim threshold took more than half of the page faults off a scan but let the peak creep again, 17 MiB
  // over 20 small scans; without the trim threshold it gained nothing. The per-frame path allocates
  // nothing either way.
  mallopt(M_MMAP_THRESHOLD, 128 * 1024);
  ici::useHugePagesForLargeMats(); // the planes on 2 MiB pages: fewer page faults (core/huge_pages.h)
  ici::keepLargeBuffers();         // and kept for the next scan instead of faulted afresh (core/huge_pages.h)
  std::optional<std::string> configPath;
  std::vector<std::string> sets;
  bool check = false, once = false;
  std::optional<uint32_t> part;
  uint16_t recipe = 0;
  for (int i = 1; i < argc; ++i) {
    const std::string a = argv[i];
    if (a == "--help" || a == "-h") {
      std::cout << kUsage;
      return 0;
    } else if (a == "--config" && i + 1 < argc) {
      configPath = argv[++i];
    } else if (a == "--set" && i + 1 < argc) {
      sets.emplace_back(argv[++i]);
    } else if (a == "--check") {
      check = true;
    } else if (a == "--once") {
      once = true;
    } else if (a == "--part" && i + 1 < argc) {
      try {
        const unsigned long v = std::stoul(argv[++i]);
        if (v > 0xffffffffUL) throw std::out_of_range("part");
        part = static_cast<uint32_t>(v);
      } catch (const std::exception &) {
        std::cerr << "icid: --part: expected an unsigned 32-bit number\n";
        return 2;
      }
    } else if (a == "--recipe" && i + 1 < argc) {
      try {
        const std::string text = argv[++i];
        size_t used = 0;
        const unsigned long v = std::stoul(text, &used);
        if (used != text.size() || v > 0xffffUL) throw std::out_of_range("recipe");
        recipe = static_cast<uint16_t>(v);
      } catch (const std::exception &) {
        std::cerr << "icid: --recipe: expected a recipe index 0..65535\n";
        return 2;
      }
    } else if (a == "--print-config-reference") {
      std::cout << ici::daemonConfigReference();
      return 0;
    } else if (a == "--print-default-config") {
      std::cout << ici::embeddedConfig();
      return 0;
    } else {
      std::cerr << "icid: unknown argument '" << a << "'\n" << kUsage;
      return 2;
    }
  }

  ici::DaemonConfig cfg;
  try {
    cfg = ici::loadDaemonConfig(configPath, sets);
  } catch (const std::exception &e) {
    std::cerr << "icid: config: " << e.what() << "\n";
    return 2;
  }
  if (check) {
    const std::string transport =
        cfg.transport.source == "encoder"
            ? fmt::format("encoder {}:{}", cfg.transport.encoder.host, cfg.transport.encoder.port)
            : cfg.transport.source;
    const std::string strobe = cfg.strobe.mode == "select"   ? fmt::format("select ({} {})", cfg.strobe.backend, cfg.strobe.chip)
                               : cfg.strobe.mode == "camera" ? std::string("camera output lines")
                                                             : std::string("none");
    std::cout << fmt::format("icid: config {} is valid: camera {}, transport {}, strobe {}, modbus {}, output {}, "
                             "record {}, control {}\n",
                             configPath.value_or("(embedded icid.yaml)"), cfg.camera.driver, transport, strobe,
                             cfg.modbus.enabled ? fmt::format("{}:{}", cfg.modbus.bind, cfg.modbus.port) : "off",
                             cfg.output.dir, cfg.record.dir.empty() ? "off" : cfg.record.dir, cfg.control.socket);
    for (size_t r = 0; r < cfg.recipes.size(); ++r)
      std::cout << fmt::format("  recipe {}: {}{}\n", r, cfg.recipes[r].name,
                               cfg.recipes[r].tolerances().any() ? "" : " (no tolerances: verdict none)");
    return 0;
  }
  spdlog::set_level(spdlog::level::from_str(cfg.log.level));
  if (std::getenv("JOURNAL_STREAM")) spdlog::set_pattern("[%l] %v"); // the journal stamps time itself

  // Signals are taken synchronously by the main thread: block them before any thread starts.
  sigset_t sigs;
  sigemptyset(&sigs);
  sigaddset(&sigs, SIGTERM);
  sigaddset(&sigs, SIGINT);
  sigaddset(&sigs, SIGHUP);
  pthread_sigmask(SIG_BLOCK, &sigs, nullptr);
  signal(SIGPIPE, SIG_IGN);

  ici::Notifier notifier;
  // Declared so that destruction stops the servers before their handlers and the daemon go.
  std::unique_ptr<ici::Daemon> daemon;
  std::unique_ptr<ControlAdapter> adapter;
  std::unique_ptr<PlcAdapter> plcAdapter;
  std::unique_ptr<ici::ControlServer> server;
  std::unique_ptr<ici::ModbusServer> modbus;
  try { // before any scan can start: the scans a killed daemon left are closed as failed, never left open
    const auto closed = ici::recoverInterruptedScans(cfg.output.dir);
    if (!closed.empty()) spdlog::warn("start-up: {} interrupted scan(s) in {} closed as failed", closed.size(), cfg.output.dir);
  } catch (const std::exception &e) {
    spdlog::error("start-up: {}", e.what());
  }
  try {
    ici::LineDevices devices = ici::buildLineDevices(cfg); // every line device, from the config (devices.h)
    daemon = std::make_unique<ici::Daemon>(cfg, std::move(devices.camera), std::move(devices.pipeline));
    daemon->startPipeline();
    adapter = std::make_unique<ControlAdapter>(*daemon);
    ici::ControlServerOptions opts;
    opts.socketPath = cfg.control.socket;
    opts.idleTimeout = std::chrono::milliseconds(static_cast<int64_t>(cfg.control.clientTimeoutS * 1000));
    server = std::make_unique<ici::ControlServer>(*adapter, opts);
    server->start();
    if (cfg.modbus.enabled) {
      plcAdapter = std::make_unique<PlcAdapter>(*daemon);
      modbus = ici::buildPlcServer(cfg, *plcAdapter);
      modbus->start();
      adapter->attach(modbus.get());
    }
  } catch (const std::exception &e) {
    std::cerr << "icid: " << e.what() << "\n";
    spdlog::error("start-up failed: {}", e.what());
    return 1;
  }
  spdlog::info("icid ready: camera {}, control socket {}, Modbus {}, DDS {}, results in {}", cfg.camera.driver,
               cfg.control.socket, modbus ? fmt::format("{}:{}", cfg.modbus.bind, modbus->port()) : "off",
               cfg.dds.enabled ? fmt::format("domain {}", cfg.dds.domain) : "off", cfg.output.dir);
  notifier.readyWithStatus("idle");

  int rc = 0;
  if (once) {
    std::atomic<bool> finished{false};
    std::thread watchdog([&] {
      while (!finished.load()) {
        notifier.watchdog();
        std::this_thread::sleep_for(std::chrono::milliseconds(200));
      }
    });
    rc = runOnce(*daemon, cfg, part, recipe);
    finished.store(true);
    watchdog.join();
  } else {
    // Ping the watchdog at half its period; each ping also refreshes STATUS when the state changed.
    const auto ping = ici::Notifier::watchdogPingPeriod().value_or(std::chrono::seconds(1));
    timespec wait{static_cast<time_t>(ping.count() / 1'000'000), static_cast<long>((ping.count() % 1'000'000) * 1000)};
    std::string lastStatus;
    for (;;) {
      siginfo_t info{};
      const int sig = sigtimedwait(&sigs, &info, &wait);
      if (sig == SIGTERM || sig == SIGINT) {
        spdlog::info("signal {}: shutting down", sig == SIGTERM ? "SIGTERM" : "SIGINT");
        break;
      }
      if (sig == SIGHUP) spdlog::info("SIGHUP: the config is read at start only; restart to apply changes");
      notifier.watchdog();
      const auto st = daemon->state();
      std::string text = ici::stateName(st);
      if (const auto last = daemon->lastScan())
        text += fmt::format(", last scan {} {}", last->id, last->status);
      if (!daemon->cameraConnected()) text += ", camera not connected";
      if (text != lastStatus) {
        notifier.status(text);
        lastStatus = text;
      }
    }
  }
  notifier.stopping();
  // No new commands once shutdown has begun: stop the servers, then close the running scan.
  server->stop();
  if (modbus) modbus->stop();
  daemon->shutdown();
  spdlog::info("icid stopped");
  return rc;
}
