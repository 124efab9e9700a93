#include "drivers/net/socket_server.h"

#include <arpa/inet.h>
#include <fcntl.h>
#include <netinet/in.h>
#include <netinet/tcp.h>
#include <poll.h>
#include <pthread.h>
#include <sys/eventfd.h>
#include <sys/socket.h>
#include <unistd.h>

#include <algorithm>
#include <cerrno>
#include <cstdio>
#include <cstring>
#include <optional>
#include <stdexcept>
#include <system_error>

#include <spdlog/spdlog.h>

namespace ici::net {
namespace {

using Clock = std::chrono::steady_clock;

constexpr int64_t kMaxPollMs = 3'600'000; // so a huge timeout still fits poll()'s int; it just polls again
constexpr int kDrainReads = 4;            // drainOnClose: at most this many reads of kDrainBytes
constexpr size_t kDrainBytes = 1024;
static_assert(SocketPeer::kHostBytes >= INET_ADDRSTRLEN);
static_assert(SocketPeer::kNameBytes >= INET_ADDRSTRLEN + sizeof ":65535");

std::string errnoText(int err) { return std::error_code(err, std::generic_category()).message(); }

SocketPeer peerOf(const sockaddr_storage &addr) {
  SocketPeer p;
  if (addr.ss_family != AF_INET) {
    std::snprintf(p.name, sizeof p.name, "local");
    return p;
  }
  sockaddr_in in{};
  std::memcpy(&in, &addr, sizeof in);
  p.inet = true;
  p.ipv4 = ntohl(in.sin_addr.s_addr);
  p.port = ntohs(in.sin_port);
  if (!::inet_ntop(AF_INET, &in.sin_addr, p.host, sizeof p.host)) std::snprintf(p.host, sizeof p.host, "?");
  std::snprintf(p.name, sizeof p.name, "%s:%u", p.host, unsigned{p.port});
  return p;
}

} // namespace

void SocketClient::send(std::span<const uint8_t> bytes) { out_.insert(out_.end(), bytes.begin(), bytes.end()); }

void SocketClient::send(std::string_view text) {
  send(std::span(reinterpret_cast<const uint8_t *>(text.data()), text.size()));
}

// The server's thread. Owns the clients; touches the server only through its fds, options, handler and
// atomic counters. Built by start() on the owner's thread, so that what it allocates fails there.
class SocketServer::Loop {
public:
  explicit Loop(SocketServer &server) : s_(server), limits_(server.options_.limits), log_(server.options_.logName) {
    clients_.resize(limits_.maxClients);
    for (size_t i = 0; i < clients_.size(); ++i) clients_[i].slot_ = i;
    fds_.reserve(limits_.maxClients + 2);
    polled_.reserve(limits_.maxClients);
  }

  void run() {
    while (true) {
      const auto now = Clock::now();
      const bool accepting = now >= acceptPausedUntil_;
      fds_.clear();
      polled_.clear();
      fds_.push_back({s_.wakeFd_, POLLIN, 0});
      fds_.push_back({accepting ? s_.listenFd_ : -1, POLLIN, 0}); // a negative fd is skipped by poll()
      for (SocketClient &c : clients_) {
        if (c.fd_ < 0) continue;
        fds_.push_back({c.fd_, events(c), 0});
        polled_.push_back(&c);
      }
      if (::poll(fds_.data(), fds_.size(), pollTimeoutMs(now, accepting)) < 0) {
        if (errno == EINTR) continue;
        spdlog::error("{}: poll: {}", log_, errnoText(errno));
        std::this_thread::sleep_for(limits_.acceptBackoff); // ENOMEM: wait for memory rather than spin
        continue;
      }
      if (fds_[0].revents != 0) break; // stop()

      // Clients before new connections: a slot freed by a client that left is free for one that came after.
      const auto t = Clock::now();
      for (size_t i = 0; i < polled_.size(); ++i) {
        SocketClient &c = *polled_[i];
        const short revents = fds_[i + 2].revents;
        try {
          if (revents != 0 || c.more_) service(c, revents, t);
          if (c.fd_ >= 0 && t >= deadline(c)) {
            s_.timedOut_.fetch_add(1, std::memory_order_relaxed);
            close(c, CloseReason::TimedOut, 0);
          }
        } catch (const std::exception &e) {
          spdlog::error("{}: client dropped: {}", log_, e.what());
          close(c, CloseReason::HandlerFailed, 0);
        } catch (...) {
          spdlog::error("{}: client dropped: unknown exception", log_);
          close(c, CloseReason::HandlerFailed, 0);
        }
      }
      if (fds_[1].revents != 0) acceptAll(t);
    }
    for (SocketClient &c : clients_) close(c, CloseReason::Stopped, 0);
  }

private:
  // Held replies at the limit: the client is not read nor answered until it takes some.
  [[nodiscard]] bool backedUp(const SocketClient &c) const {
    return c.heldBytes() > 0 && c.heldBytes() >= limits_.maxHeldOutputBytes;
  }

