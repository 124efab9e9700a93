#include "daemon/control/control_server.h"

#include <pthread.h>
#include <fcntl.h>
#include <poll.h>
#include <sys/eventfd.h>
#include <sys/socket.h>
#include <sys/stat.h>
#include <sys/un.h>
#include <unistd.h>

#include <algorithm>
#include <cerrno>
#include <charconv>
#include <cstring>
#include <system_error>
#include <vector>

#include <spdlog/spdlog.h>

#include "daemon/control/json.h"

namespace ici {
namespace {

using Clock = std::chrono::steady_clock;

constexpr std::string_view kExpected =
    "expected start [PART_ID] [recipe=R] | stop | abort | reset | status | health";
// A client that does not read its replies stops being read once this much is waiting for it, so a
// stream of pipelined requests cannot grow the server's memory.
constexpr size_t kMaxPendingReplyBytes = 64 * 1024;
// Read at most this much from one client per poll round, so one busy client cannot starve the others.
constexpr size_t kMaxReadPerRoundBytes = 16 * 1024;
constexpr size_t kMaxEchoBytes = 40; // of a client's word quoted back in an error
constexpr int kMaxAcceptsPerRound = 64;
constexpr int64_t kMaxPollMs = 3'600'000;
// Out of file descriptors: the listening socket stays readable, so stop polling it for a while
// instead of spinning on accept().
constexpr auto kAcceptBackoff = std::chrono::milliseconds(100);

std::string errnoText(int err) { return std::error_code(err, std::generic_category()).message(); }

std::string errorReply(std::string_view message) {
  return json::ObjectBuilder().add("ok", false).add("error", message).str();
}

std::string quoteWord(std::string_view word) {
  if (word.size() <= kMaxEchoBytes) return fmt::format("'{}'", word);
  return fmt::format("'{}...'", word.substr(0, kMaxEchoBytes));
}

// {"ok":true, <members of object>}; nothing when object is not a valid JSON object or has its own "ok".
std::optional<std::string> okWithMembers(std::string object) {
  // A raw line break can only be whitespace between tokens (inside a JSON string it must be escaped),
  // so turning it into a space keeps the JSON and the one-line framing.
  std::replace_if(object.begin(), object.end(), [](char c) { return c == '\n' || c == '\r'; }, ' ');
  json::ObjectReader reader(object);
  bool any = false;
  while (auto m = reader.next()) {
    if (m->key == "ok") return std::nullopt;
    any = true;
  }
  if (!reader.ok()) return std::nullopt;
  if (!any) return std::string(R"({"ok":true})");
  const size_t open = object.find('{');
  return R"({"ok":true,)" + object.substr(open + 1, object.find_last_of('}') - open - 1) + "}";
}

std::string commandReply(std::string_view command, const CommandResult &result) {
  if (result.ok) return R"({"ok":true})";
  return errorReply(fmt::format("{}: {}", command, result.error.empty() ? "rejected" : result.error));
}

} // namespace

std::string answerRequest(ControlHandler &handler, std::string_view line, bool *badRequest) {
  if (badRequest) *badRequest = false;
  auto bad = [&](const std::string &message) {
    if (badRequest) *badRequest = true;
    return errorReply(message);
  };
  if (!line.empty() && line.back() == '\r') line.remove_suffix(1);
  for (size_t i = 0; i < line.size(); ++i) {
    const auto c = static_cast<unsigned char>(line[i]);
    if (c != '\t' && (c < 0x20 || c >= 0x7f))
      return bad(fmt::format("request is not text: byte 0x{:02x} at offset {}; {}", c, i, kExpected));
  }
  std::vector<std::string_view> words;
  for (size_t i = 0; i < line.size();) {
    if (line[i] == ' ' || line[i] == '\t') {
      ++i;
      continue;
    }
    const size_t end = std::min(line.find_first_of(" \t", i), line.size());
    words.push_back(line.substr(i, end - i));
    i = end;
  }
  if (words.empty()) return bad(fmt::format("empty request; {}", kExpected));

  const std::string_view command = words[0];
  const bool known = command == "start" || command == "stop" || command == "abort" || command == "reset" ||
                     command == "status" || command == "health";
  if (!known) return bad(fmt::format("unknown command {}; {}", quoteWord(command), kExpected));
  if (command != "start" && words.size() > 1)
    return bad(fmt::format("{}: takes no argument (got {})", command, quoteWord(words[1])));

  try {
    if (command == "start") {
      std::optional<uint32_t> partId;
      std::optional<uint16_t> recipe;
      constexpr std::string_view kRecipe = "recipe=";
      for (size_t k = 1; k < words.size(); ++k) {
        const std::string_view w = words[k];
        if (w.substr(0, kRecipe.size()) == kRecipe) {
          const std::string_view r = w.substr(kRecipe.size());
          uint16_t v = 0;
          const auto res = std::from_chars(r.data(), r.data() + r.size(), v, 10);
          if (recipe || r.empty() || res.ec != std::errc() || res.ptr != r.data() + r.size())
            return bad(fmt::format("start: bad recipe {} (expected one recipe=R, R a decimal integer 0..65535)",
                                   quoteWord(w)));
          recipe = v;
          continue;
        }
        if (partId) return bad("start: too many arguments; expected start [PART_ID] [recipe=R]");
        uint32_t v = 0;
        const auto res = std::from_chars(w.data(), w.data() + w.size(), v, 10);
        if (res.ec != std::errc() || res.ptr != w.data() + w.size())
          return bad(fmt::format("start: bad part id {} (expected a decimal integer 0..4294967295)", quoteWord(w)));
        partId = v;
      }
      return commandReply(command, recipe ? handler.startWithRecipe(partId, *recipe) : handler.start(partId));
    }
    if (command == "stop") return commandReply(command, handler.stop());
    if (command == "abort") return commandReply(command, handler.abort());
    if (command == "reset") return commandReply(command, handler.reset());
    std::string object = command == "status" ? handler.statusJson() : handler.healthJson();
    if (auto reply = okWithMembers(std::move(object))) return *reply;
    spdlog::error("control: {}: the daemon's handler returned no valid JSON object (or one with \"ok\")", command);
    return errorReply(fmt::format("{}: internal error: the daemon produced invalid JSON", command));
  } catch (const std::exception &e) {
    spdlog::error("control: {}: {}", command, e.what());
    return errorReply(fmt::format("{}: internal error: {}", command, e.what()));
  } catch (...) {
    spdlog::error("control: {}: unknown exception", command);
    return errorReply(fmt::format("{}: internal error", command));
  }
}

struct ControlServer::Client {
  int fd = -1;
  std::string in;      // received bytes not yet answered
  std::string out;     // replies not yet sent, from outSent on
  size_t outSent = 0;
  bool discarding = false; // inside an over-long line: dropping bytes up to its '\n'
  bool closing = false;    // the client has finished sending: close once its replies are out
  Clock::time_point deadline;

