#include "daemon/control/control_server.h"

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
#include "drivers/net/socket_server.h"

namespace ici {
namespace {

constexpr std::string_view kExpected = "expected start [PART_ID] [recipe=R] | stop | abort | reset | status | health";
constexpr size_t kMaxEchoBytes = 40; // of a client's word quoted back in an error

net::SocketServerOptions socketOptions(const ControlServerOptions &o) {
  net::SocketServerOptions s;
  s.logName = "control";
  s.threadName = "ici-control";
  s.drainOnClose = true; // a client that spoke too early still sees its replies and a clean end
  net::SocketServerLimits &l = s.limits;
  l.maxClients = o.maxClients;
  l.idleTimeout = o.idleTimeout; // a partial line has no timeout of its own
  // One busy client cannot starve the others; a read fits beside a partial line of kMaxRequestBytes.
  l.maxReadBytesPerRound = 16 * 1024;
  l.maxInputBytes = 16 * 1024;
  // A client that does not read its replies stops being read once this much is waiting for it, so a
  // stream of pipelined requests cannot grow the server's memory.
  l.maxHeldOutputBytes = 64 * 1024;
  return s;
}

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

// The line protocol on the socket server: each client's bytes cut into lines, each line answered with
// answerRequest(). Runs on the socket server's thread.
class ControlServer::Protocol : public net::SocketHandler {
public:
  explicit Protocol(ControlServer &server) : s_(server), discarding_(server.options_.maxClients, false) {}

  bool onAccept(const net::SocketPeer &) override { return true; }

  std::string onRefused(const net::SocketPeer &) override {
    spdlog::warn("control: refusing a client: {} already connected", s_.options_.maxClients);
    return errorReply(fmt::format("too many control clients ({} connected); try again later", s_.options_.maxClients)) +
           "\n";
  }

  // One line, or what can be dropped of one. A partial line stays buffered; one that can no longer become
  // a valid request is answered now and the rest of it dropped as it arrives.
  net::Consumed onData(net::SocketClient &c, std::span<const uint8_t> input) override {
    const std::string_view in(reinterpret_cast<const char *>(input.data()), input.size());
    const size_t nl = in.find('\n');
    if (discarding_[c.slot()]) {
      if (nl == std::string_view::npos) return {in.size(), false};
      discarding_[c.slot()] = false;
      return {nl + 1, false};
    }
    const size_t lineEnd = nl == std::string_view::npos ? in.size() : nl;
    if (lineEnd > ControlServer::kMaxRequestBytes) {
      reply(c, errorReply(fmt::format("request longer than {} bytes; {}", ControlServer::kMaxRequestBytes, kExpected)));
      s_.badRequests_.fetch_add(1, std::memory_order_relaxed);
      if (nl == std::string_view::npos) {
        discarding_[c.slot()] = true;
        return {in.size(), true};
      }
      return {nl + 1, true};
    }
    if (nl == std::string_view::npos) return {};
    bool badRequest = false;
    reply(c, answerRequest(s_.handler_, in.substr(0, nl), &badRequest));
    if (badRequest) s_.badRequests_.fetch_add(1, std::memory_order_relaxed);
    return {nl + 1, true};
  }

  void onClose(net::SocketClient &c, net::CloseReason why, int) override {
    discarding_[c.slot()] = false;
    if (why == net::CloseReason::TimedOut) // a best-effort word to a person typing into socat
      c.send(errorReply(fmt::format("no complete request for {} ms; closing", s_.options_.idleTimeout.count())) + "\n");
  }

private:
  void reply(net::SocketClient &c, const std::string &line) {
    c.send(line);
    c.send("\n");
    s_.requests_.fetch_add(1, std::memory_order_relaxed);
  }

  ControlServer &s_;
  std::vector<bool> discarding_; // per client slot: inside an over-long line, dropping bytes up to its '\n'
};

ControlServer::ControlServer(ControlHandler &handler, ControlServerOptions options)
    : handler_(handler), options_(std::move(options)), protocol_(std::make_unique<Protocol>(*this)),
      sockets_(std::make_unique<net::SocketServer>(*protocol_, socketOptions(options_))) {}

ControlServer::~ControlServer() { stop(); }

bool ControlServer::running() const { return sockets_->running(); }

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

  int listenFd = -1;
  auto fail = [&](const std::string &what, int err, bool bound) -> ControlError {
    if (bound) ::unlink(path.c_str());
    if (listenFd >= 0) ::close(listenFd);
    return ControlError(fmt::format("control socket {}: {}: {}", path, what, errnoText(err)));
  };
  listenFd = ::socket(AF_UNIX, SOCK_STREAM | SOCK_NONBLOCK | SOCK_CLOEXEC, 0);
  if (listenFd < 0) throw fail("socket", errno, false);
  if (::bind(listenFd, reinterpret_cast<const sockaddr *>(&addr), sizeof addr) != 0) {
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
  if (::listen(listenFd, SOMAXCONN) != 0) throw fail("listen", errno, true);

  requests_ = badRequests_ = 0;
  try {
    sockets_->start(listenFd); // owns listenFd from here on, also when it throws
  } catch (const std::system_error &e) {
    ::unlink(path.c_str());
    throw ControlError(fmt::format("control socket {}: {}", path, e.what()));
  }
  listening_ = true;
  spdlog::info("control: listening on {}", path);
}

void ControlServer::stop() {
  sockets_->stop();
  if (std::exchange(listening_, false)) removeSocketFile();
}

void ControlServer::removeSocketFile() {
  // Only the file this server created: if someone replaced it meanwhile, it is theirs.
  struct stat st {};
  if (::lstat(options_.socketPath.c_str(), &st) == 0 && st.st_dev == socketDev_ && st.st_ino == socketIno_)
    ::unlink(options_.socketPath.c_str());
}

ControlServerStats ControlServer::stats() const {
  ControlServerStats s;
  const net::SocketServerStats n = sockets_->stats();
  s.clientsAccepted = n.accepted;
  s.clientsRefused = n.refused;
  s.clientsTimedOut = n.timedOut;
  s.requests = requests_.load(std::memory_order_relaxed);
  s.badRequests = badRequests_.load(std::memory_order_relaxed);
  return s;
}

} // namespace ici