  [[nodiscard]] short events(const SocketClient &c) const {
    short e = 0;
    if (c.heldBytes() > 0) e |= POLLOUT;
    if (!c.peerDone_ && !backedUp(c) && c.inLen_ < c.in_.size()) e |= POLLIN;
    return e;
  }

  [[nodiscard]] Clock::time_point deadline(const SocketClient &c) const {
    if (c.inLen_ > 0 && limits_.requestTimeout.count() > 0) return std::min(c.idleDeadline_, c.requestDeadline_);
    return c.idleDeadline_;
  }

  [[nodiscard]] int pollTimeoutMs(Clock::time_point now, bool accepting) const {
    std::optional<Clock::time_point> next;
    if (!accepting) next = acceptPausedUntil_;
    for (const SocketClient &c : clients_) {
      if (c.fd_ < 0) continue;
      if (c.more_) return 0;
      if (const auto d = deadline(c); !next || d < *next) next = d;
    }
    if (!next) return -1;
    if (*next <= now) return 0;
    // Round up, so the deadline has passed when poll() returns.
    const auto ms = std::chrono::ceil<std::chrono::milliseconds>(*next - now).count();
    return static_cast<int>(std::min<int64_t>(ms, kMaxPollMs));
  }

  // Held replies out first, then: answer what is buffered, read more, until the round's budgets are used,
  // the client stops taking its replies, or nothing more is there.
  void service(SocketClient &c, short revents, Clock::time_point now) {
    if (revents & POLLNVAL) {
      close(c, CloseReason::ReadFailed, EBADF);
      return;
    }
    c.more_ = false;
    if (c.heldBytes() > 0 && !flush(c)) return;
    size_t requests = 0, readBytes = 0;
    while (true) {
      answer(c, now, requests);
      if (c.fd_ < 0) return;
      if (c.closeRequested_) {
        close(c, CloseReason::Protocol, 0);
        return;
      }
      if (requests >= limits_.maxRequestsPerRound) {
        c.more_ = c.inLen_ > 0; // the rest next round (poll() does not wait meanwhile)
        break;
      }
      if (backedUp(c) || c.peerDone_ || readBytes >= limits_.maxReadBytesPerRound || c.inLen_ == c.in_.size()) break;
      const size_t room = std::min(c.in_.size() - c.inLen_, limits_.maxReadBytesPerRound - readBytes);
      const ssize_t n = ::recv(c.fd_, c.in_.data() + c.inLen_, room, MSG_DONTWAIT);
      if (n > 0) {
        if (c.inLen_ == 0) c.requestDeadline_ = now + limits_.requestTimeout;
        c.inLen_ += static_cast<size_t>(n);
        readBytes += static_cast<size_t>(n);
      } else if (n == 0) {
        c.peerDone_ = true; // answer what it sent completely (done above), then close
      } else if (errno == EINTR) {
        continue;
      } else if (errno == EAGAIN || errno == EWOULDBLOCK) {
        break;
      } else {
        close(c, CloseReason::ReadFailed, errno);
        return;
      }
    }
    if (c.peerDone_ && c.heldBytes() == 0) close(c, CloseReason::PeerClosed, 0);
  }