  [[nodiscard]] size_t pendingBytes() const { return out.size() - outSent; }
};

// The server's thread: one poll() over the wake eventfd, the listening socket and every client.
// Owns the clients; touches the server only through its fds, options, handler and atomic counters.
class ControlServer::Loop {
public:
  explicit Loop(ControlServer &server) : s_(server) {
    clients_.reserve(s_.options_.maxClients);
    fds_.reserve(s_.options_.maxClients + 2);
  }

  void run() {
    while (true) {
      const auto now = Clock::now();
      const bool accepting = now >= acceptPausedUntil_;
      fds_.clear();
      fds_.push_back({s_.wakeFd_, POLLIN, 0});
      fds_.push_back({accepting ? s_.listenFd_ : -1, POLLIN, 0}); // a negative fd is skipped by poll()
      for (const Client &c : clients_) {
        short events = 0;
        if (c.pendingBytes() > 0) events |= POLLOUT;
        if (!c.closing && c.pendingBytes() < kMaxPendingReplyBytes) events |= POLLIN;
        fds_.push_back({c.fd, events, 0});
      }
      if (::poll(fds_.data(), fds_.size(), pollTimeoutMs(now, accepting)) < 0) {
        if (errno == EINTR) continue;
        spdlog::error("control: poll: {}", errnoText(errno));
        std::this_thread::sleep_for(kAcceptBackoff); // ENOMEM: wait for memory rather than spin
        continue;
      }
      if (fds_[0].revents != 0) break; // stop()

      // Clients before new connections: a slot freed by a client that left is free for one that came after.
      const auto t = Clock::now();
      for (size_t i = 0; i < clients_.size(); ++i) {
        Client &c = clients_[i];
        try {
          service(c, fds_[i + 2].revents, t);
          if (c.fd >= 0 && t >= c.deadline) expire(c);
        } catch (const std::exception &e) {
          spdlog::error("control: client dropped: {}", e.what());
          closeClient(c);
        }
      }
      std::erase_if(clients_, [](const Client &c) { return c.fd < 0; });
      if (fds_[1].revents != 0) acceptAll(t);
    }
    for (Client &c : clients_) closeClient(c);
    clients_.clear();
  }

private:
  int pollTimeoutMs(Clock::time_point now, bool accepting) const {
    std::optional<Clock::time_point> next;
    if (!accepting) next = acceptPausedUntil_;
    for (const Client &c : clients_)
      if (!next || c.deadline < *next) next = c.deadline;
    if (!next) return -1;
    if (*next <= now) return 0;
    // Round up, so the deadline has passed when poll() returns; cap, so a huge idle timeout fits an int.
    const auto ms = std::chrono::ceil<std::chrono::milliseconds>(*next - now).count();
    return static_cast<int>(std::min<int64_t>(ms, kMaxPollMs));
  }

