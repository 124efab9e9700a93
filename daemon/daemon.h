#pragma once
// The scan lifecycle (DESIGN §6–7) around the pipeline:
//
//   idle ──start──► scanning ──stop / last frame──► processing ──results written──► idle
//     ▲                 │ camera lost, overflow, abort, ...                            │
//     └────reset──── fault ◄──────────────────────── (a scan that failed) ◄───────────┘
//
// A command that does not fit the state is rejected with the reason and changes nothing. A scan that
// fails is written as failed (result.yaml status: failed, scan.json) and latches the fault until reset;
// the daemon keeps running and keeps trying to reconnect a lost camera.
// Thread-safe: commands and status may come from any thread (control socket, Modbus, signals).

#include <chrono>
#include <condition_variable>
#include <cstdint>
#include <deque>
#include <memory>
#include <mutex>
#include <optional>
#include <string>

#include "daemon/daemon_config.h"
#include "daemon/pipeline.h"
#include "daemon/scan_context.h"

namespace ici {

enum class DaemonState { Idle = 0, Scanning = 1, Processing = 2, Fault = 3 };
const char *stateName(DaemonState s);

// Why a command was refused (Modbus maps it to its exception codes and input register 20).
enum class Refusal { None, WrongState, Unavailable, UnknownRecipe };

struct CommandOutcome {
  bool ok = true;
  Refusal refusal = Refusal::None;
  std::string error; // why it was rejected, without the command's name ("not idle (state scanning)")
};

// The counters a line system polls (Modbus input registers): the current scan while one runs, else the last.
struct DaemonCounters {
  DaemonState state = DaemonState::Idle;
  uint64_t acceptedCommands = 0, rejectedCommands = 0;
  FaultCode faultCode = FaultCode::None;
  uint32_t partId = 0;
  uint64_t framesAcquired = 0, framesDropped = 0, tiles = 0;
  double meanConfidence = 0.0, coverage = 0.0; // last finished scan
  // Of the scan whose part id is above: the current scan's verdict is None until it has finished.
  uint16_t recipe = 0;
  VerdictResult verdict = VerdictResult::None;
  bool cameraConnected = false;
  double uptimeS = 0.0;
  uint64_t scansCompleted = 0;
};

// What the last finished scan left (status, Modbus input registers 4–13).
struct ScanReport {
  std::string id;
  uint32_t partId = 0;
  std::string status; // ok | failed | aborted
  uint64_t frames = 0, dropped = 0, tiles = 0;
  double meanConfidence = 0.0, coverage = 0.0;
  uint16_t recipeIndex = 0;
  std::string recipeName;
  Verdict verdict; // Fail for every scan whose status is not ok
};

class Daemon {
public:
  Daemon(const DaemonConfig &config, std::unique_ptr<Camera> camera, PipelineDevices devices = {});
  ~Daemon();

  void startPipeline();
  // Aborts a running scan, waits up to `timeout` for its files, stops the pipeline.
  void shutdown(std::chrono::milliseconds timeout = std::chrono::seconds(20));

  // Starts a scan of part partId (default: the daemon's choice) with recipe `recipe` (an index below
  // recipeCount(); another is refused with Refusal::UnknownRecipe and changes nothing). The one-argument
  // form uses recipe 0.
  CommandOutcome start(std::optional<uint32_t> partId, uint16_t recipe);
  CommandOutcome start(std::optional<uint32_t> partId) { return start(partId, 0); }
  CommandOutcome stop();
  CommandOutcome abort(const std::string &why = "abort command");
  CommandOutcome reset();

  [[nodiscard]] DaemonState state() const;
  [[nodiscard]] std::string statusJson() const;
  [[nodiscard]] std::string healthJson() const;
  // The Health topic's sample: the counters of status and health in one value.
  [[nodiscard]] HealthInfo healthInfo() const;
  [[nodiscard]] uint64_t acceptedCommands() const;
  [[nodiscard]] uint64_t rejectedCommands() const;
  [[nodiscard]] std::optional<ScanReport> lastScan() const;
  [[nodiscard]] DaemonCounters counters() const;
  [[nodiscard]] bool cameraConnected() const { return pipeline_.cameraConnected(); }
  // Recipes a start may select (the config's recipes, or 1: the implicit recipe 0). Fixed at construction.
  [[nodiscard]] size_t recipeCount() const { return ici::recipeCount(config_); }
  // Blocks until the state is one of idle/fault (no scan in flight) or the timeout passes.
  bool waitIdle(std::chrono::milliseconds timeout) const;

  [[nodiscard]] Pipeline &pipeline() { return pipeline_; }

private:
  void onAcquisitionEnded(ScanContext &scan);
  void onScanFinished(ScanContext &scan);
  CommandOutcome reject(const char *command, Refusal refusal, const std::string &why);
  std::string newScanId();
  ReconSetup setupFor(const Recipe &recipe, std::string &error) const;

  DaemonConfig config_;
  Pipeline pipeline_;
  mutable std::mutex mutex_;
  mutable std::condition_variable changed_;
  DaemonState state_ = DaemonState::Idle;
  FaultCode faultCode_ = FaultCode::None;
  std::string faultMessage_;
  std::unique_ptr<ScanContext> current_;             // the scan in flight
  std::deque<std::unique_ptr<ScanContext>> retired_; // finished scans kept until no stage can touch them
  std::optional<ScanReport> last_;
  uint64_t accepted_ = 0, rejected_ = 0, scans_ = 0, failedScans_ = 0, finishedScans_ = 0;
  uint32_t defaultPart_ = 0;
  int64_t startMonoNs_ = 0;
};

} // namespace ici
