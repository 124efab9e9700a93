#pragma once
// A child process for tests (e.g. arv-fake-gv-camera-0.8): started with posix_spawnp, killed with
// SIGKILL and reaped by the destructor at the latest, so a failing test leaves nothing running.
// Thread-bound.

#include <sys/types.h>

#include <chrono>
#include <string>
#include <vector>

namespace ici::test {

class ChildProcess {
public:
  // argv[0] is looked up on PATH. Throws std::runtime_error when it cannot be started.
  explicit ChildProcess(const std::vector<std::string> &argv);
  ~ChildProcess();
  ChildProcess(const ChildProcess &) = delete;
  ChildProcess &operator=(const ChildProcess &) = delete;

  [[nodiscard]] pid_t pid() const { return pid_; }
  [[nodiscard]] bool running() const { return pid_ > 0; }
  // Sends `signal` and reaps the process. Returns its wait status.
  int kill(int signal);

private:
  pid_t pid_ = -1;
};

// The full path of an executable on PATH, empty when there is none.
[[nodiscard]] std::string findOnPath(const std::string &name);

// True once some socket of this network namespace is bound to UDP `port` (read from /proc/net/udp);
// false after `timeout`.
[[nodiscard]] bool waitForUdpPort(int port, std::chrono::milliseconds timeout);

} // namespace ici::test