  void service(Client &c, short revents, Clock::time_point now) {
    if (revents & POLLNVAL) {
      closeClient(c);
      return;
    }
    if (revents & (POLLIN | POLLHUP | POLLERR)) {
      readFrom(c);
      if (c.fd < 0) return;
      if (revents & (POLLHUP | POLLERR)) c.closing = true; // gone: answer what it sent completely, then close
    }
    // Until the replies back up (the client is slow to read) or no complete request is left.
    while (true) {
      answerLines(c, now);
      flush(c);
      if (c.fd < 0) return;
      if (c.pendingBytes() > 0 || c.in.find('\n') == std::string::npos) break;
    }
    if (c.closing && c.pendingBytes() == 0) closeClient(c);
  }

  void readFrom(Client &c) {
    char buf[4096];
    size_t total = 0;
    while (total < kMaxReadPerRoundBytes) {
      const ssize_t n = ::recv(c.fd, buf, sizeof buf, MSG_DONTWAIT);
      if (n > 0) {
        total += static_cast<size_t>(n);
        if (c.discarding) {
          const void *nl = std::memchr(buf, '\n', static_cast<size_t>(n));
          if (!nl) continue;
          c.discarding = false;
          const auto rest = static_cast<const char *>(nl) + 1;
          c.in.append(rest, static_cast<size_t>(buf + n - rest));
        } else {
          c.in.append(buf, static_cast<size_t>(n));
        }
        if (c.in.size() > 2 * ControlServer::kMaxRequestBytes && c.in.find('\n') == std::string::npos) break;
      } else if (n == 0) {
        c.closing = true;
        return;
      } else if (errno == EINTR) {
        continue;
      } else if (errno == EAGAIN || errno == EWOULDBLOCK) {
        return;
      } else {
        closeClient(c);
        return;
      }
    }
  }

  // Answers complete lines while the client takes its replies. A partial line stays in c.in; one that
  // can no longer become a valid request is answered now and the rest of it dropped as it arrives.
  void answerLines(Client &c, Clock::time_point now) {
    size_t begin = 0;
    while (c.pendingBytes() < kMaxPendingReplyBytes) {
      const size_t nl = c.in.find('\n', begin);
      const size_t lineEnd = nl == std::string::npos ? c.in.size() : nl;
      if (lineEnd - begin > ControlServer::kMaxRequestBytes) {
        const auto message = fmt::format("request longer than {} bytes; {}", ControlServer::kMaxRequestBytes, kExpected);
        reply(c, errorReply(message), now);
        s_.badRequests_.fetch_add(1, std::memory_order_relaxed);
        if (nl == std::string::npos) {
          c.discarding = true;
          begin = c.in.size();
          break;
        }
        begin = nl + 1;
        continue;
      }
      if (nl == std::string::npos) break;
      bool badRequest = false;
      reply(c, answerRequest(s_.handler_, std::string_view(c.in).substr(begin, nl - begin), &badRequest), now);
      if (badRequest) s_.badRequests_.fetch_add(1, std::memory_order_relaxed);
      begin = nl + 1;
    }
    c.in.erase(0, begin);
  }

  void reply(Client &c, const std::string &line, Clock::time_point now) {
    c.out += line;
    c.out += '\n';
    c.deadline = now + s_.options_.idleTimeout;
    s_.requests_.fetch_add(1, std::memory_order_relaxed);
  }

