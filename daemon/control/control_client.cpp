#include "daemon/control/control_client.h"

#include <poll.h>
#include <sys/socket.h>
#include <sys/un.h>
#include <unistd.h>

#include <algorithm>
#include <cerrno>
#include <cstring>
#include <system_error>
#include <thread>
#include <utility>

#include <spdlog/spdlog.h>

namespace ici {
namespace {

using Clock = std::chrono::steady_clock;

std::string errnoText(int err) { return std::error_code(err, std::generic_category()).message(); }

int remainingMs(Clock::time_point deadline) {
  const auto left = std::chrono::ceil<std::chrono::milliseconds>(deadline - Clock::now()).count();
  return static_cast<int>(std::clamp<int64_t>(left, 0, 3'600'000));
}

} // namespace

ControlClient::ControlClient(std::filesystem::path socketPath, std::chrono::milliseconds timeout)
    : path_(std::move(socketPath)) {
  const std::string path = path_.string();
  sockaddr_un addr{};
  addr.sun_family = AF_UNIX;
  if (path.empty() || path.size() >= sizeof addr.sun_path)
    throw ControlConnectError(fmt::format("no icid listening on {} (socket path {})", path,
                                          path.empty() ? "empty" : "too long"));
  std::memcpy(addr.sun_path, path.data(), path.size());
  const auto deadline = Clock::now() + timeout;
  while (true) {
    fd_ = ::socket(AF_UNIX, SOCK_STREAM | SOCK_NONBLOCK | SOCK_CLOEXEC, 0);
    if (fd_ < 0) throw ControlConnectError(fmt::format("cannot reach icid on {} (socket: {})", path, errnoText(errno)));
    if (::connect(fd_, reinterpret_cast<const sockaddr *>(&addr), sizeof addr) == 0) return;
    const int err = errno;
    ::close(fd_);
    fd_ = -1;
    // EAGAIN: the daemon's accept backlog is full; it listens, so try again until the deadline.
    if (err != EAGAIN || Clock::now() >= deadline)
      throw ControlConnectError(fmt::format("no icid listening on {} (connect: {})", path, errnoText(err)));
    std::this_thread::sleep_for(std::chrono::milliseconds(10));
  }
}

ControlClient::~ControlClient() {
  if (fd_ >= 0) ::close(fd_);
}

ControlClient::ControlClient(ControlClient &&other) noexcept
    : path_(std::move(other.path_)), fd_(std::exchange(other.fd_, -1)), buffer_(std::move(other.buffer_)) {}

ControlClient &ControlClient::operator=(ControlClient &&other) noexcept {
  if (this != &other) {
    if (fd_ >= 0) ::close(fd_);
    path_ = std::move(other.path_);
    fd_ = std::exchange(other.fd_, -1);
    buffer_ = std::move(other.buffer_);
  }
  return *this;
}

std::string ControlClient::request(std::string_view line, std::chrono::milliseconds timeout) {
  const std::string path = path_.string();
  if (fd_ < 0) throw ControlError(fmt::format("icid on {}: not connected", path));
  const auto deadline = Clock::now() + timeout;
  const auto timedOut = [&] {
    return ControlError(fmt::format("icid on {} did not answer within {} ms", path, timeout.count()));
  };

  std::string out(line);
  out += '\n';
  for (size_t sent = 0; sent < out.size();) {
    const ssize_t n = ::send(fd_, out.data() + sent, out.size() - sent, MSG_NOSIGNAL | MSG_DONTWAIT);
    if (n > 0) {
      sent += static_cast<size_t>(n);
      continue;
    }
    if (errno == EINTR) continue;
    if (errno != EAGAIN && errno != EWOULDBLOCK)
      throw ControlError(fmt::format("icid on {}: send: {}", path, errnoText(errno)));
    pollfd p{fd_, POLLOUT, 0};
    if (::poll(&p, 1, remainingMs(deadline)) == 0) throw timedOut();
  }

  while (true) {
    if (const size_t nl = buffer_.find('\n'); nl != std::string::npos) {
      std::string reply = buffer_.substr(0, nl);
      buffer_.erase(0, nl + 1);
      return reply;
    }
    if (buffer_.size() > kMaxReplyBytes)
      throw ControlError(fmt::format("icid on {}: reply longer than {} bytes", path, kMaxReplyBytes));
    pollfd p{fd_, POLLIN, 0};
    const int ready = ::poll(&p, 1, remainingMs(deadline));
    if (ready < 0 && errno == EINTR) continue;
    if (ready < 0) throw ControlError(fmt::format("icid on {}: poll: {}", path, errnoText(errno)));
    if (ready == 0) throw timedOut();
    char buf[4096];
    const ssize_t n = ::recv(fd_, buf, sizeof buf, MSG_DONTWAIT);
    if (n > 0) {
      buffer_.append(buf, static_cast<size_t>(n));
    } else if (n == 0) {
      throw ControlError(fmt::format("icid on {} closed the connection without answering", path));
    } else if (errno != EINTR && errno != EAGAIN && errno != EWOULDBLOCK) {
      throw ControlError(fmt::format("icid on {}: recv: {}", path, errnoText(errno)));
    }
  }
}

} // namespace ici
