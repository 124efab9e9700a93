// ctl_fake_icid SOCKET: a ControlServer hosted by a toy state machine, for the ici-ctl integration test
// (ctl.cmake). Runs until SIGTERM or SIGINT, then stops the server (removing the socket) and exits 0.
//
//   idle --start [N]--> scanning --stop--> processing --(300 ms)--> idle
//   scanning|processing --abort--> idle;   start with part 13 --> fault;   fault --reset--> idle
//
// Thread-safe as ControlHandler requires: one mutex around the state.

#include <signal.h>

#include <chrono>
#include <cstdio>
#include <mutex>
#include <string>

#include "daemon/control/control_server.h"
#include "daemon/control/json.h"

namespace {

using Clock = std::chrono::steady_clock;

class ToyDaemon : public ici::ControlHandler {
public:
  ici::CommandResult start(std::optional<uint32_t> partId) override {
    std::lock_guard lock(mutex_);
    settle();
    if (state_ == "scanning") return ici::CommandResult::rejected("already scanning (state scanning)");
    if (state_ != "idle") return ici::CommandResult::rejected("not idle (state " + state_ + ")");
    ++scans_;
    partId_ = partId.value_or(0);
    frames_ = 0;
    if (partId_ == 13) { // the unlucky part: the camera "vanishes"
      state_ = "fault";
      fault_ = "camera lost";
      return ici::CommandResult::accepted();
    }
    state_ = "scanning";
    return ici::CommandResult::accepted();
  }
  ici::CommandResult stop() override {
    std::lock_guard lock(mutex_);
    settle();
    if (state_ != "scanning") return ici::CommandResult::rejected("not scanning (state " + state_ + ")");
    state_ = "processing";
    frames_ = 120;
    processingSince_ = Clock::now();
    return ici::CommandResult::accepted();
  }
  ici::CommandResult abort() override {
    std::lock_guard lock(mutex_);
    settle();
    if (state_ != "scanning" && state_ != "processing")
      return ici::CommandResult::rejected("no scan to abort (state " + state_ + ")");
    state_ = "idle";
    return ici::CommandResult::accepted();
  }
  ici::CommandResult reset() override {
    std::lock_guard lock(mutex_);
    if (state_ != "fault") return ici::CommandResult::rejected("no fault to reset (state " + state_ + ")");
    state_ = "idle";
    fault_.clear();
    return ici::CommandResult::accepted();
  }
  std::string statusJson() override {
    std::lock_guard lock(mutex_);
    settle();
    return ici::json::ObjectBuilder()
        .add("state", state_)
        .add("scan_id", scans_ ? "scan-" + std::to_string(scans_) : std::string())
        .add("part_id", partId_)
        .add("frames", frames_)
        .add("dropped", 0)
        .add("tiles", state_ == "idle" && scans_ ? 6 : 0)
        .add("fault", fault_)
        .str();
  }
  std::string healthJson() override {
    return ici::json::ObjectBuilder().add("uptime_s", 1).addRaw("camera", R"({"connected":true})").str();
  }

private:
  void settle() {
    if (state_ == "processing" && Clock::now() - processingSince_ > std::chrono::milliseconds(300)) state_ = "idle";
  }

  std::mutex mutex_;
  std::string state_ = "idle";
  std::string fault_;
  uint32_t partId_ = 0;
  int scans_ = 0;
  int frames_ = 0;
  Clock::time_point processingSince_;
};

} // namespace

int main(int argc, char **argv) {
  if (argc != 2) {
    std::fprintf(stderr, "usage: ctl_fake_icid SOCKET\n");
    return 2;
  }
  // Block the signals before the server's thread exists so that only sigwait() below sees them.
  sigset_t signals;
  sigemptyset(&signals);
  sigaddset(&signals, SIGTERM);
  sigaddset(&signals, SIGINT);
  pthread_sigmask(SIG_BLOCK, &signals, nullptr);

  ToyDaemon daemon;
  ici::ControlServer server(daemon, ici::ControlServerOptions{.socketPath = argv[1]});
  try {
    server.start();
  } catch (const ici::ControlError &e) {
    std::fprintf(stderr, "ctl_fake_icid: %s\n", e.what());
    return 1;
  }
  int sig = 0;
  sigwait(&signals, &sig);
  server.stop();
  return 0;
}