  // Hands the buffered bytes to the handler frame by frame; sends each reply as it is made.
  void answer(SocketClient &c, Clock::time_point now, size_t &requests) {
    size_t begin = 0;
    while (begin < c.inLen_ && requests < limits_.maxRequestsPerRound && !backedUp(c)) {
      const Consumed k = s_.handler_.onData(c, {c.in_.data() + begin, c.inLen_ - begin});
      begin += std::min(k.bytes, c.inLen_ - begin);
      if (k.request) {
        ++requests;
        c.idleDeadline_ = now + limits_.idleTimeout;
        c.requestDeadline_ = now + limits_.requestTimeout; // for whatever follows it in the buffer
      }
      if (c.heldBytes() > 0 && !flush(c)) return;
      if (c.closeRequested_ || k.bytes == 0) break;
    }
    if (begin == 0) return;
    std::memmove(c.in_.data(), c.in_.data() + begin, c.inLen_ - begin);
    c.inLen_ -= begin;
  }

  // Sends held replies until the socket takes no more. False when that closed the client.
  bool flush(SocketClient &c) {
    size_t sent = 0;
    while (c.heldBytes() > 0) {
      const ssize_t n = ::send(c.fd_, c.out_.data() + c.outSent_, c.heldBytes(), MSG_DONTWAIT | MSG_NOSIGNAL);
      if (n > 0) {
        c.outSent_ += static_cast<size_t>(n);
        sent += static_cast<size_t>(n);
        continue;
      }
      const int err = n < 0 ? errno : 0;
      if (err == EINTR) continue;
      const bool full = err == EAGAIN || err == EWOULDBLOCK;
      if (full && limits_.maxHeldOutputBytes > 0) { // keep the rest; the client is polled for writing
        c.out_.erase(c.out_.begin(), c.out_.begin() + static_cast<std::ptrdiff_t>(c.outSent_));
        c.outSent_ = 0;
        return true;
      }
      // Nothing may be held, or the client is gone (EPIPE, ECONNRESET). A reply partly taken: error 0.
      close(c, CloseReason::SendFailed, full && sent > 0 ? 0 : err);
      return false;
    }
    c.out_.clear();
    c.outSent_ = 0;
    return true;
  }

  void close(SocketClient &c, CloseReason why, int error) {
    if (c.fd_ < 0) return;
    // onClose may send a last word (the reason, to a person at a terminal) when nothing else is waiting.
    const bool lastWord =
        c.heldBytes() == 0 && !c.peerDone_ && why != CloseReason::SendFailed && why != CloseReason::ReadFailed;
    c.out_.clear();
    c.outSent_ = 0;
    try {
      s_.handler_.onClose(c, why, error);
    } catch (const std::exception &e) {
      spdlog::error("{}: closing {}: {}", log_, c.peer_.name, e.what());
    } catch (...) {
      spdlog::error("{}: closing {}: unknown exception", log_, c.peer_.name);
    }
    if (lastWord && !c.out_.empty()) (void)::send(c.fd_, c.out_.data(), c.out_.size(), MSG_DONTWAIT | MSG_NOSIGNAL);
    closeFd(c.fd_);
    c.fd_ = -1;
    c.inLen_ = 0;
    c.out_.clear();
    c.outSent_ = 0;
    c.peerDone_ = c.more_ = c.closeRequested_ = false;
    s_.connected_.fetch_sub(1, std::memory_order_relaxed);
  }

  void closeFd(int fd) const {
    if (s_.options_.drainOnClose) {
      uint8_t buf[kDrainBytes];
      for (int k = 0; k < kDrainReads; ++k)
        if (::recv(fd, buf, sizeof buf, MSG_DONTWAIT) <= 0) break;
    }
    ::close(fd);
  }

  void acceptAll(Clock::time_point now) {
    for (int k = 0; k < limits_.maxAcceptsPerRound; ++k) {
      sockaddr_storage addr{};
      socklen_t addrLen = sizeof addr;
      const int fd =
          ::accept4(s_.listenFd_, reinterpret_cast<sockaddr *>(&addr), &addrLen, SOCK_NONBLOCK | SOCK_CLOEXEC);
      if (fd < 0) {
        if (errno == EINTR || errno == ECONNABORTED) continue;
        if (errno == EAGAIN || errno == EWOULDBLOCK) return;
        spdlog::warn("{}: accept: {}; not accepting for {} ms", log_, errnoText(errno), limits_.acceptBackoff.count());
        acceptPausedUntil_ = now + limits_.acceptBackoff;
        return;
      }
      admit(fd, peerOf(addr), now);
    }
  }