  void flush(Client &c) {
    while (c.fd >= 0 && c.pendingBytes() > 0) {
      const ssize_t n = ::send(c.fd, c.out.data() + c.outSent, c.pendingBytes(), MSG_DONTWAIT | MSG_NOSIGNAL);
      if (n > 0) {
        c.outSent += static_cast<size_t>(n);
      } else if (n < 0 && errno == EINTR) {
        continue;
      } else if (n < 0 && (errno == EAGAIN || errno == EWOULDBLOCK)) {
        return;
      } else {
        closeClient(c); // EPIPE, ECONNRESET: the client is gone
        return;
      }
    }
    c.out.clear();
    c.outSent = 0;
  }

  void expire(Client &c) {
    s_.clientsTimedOut_.fetch_add(1, std::memory_order_relaxed);
    if (!c.closing && c.pendingBytes() == 0) { // a best-effort word to a person typing into socat
      const std::string line =
          errorReply(fmt::format("no complete request for {} ms; closing", s_.options_.idleTimeout.count())) + "\n";
      (void)::send(c.fd, line.data(), line.size(), MSG_DONTWAIT | MSG_NOSIGNAL);
    }
    closeClient(c);
  }

  void acceptAll(Clock::time_point now) {
    for (int k = 0; k < kMaxAcceptsPerRound; ++k) {
      const int fd = ::accept4(s_.listenFd_, nullptr, nullptr, SOCK_NONBLOCK | SOCK_CLOEXEC);
      if (fd < 0) {
        if (errno == EINTR || errno == ECONNABORTED) continue;
        if (errno == EAGAIN || errno == EWOULDBLOCK) return;
        spdlog::warn("control: accept: {}; not accepting for {} ms", errnoText(errno), kAcceptBackoff.count());
        acceptPausedUntil_ = now + kAcceptBackoff;
        return;
      }
      if (clients_.size() >= s_.options_.maxClients) {
        refuse(fd);
        continue;
      }
      Client &c = clients_.emplace_back();
      c.fd = fd;
      c.deadline = now + s_.options_.idleTimeout;
      s_.clientsAccepted_.fetch_add(1, std::memory_order_relaxed);
    }
  }

  void refuse(int fd) {
    s_.clientsRefused_.fetch_add(1, std::memory_order_relaxed);
    spdlog::warn("control: refusing a client: {} already connected", s_.options_.maxClients);
    const std::string line =
        errorReply(fmt::format("too many control clients ({} connected); try again later", s_.options_.maxClients)) +
        "\n";
    (void)::send(fd, line.data(), line.size(), MSG_DONTWAIT | MSG_NOSIGNAL);
    closeDraining(fd);
  }

  void closeClient(Client &c) {
    if (c.fd < 0) return;
    closeDraining(c.fd);
    c.fd = -1;
  }

  // Closing a unix socket with unread bytes makes the peer's next read fail with ECONNRESET instead of
  // EOF; reading what is there first lets a client that spoke too early still see a clean end.
  static void closeDraining(int fd) {
    char buf[1024];
    for (int k = 0; k < 4 && ::recv(fd, buf, sizeof buf, MSG_DONTWAIT) > 0; ++k) {
    }
    ::close(fd);
  }

