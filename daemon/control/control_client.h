#pragma once
// The client side of the control protocol (control_server.h, docs/control.md): one connection to a
// daemon's control socket, requests answered one at a time. Used by ici-ctl and the tests.
// Thread-bound: one thread uses a ControlClient.

#include <chrono>
#include <filesystem>
#include <string>
#include <string_view>

#include "daemon/control/control_server.h"

namespace ici {

// Nobody accepts on the socket (no file, nothing listening, no permission): what() names the path and
// the cause ("no icid listening on /run/icid/icid.sock (connect: No such file or directory)").
class ControlConnectError : public ControlError {
public:
  using ControlError::ControlError;
};

class ControlClient {
public:
  static constexpr size_t kMaxReplyBytes = 1 << 20; // a longer "line" is not a reply of ours

  // Connects within timeout. Throws ControlConnectError.
  ControlClient(std::filesystem::path socketPath, std::chrono::milliseconds timeout);
  ~ControlClient();
  ControlClient(ControlClient &&other) noexcept;
  ControlClient &operator=(ControlClient &&other) noexcept;
  ControlClient(const ControlClient &) = delete;
  ControlClient &operator=(const ControlClient &) = delete;

  // Sends one request (without '\n') and returns its reply line (without '\n'). Throws ControlError
  // when no reply comes within timeout or the daemon closes the connection first.
  std::string request(std::string_view line, std::chrono::milliseconds timeout);

private:
  std::filesystem::path path_;
  int fd_ = -1;
  std::string buffer_; // received bytes after the last reply returned
};

} // namespace ici