  void admit(int fd, const SocketPeer &peer, Clock::time_point now) {
    SocketClient *slot = nullptr;
    try {
      if (!s_.handler_.onAccept(peer)) {
        closeFd(fd);
        return;
      }
      const auto free = std::find_if(clients_.begin(), clients_.end(), [](const SocketClient &c) { return c.fd_ < 0; });
      if (free == clients_.end()) {
        s_.refused_.fetch_add(1, std::memory_order_relaxed);
        const std::string goodbye = s_.handler_.onRefused(peer);
        if (!goodbye.empty()) (void)::send(fd, goodbye.data(), goodbye.size(), MSG_DONTWAIT | MSG_NOSIGNAL);
        closeFd(fd);
        return;
      }
      slot = &*free;
      if (slot->in_.size() != limits_.maxInputBytes) slot->in_.assign(limits_.maxInputBytes, 0);
      slot->out_.reserve(limits_.outputReserveBytes);
    } catch (const std::exception &e) {
      spdlog::error("{}: accepting {}: {}", log_, peer.name, e.what());
      closeFd(fd);
      return;
    }
    if (peer.inet) { // replies are single small segments: send them now
      const int one = 1;
      (void)::setsockopt(fd, IPPROTO_TCP, TCP_NODELAY, &one, sizeof one);
    }
    slot->fd_ = fd;
    slot->peer_ = peer;
    slot->idleDeadline_ = now + limits_.idleTimeout;
    s_.accepted_.fetch_add(1, std::memory_order_relaxed);
    s_.connected_.fetch_add(1, std::memory_order_relaxed);
  }

  SocketServer &s_;
  const SocketServerLimits &limits_;
  const std::string &log_;
  std::vector<SocketClient> clients_; // maxClients slots; fd_ < 0: free
  std::vector<pollfd> fds_;           // wake, listen, then one per client in polled_
  std::vector<SocketClient *> polled_;
  Clock::time_point acceptPausedUntil_{};
};

SocketServer::SocketServer(SocketHandler &handler, SocketServerOptions options)
    : handler_(handler), options_(std::move(options)) {}

SocketServer::~SocketServer() { stop(); }

void SocketServer::start(int listenFd) {
  if (running()) {
    ::close(listenFd);
    throw std::logic_error(options_.logName + ": start() while running");
  }
  listenFd_ = listenFd;
  auto fail = [this](const char *what, int err) {
    if (listenFd_ >= 0) ::close(listenFd_);
    if (wakeFd_ >= 0) ::close(wakeFd_);
    listenFd_ = wakeFd_ = -1;
    loop_.reset();
    return std::system_error(err, std::generic_category(), what);
  };
  // Non-blocking: poll() may report a connection that is gone before accept() takes it.
  if (::fcntl(listenFd_, F_SETFL, ::fcntl(listenFd_, F_GETFL) | O_NONBLOCK) != 0) throw fail("fcntl", errno);
  wakeFd_ = ::eventfd(0, EFD_NONBLOCK | EFD_CLOEXEC);
  if (wakeFd_ < 0) throw fail("eventfd", errno);

  accepted_ = refused_ = timedOut_ = connected_ = 0;
  try {
    loop_ = std::make_unique<Loop>(*this);
    thread_ = std::thread([this] {
      pthread_setname_np(pthread_self(), options_.threadName.c_str()); // shown by top -H, ps -L
      loop_->run();
    });
  } catch (const std::system_error &e) {
    throw fail("thread", e.code().value());
  } catch (const std::bad_alloc &) {
    throw fail("allocating the client table", ENOMEM);
  }
}

void SocketServer::stop() {
  if (thread_.joinable()) {
    const uint64_t one = 1;
    while (::write(wakeFd_, &one, sizeof one) < 0 && errno == EINTR) {}
    thread_.join();
  }
  loop_.reset();
  if (listenFd_ >= 0) {
    ::close(listenFd_);
    listenFd_ = -1;
  }
  if (wakeFd_ >= 0) {
    ::close(wakeFd_);
    wakeFd_ = -1;
  }
}

SocketServerStats SocketServer::stats() const {
  SocketServerStats s;
  s.accepted = accepted_.load(std::memory_order_relaxed);
  s.refused = refused_.load(std::memory_order_relaxed);
  s.timedOut = timedOut_.load(std::memory_order_relaxed);
  s.connected = connected_.load(std::memory_order_relaxed);
  return s;
}

} // namespace ici::net