  ControlServer &s_;
  std::vector<Client> clients_;
  std::vector<pollfd> fds_;
  Clock::time_point acceptPausedUntil_{};
};

ControlServer::ControlServer(ControlHandler &handler, ControlServerOptions options)
    : handler_(handler), options_(std::move(options)) {}

ControlServer::~ControlServer() { stop(); }

void ControlServer::start() {
  if (running()) return;
  const std::string path = options_.socketPath.string();
  if (path.empty()) throw ControlError("control socket: no path given (config key control.socket)");
  sockaddr_un addr{};
  addr.sun_family = AF_UNIX;
  if (path.size() >= sizeof addr.sun_path)
    throw ControlError(fmt::format("control socket {}: path too long ({} bytes, at most {})", path, path.size(),
                                   sizeof addr.sun_path - 1));
  std::memcpy(addr.sun_path, path.data(), path.size());

  std::filesystem::path dir = options_.socketPath.parent_path();
  if (dir.empty()) dir = ".";
  struct stat st {};
  if (::stat(dir.c_str(), &st) != 0)
    throw ControlError(fmt::format("control socket {}: directory {} {}", path, dir.string(),
                                   errno == ENOENT ? "does not exist" : "is not accessible: " + errnoText(errno)));
  if (!S_ISDIR(st.st_mode))
    throw ControlError(fmt::format("control socket {}: {} is not a directory", path, dir.string()));

  if (::lstat(path.c_str(), &st) == 0) {
    if (!S_ISSOCK(st.st_mode))
      throw ControlError(fmt::format("control socket {}: exists and is not a socket (remove it or set another "
                                     "control.socket)",
                                     path));
    // A socket file outlives the daemon that died without removing it; it is stale when nobody accepts on it.
    const int probe = ::socket(AF_UNIX, SOCK_STREAM | SOCK_NONBLOCK | SOCK_CLOEXEC, 0);
    if (probe < 0) throw ControlError(fmt::format("control socket {}: socket: {}", path, errnoText(errno)));
    const int rc = ::connect(probe, reinterpret_cast<const sockaddr *>(&addr), sizeof addr);
    const int err = errno;
    ::close(probe);
    if (rc == 0 || err == EAGAIN) // EAGAIN: its backlog is full, so someone listens
      throw ControlError(fmt::format("control socket {} is in use by another icid", path));
    if (err != ECONNREFUSED)
      throw ControlError(fmt::format("control socket {}: cannot tell whether it is in use (connect: {})", path,
                                     errnoText(err)));
    if (::unlink(path.c_str()) != 0 && errno != ENOENT)
      throw ControlError(fmt::format("control socket {}: cannot remove the stale socket: {}", path, errnoText(errno)));
    spdlog::info("control: replaced the stale socket {}", path);
  }

  auto fail = [&](const std::string &what, int err, bool bound) -> ControlError {
    if (bound) ::unlink(path.c_str());
    if (listenFd_ >= 0) ::close(listenFd_);
    if (wakeFd_ >= 0) ::close(wakeFd_);
    listenFd_ = wakeFd_ = -1;
    return ControlError(fmt::format("control socket {}: {}: {}", path, what, errnoText(err)));
  };
  listenFd_ = ::socket(AF_UNIX, SOCK_STREAM | SOCK_NONBLOCK | SOCK_CLOEXEC, 0);
  if (listenFd_ < 0) throw fail("socket", errno, false);
  if (::bind(listenFd_, reinterpret_cast<const sockaddr *>(&addr), sizeof addr) != 0) {
    if (errno == EADDRINUSE) { // another icid created it since the check above
      fail("bind", errno, false);
      throw ControlError(fmt::format("control socket {} is in use by another icid", path));
    }
    throw fail("bind", errno, false);
  }
  // bind() creates the file with the process umask applied; set the mode we promise explicitly.
  if (::chmod(path.c_str(), options_.socketMode) != 0) throw fail("chmod", errno, true);
  if (::stat(path.c_str(), &st) != 0) throw fail("stat", errno, true);
  socketDev_ = st.st_dev;
  socketIno_ = st.st_ino;
  if (::listen(listenFd_, SOMAXCONN) != 0) throw fail("listen", errno, true);
  wakeFd_ = ::eventfd(0, EFD_NONBLOCK | EFD_CLOEXEC);
  if (wakeFd_ < 0) throw fail("eventfd", errno, true);

  clientsAccepted_ = clientsRefused_ = clientsTimedOut_ = requests_ = badRequests_ = 0;
  thread_ = std::thread([this] {
    pthread_setname_np(pthread_self(), "ici-control"); // shown by top -H, ps -L
    Loop(*this).run();
  });
  spdlog::info("control: listening on {}", path);
}

void ControlServer::stop() {
  if (thread_.joinable()) {
    const uint64_t one = 1;
    while (::write(wakeFd_, &one, sizeof one) < 0 && errno == EINTR) {
    }
    thread_.join();
  }
  if (listenFd_ >= 0) {
    removeSocketFile();
    ::close(listenFd_);
    listenFd_ = -1;
  }
  if (wakeFd_ >= 0) {
    ::close(wakeFd_);
    wakeFd_ = -1;
  }
}

void ControlServer::removeSocketFile() {
  // Only the file this server created: if someone replaced it meanwhile, it is theirs.
  struct stat st {};
  if (::lstat(options_.socketPath.c_str(), &st) == 0 && st.st_dev == socketDev_ && st.st_ino == socketIno_)
    ::unlink(options_.socketPath.c_str());
}

ControlServerStats ControlServer::stats() const {
  ControlServerStats s;
  s.clientsAccepted = clientsAccepted_.load(std::memory_order_relaxed);
  s.clientsRefused = clientsRefused_.load(std::memory_order_relaxed);
  s.clientsTimedOut = clientsTimedOut_.load(std::memory_order_relaxed);
  s.requests = requests_.load(std::memory_order_relaxed);
  s.badRequests = badRequests_.load(std::memory_order_relaxed);
  return s;
}

} // namespace ici
