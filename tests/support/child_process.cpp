#include "tests/support/child_process.h"

#include <signal.h>
#include <spawn.h>
#include <sys/wait.h>
#include <unistd.h>

#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <sstream>
#include <stdexcept>
#include <thread>

extern char **environ;

namespace ici::test {

ChildProcess::ChildProcess(const std::vector<std::string> &argv) {
  if (argv.empty()) throw std::invalid_argument("ChildProcess: empty argv");
  std::vector<char *> args;
  for (const auto &a : argv) args.push_back(const_cast<char *>(a.c_str()));
  args.push_back(nullptr);
  const int rc = posix_spawnp(&pid_, argv[0].c_str(), nullptr, nullptr, args.data(), environ);
  if (rc != 0) {
    pid_ = -1;
    throw std::runtime_error("ChildProcess: cannot start " + argv[0] + ": " + std::strerror(rc));
  }
}

ChildProcess::~ChildProcess() {
  if (running()) kill(SIGKILL);
}

int ChildProcess::kill(int signal) {
  if (!running()) return 0;
  ::kill(pid_, signal);
  int status = 0;
  while (waitpid(pid_, &status, 0) < 0 && errno == EINTR) {
  }
  pid_ = -1;
  return status;
}

std::string findOnPath(const std::string &name) {
  const char *path = std::getenv("PATH");
  std::stringstream dirs(path ? path : "/usr/bin:/bin");
  for (std::string dir; std::getline(dirs, dir, ':');) {
    const auto candidate = std::filesystem::path(dir) / name;
    if (::access(candidate.c_str(), X_OK) == 0) return candidate.string();
  }
  return {};
}

bool waitForUdpPort(int port, std::chrono::milliseconds timeout) {
  char hex[8];
  std::snprintf(hex, sizeof hex, ":%04X", port);
  const auto deadline = std::chrono::steady_clock::now() + timeout;
  do {
    // Lines: "sl local_address rem_address ...", local_address as HEXIP:HEXPORT.
    std::ifstream in("/proc/net/udp");
    std::string line;
    std::getline(in, line); // header
    while (std::getline(in, line)) {
      std::istringstream fields(line);
      std::string sl, local;
      fields >> sl >> local;
      if (local.size() > 5 && local.compare(local.size() - 5, 5, hex) == 0) return true;
    }
    std::this_thread::sleep_for(std::chrono::milliseconds(20));
  } while (std::chrono::steady_clock::now() < deadline);
  return false;
}

} // namespace ici::test
