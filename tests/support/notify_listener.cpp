#include "tests/support/notify_listener.h"

#include <poll.h>
#include <sys/eventfd.h>
#include <sys/socket.h>
#include <sys/un.h>
#include <unistd.h>

#include <array>
#include <cerrno>
#include <cstdint>
#include <cstring>
#include <stdexcept>

namespace ici::test {

namespace {

std::runtime_error sysError(const std::string &what) {
  return std::runtime_error("NotifyListener: " + what + ": " + std::strerror(errno));
}

} // namespace

bool NotifyListener::Message::hasLine(std::string_view prefix) const { return value(prefix).has_value(); }

std::optional<std::string> NotifyListener::Message::value(std::string_view key) const {
  std::string_view rest = text;
  while (!rest.empty()) {
    const std::size_t end = rest.find('\n');
    const std::string_view line = rest.substr(0, end);
    if (line.substr(0, key.size()) == key) {
      return std::string(line.substr(key.size()));
    }
    if (end == std::string_view::npos) {
      break;
    }
    rest.remove_prefix(end + 1);
  }
  return std::nullopt;
}

NotifyListener::NotifyListener(std::filesystem::path socketPath) : path_(std::move(socketPath)) {
  sockaddr_un addr{};
  addr.sun_family = AF_UNIX;
  const std::string p = path_.string();
  if (p.size() >= sizeof(addr.sun_path)) {
    throw std::runtime_error("NotifyListener: socket path longer than " +
                             std::to_string(sizeof(addr.sun_path) - 1) + " bytes: " + p);
  }
  std::memcpy(addr.sun_path, p.c_str(), p.size() + 1);
  fd_ = ::socket(AF_UNIX, SOCK_DGRAM | SOCK_CLOEXEC, 0);
  if (fd_ < 0) {
    throw sysError("socket");
  }
  // The sender's credentials with each datagram, as systemd gets them (NotifyAccess= checks the pid).
  const int on = 1;
  if (::setsockopt(fd_, SOL_SOCKET, SO_PASSCRED, &on, sizeof(on)) != 0) {
    ::close(fd_);
    throw sysError("SO_PASSCRED");
  }
  ::unlink(p.c_str());
  if (::bind(fd_, reinterpret_cast<const sockaddr *>(&addr), sizeof(addr)) != 0) {
    const auto error = sysError("bind " + p);
    ::close(fd_);
    throw error;
  }
  stopFd_ = ::eventfd(0, EFD_CLOEXEC);
  if (stopFd_ < 0) {
    const auto error = sysError("eventfd");
    ::close(fd_);
    throw error;
  }
  receiver_ = std::thread([this] { receive(); });
}

NotifyListener::~NotifyListener() {
  const uint64_t one = 1;
  [[maybe_unused]] const ssize_t n = ::write(stopFd_, &one, sizeof(one));
  receiver_.join();
  ::close(stopFd_);
  ::close(fd_);
  ::unlink(path_.c_str());
}

void NotifyListener::receive() {
  std::array<char, 4096> buffer{}; // sd_notify messages are short; systemd itself reads at most a page
  alignas(cmsghdr) std::array<char, CMSG_SPACE(sizeof(ucred))> control{};
  for (;;) {
    std::array<pollfd, 2> fds{{{fd_, POLLIN, 0}, {stopFd_, POLLIN, 0}}};
    if (::poll(fds.data(), fds.size(), -1) < 0) {
      if (errno == EINTR) {
        continue;
      }
      return;
    }
    if ((fds[1].revents & POLLIN) != 0) {
      return;
    }
    if ((fds[0].revents & POLLIN) == 0) {
      continue;
    }
    iovec iov{buffer.data(), buffer.size()};
    msghdr msg{};
    msg.msg_iov = &iov;
    msg.msg_iovlen = 1;
    msg.msg_control = control.data();
    msg.msg_controllen = control.size();
    const ssize_t n = ::recvmsg(fd_, &msg, MSG_DONTWAIT | MSG_CMSG_CLOEXEC);
    if (n < 0) {
      continue; // EAGAIN after a spurious wake-up, EINTR
    }
    Message m;
    m.received = Clock::now();
    m.text.assign(buffer.data(), static_cast<std::size_t>(n));
    for (cmsghdr *c = CMSG_FIRSTHDR(&msg); c != nullptr; c = CMSG_NXTHDR(&msg, c)) {
      if (c->cmsg_level == SOL_SOCKET && c->cmsg_type == SCM_CREDENTIALS) {
        ucred cred{};
        std::memcpy(&cred, CMSG_DATA(c), sizeof(cred));
        m.senderPid = cred.pid;
      }
    }
    {
      const std::lock_guard lock(mutex_);
      messages_.push_back(std::move(m));
    }
    arrived_.notify_all();
  }
}

std::vector<NotifyListener::Message> NotifyListener::messages() const {
  const std::lock_guard lock(mutex_);
  return messages_;
}

std::vector<NotifyListener::Message> NotifyListener::matching(std::string_view prefix) const {
  const std::lock_guard lock(mutex_);
  std::vector<Message> out;
  for (const Message &m : messages_) {
    if (m.hasLine(prefix)) {
      out.push_back(m);
    }
  }
  return out;
}

std::optional<NotifyListener::Message> NotifyListener::waitFor(std::string_view prefix,
                                                               std::chrono::milliseconds timeout) const {
  auto found = waitForCount(prefix, 1, timeout);
  if (found.empty()) {
    return std::nullopt;
  }
  return std::move(found.front());
}

std::vector<NotifyListener::Message> NotifyListener::waitForCount(std::string_view prefix, std::size_t count,
                                                                  std::chrono::milliseconds timeout) const {
  const auto deadline = Clock::now() + timeout;
  std::unique_lock lock(mutex_);
  std::vector<Message> out;
  std::size_t scanned = 0; // messages already looked at: each arrival is checked once
  for (;;) {
    for (; scanned < messages_.size() && out.size() < count; ++scanned) {
      if (messages_[scanned].hasLine(prefix)) {
        out.push_back(messages_[scanned]);
      }
    }
    if (out.size() >= count || arrived_.wait_until(lock, deadline) == std::cv_status::timeout) {
      // One last look: a message may have arrived with the timeout.
      for (; scanned < messages_.size() && out.size() < count; ++scanned) {
        if (messages_[scanned].hasLine(prefix)) {
          out.push_back(messages_[scanned]);
        }
      }
      return out;
    }
  }
}

} // namespace ici::test
