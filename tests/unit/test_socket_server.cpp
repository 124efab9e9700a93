// The socket server skeleton (drivers/net/socket_server.h) with a tiny line protocol, over real Unix and
// loopback TCP sockets: deadlines, the client limit, the per-round budgets, held output, stop(), accept
// back-off when out of descriptors. ctest runs inside `unshare --net` (scripts/test.sh).

#include <arpa/inet.h>
#include <fcntl.h>
#include <netinet/in.h>
#include <poll.h>
#include <sys/resource.h>
#include <sys/socket.h>
#include <sys/un.h>
#include <unistd.h>

#include <algorithm>
#include <atomic>
#include <chrono>
#include <cstring>
#include <memory>
#include <mutex>
#include <optional>
#include <sstream>
#include <stdexcept>
#include <string>
#include <thread>
#include <vector>

#include <gtest/gtest.h>
#include <spdlog/sinks/ostream_sink.h>
#include <spdlog/spdlog.h>

#include "drivers/net/socket_server.h"
#include "tests/support/alloc_counter.h"
#include "tests/unit/temp_dir.h"

namespace ici::net {
namespace {

using namespace std::chrono_literals;
using Clock = std::chrono::steady_clock;

// A bound on waiting for something that must happen; reaching it fails the test (not a timing assertion).
constexpr auto kPatience = 10s;
constexpr size_t kBigReplyBytes = 32 * 1024;

template <class Pred> bool eventually(Pred pred, std::chrono::milliseconds timeout = kPatience) {
  const auto end = Clock::now() + timeout;
  while (!pred()) {
    if (Clock::now() > end) return false;
    std::this_thread::sleep_for(2ms);
  }
  return true;
}

// One request a line. "#..." is consumed without a reply; "big" is answered with kBigReplyBytes of 'x';
// "close" makes the handler close the client; "throw" makes it throw; any other line is echoed.
// Records every line and every close. Thread-safe: called on the server's thread, read on the test's.
class LineHandler : public SocketHandler {
public:
  struct Line {
    size_t slot;
    std::string text;
  };
  struct Close {
    CloseReason why;
    size_t bufferedBytes;
  };

  bool onAccept(const SocketPeer &peer) override {
    std::lock_guard lock(mutex_);
    peers_.emplace_back(peer.name);
    return admit_;
  }
  std::string onRefused(const SocketPeer &) override { return "full\n"; }
  Consumed onData(SocketClient &client, std::span<const uint8_t> input) override {
    const std::string_view in(reinterpret_cast<const char *>(input.data()), input.size());
    const size_t nl = in.find('\n');
    if (nl == std::string_view::npos) return {};
    const std::string_view line = in.substr(0, nl);
    {
      std::lock_guard lock(mutex_);
      lines_.push_back({client.slot(), std::string(line)});
    }
    if (line == "close") {
      client.send("bye\n");
      client.close();
    } else if (line == "throw") {
      throw std::runtime_error("asked to throw");
    } else if (line == "big") {
      client.send(std::string(kBigReplyBytes, 'x'));
    } else if (line.empty() || line[0] != '#') {
      client.send(line);
      client.send("\n");
    }
    return {nl + 1, true};
  }
  void onClose(SocketClient &client, CloseReason why, int) override {
    std::lock_guard lock(mutex_);
    closes_.push_back({why, client.bufferedBytes()});
  }

  void setAdmit(bool admit) {
    std::lock_guard lock(mutex_);
    admit_ = admit;
  }
  std::vector<Line> lines() const {
    std::lock_guard lock(mutex_);
    return lines_;
  }
  size_t lineCount() const {
    std::lock_guard lock(mutex_);
    return lines_.size();
  }
  std::vector<Close> closes() const {
    std::lock_guard lock(mutex_);
    return closes_;
  }
  std::vector<std::string> peers() const {
    std::lock_guard lock(mutex_);
    return peers_;
  }

private:
  mutable std::mutex mutex_;
  bool admit_ = true;
  std::vector<Line> lines_;
  std::vector<Close> closes_;
  std::vector<std::string> peers_;
};

// A client socket: connect, raw bytes out, lines in.
class Conn {
public:
  explicit Conn(int fd) : fd_(fd) {}
  ~Conn() { close(); }
  Conn(const Conn &) = delete;
  Conn &operator=(const Conn &) = delete;

  static std::unique_ptr<Conn> toPath(const std::filesystem::path &path) {
    const int fd = ::socket(AF_UNIX, SOCK_STREAM | SOCK_CLOEXEC, 0);
    sockaddr_un addr{};
    addr.sun_family = AF_UNIX;
    std::strncpy(addr.sun_path, path.c_str(), sizeof addr.sun_path - 1);
    if (fd < 0 || ::connect(fd, reinterpret_cast<const sockaddr *>(&addr), sizeof addr) != 0)
      throw std::runtime_error("connect " + path.string() + ": " + std::strerror(errno));
    return std::make_unique<Conn>(fd);
  }
  static std::unique_ptr<Conn> toPort(int port) {
    const int fd = ::socket(AF_INET, SOCK_STREAM | SOCK_CLOEXEC, 0);
    sockaddr_in addr{};
    addr.sin_family = AF_INET;
    addr.sin_port = htons(static_cast<uint16_t>(port));
    addr.sin_addr.s_addr = htonl(INADDR_LOOPBACK);
    if (fd < 0 || ::connect(fd, reinterpret_cast<const sockaddr *>(&addr), sizeof addr) != 0)
      throw std::runtime_error(std::string("connect 127.0.0.1: ") + std::strerror(errno));
    return std::make_unique<Conn>(fd);
  }

  [[nodiscard]] int fd() const { return fd_; }
  void send(std::string_view bytes) {
    for (size_t sent = 0; sent < bytes.size();) {
      const ssize_t n = ::send(fd_, bytes.data() + sent, bytes.size() - sent, MSG_NOSIGNAL);
      if (n <= 0) throw std::runtime_error(std::string("send: ") + std::strerror(errno));
      sent += static_cast<size_t>(n);
    }
  }
  // The next line; nothing at the end of the stream or when none comes within kPatience.
  std::optional<std::string> readLine() {
    const auto deadline = Clock::now() + kPatience;
    while (true) {
      if (const size_t nl = buf_.find('\n'); nl != std::string::npos) {
        std::string line = buf_.substr(0, nl);
        buf_.erase(0, nl + 1);
        return line;
      }
      if (!fill(deadline)) return std::nullopt;
    }
  }
  // Exactly n bytes, or fewer when the stream ends or kPatience passes.
  std::string read(size_t n) {
    const auto deadline = Clock::now() + kPatience;
    while (buf_.size() < n && fill(deadline)) {}
    std::string out = buf_.substr(0, n);
    buf_.erase(0, out.size());
    return out;
  }
  std::string request(std::string_view line) {
    send(std::string(line) + "\n");
    return readLine().value_or("<no reply>");
  }
  // True when the server closed the connection (after whatever was still in flight), within kPatience.
  bool closedByServer() {
    while (readLine()) {}
    return eof_;
  }
  void close() {
    if (fd_ >= 0) ::close(fd_);
    fd_ = -1;
  }

private:
  bool fill(Clock::time_point deadline) {
    const auto left = std::chrono::ceil<std::chrono::milliseconds>(deadline - Clock::now());
    pollfd p{fd_, POLLIN, 0};
    if (left.count() <= 0 || ::poll(&p, 1, static_cast<int>(left.count())) <= 0) return false;
    char b[64 * 1024];
    const ssize_t n = ::recv(fd_, b, sizeof b, 0);
    if (n <= 0) {
      eof_ = true; // EOF, or a reset
      return false;
    }
    buf_.append(b, static_cast<size_t>(n));
    return true;
  }

  int fd_ = -1;
  std::string buf_;
  bool eof_ = false;
};

int listenUnix(const std::filesystem::path &path) {
  const int fd = ::socket(AF_UNIX, SOCK_STREAM | SOCK_CLOEXEC, 0);
  sockaddr_un addr{};
  addr.sun_family = AF_UNIX;
  std::strncpy(addr.sun_path, path.c_str(), sizeof addr.sun_path - 1);
  if (fd < 0 || ::bind(fd, reinterpret_cast<const sockaddr *>(&addr), sizeof addr) != 0 || ::listen(fd, 64) != 0)
    throw std::runtime_error("listen " + path.string() + ": " + std::strerror(errno));
  return fd;
}

// 127.0.0.1 on any free port; *port says which.
int listenTcp(int *port) {
  const int fd = ::socket(AF_INET, SOCK_STREAM | SOCK_CLOEXEC, 0);
  sockaddr_in addr{};
  addr.sin_family = AF_INET;
  addr.sin_addr.s_addr = htonl(INADDR_LOOPBACK);
  socklen_t len = sizeof addr;
  if (fd < 0 || ::bind(fd, reinterpret_cast<const sockaddr *>(&addr), sizeof addr) != 0 || ::listen(fd, 64) != 0 ||
      ::getsockname(fd, reinterpret_cast<sockaddr *>(&addr), &len) != 0)
    throw std::runtime_error(std::string("listen 127.0.0.1: ") + std::strerror(errno));
  *port = ntohs(addr.sin_port);
  return fd;
}

SocketServerOptions options(SocketServerLimits limits = {}) {
  SocketServerOptions o;
  o.logName = "test";
  o.threadName = "ici-test-sock";
  o.limits = limits;
  return o;
}

class SocketServerTest : public ::testing::Test {
protected:
  SocketServerTest() : dir_("sock"), path_(dir_.path() / "s.sock") {
    // spdlog's registry before the server thread logs (see test_modbus_server.cpp: ThreadSanitizer).
    spdlog::default_logger();
  }

  SocketServer &start(SocketServerLimits limits = {}) {
    server_ = std::make_unique<SocketServer>(handler_, options(limits));
    server_->start(listenUnix(path_));
    return *server_;
  }

  test::TempDir dir_;
  std::filesystem::path path_;
  LineHandler handler_;
  std::unique_ptr<SocketServer> server_;
};

TEST_F(SocketServerTest, ServesUnixAndTcpClientsWithPipelinedAndSplitRequests) {
  start();
  auto u = Conn::toPath(path_);
  EXPECT_EQ(u->request("hello"), "hello");
  u->send("one\ntwo\nthree\n");
  EXPECT_EQ(u->readLine(), "one");
  EXPECT_EQ(u->readLine(), "two");
  EXPECT_EQ(u->readLine(), "three");
  for (const char ch : std::string("split\n")) u->send(std::string(1, ch));
  EXPECT_EQ(u->readLine(), "split");

  int port = 0;
  LineHandler tcpHandler;
  SocketServer tcp(tcpHandler, options());
  tcp.start(listenTcp(&port));
  auto t = Conn::toPort(port);
  EXPECT_EQ(t->request("over tcp"), "over tcp");
  EXPECT_EQ(tcp.stats().accepted, 1u);
  EXPECT_EQ(tcp.stats().connected, 1u);
  tcp.stop();
  EXPECT_TRUE(t->closedByServer());

  EXPECT_EQ(handler_.peers(), std::vector<std::string>{"local"});
  ASSERT_EQ(tcpHandler.peers().size(), 1u);
  EXPECT_EQ(tcpHandler.peers()[0].rfind("127.0.0.1:", 0), 0u) << tcpHandler.peers()[0];
}

TEST_F(SocketServerTest, IdleDeadlineClosesASilentClientAndRequestsRestartIt) {
  SocketServerLimits limits;
  limits.idleTimeout = 300ms;
  SocketServer &server = start(limits);
  const auto t0 = Clock::now();
  auto silent = Conn::toPath(path_);
  auto active = Conn::toPath(path_);
  std::optional<Clock::duration> silentClosedAfter;
  std::thread watch([&] {
    if (silent->closedByServer()) silentClosedAfter = Clock::now() - t0;
  });
  for (int i = 0; i < 9; ++i) { // 3 idle timeouts' worth, a request every 100 ms
    EXPECT_EQ(active->request("ping"), "ping") << i;
    std::this_thread::sleep_for(100ms);
  }
  watch.join();
  ASSERT_TRUE(silentClosedAfter);
  EXPECT_GE(*silentClosedAfter, 300ms); // never before its deadline
  EXPECT_EQ(active->request("still here"), "still here");
  EXPECT_EQ(server.stats().timedOut, 1u);
  const auto closes = handler_.closes();
  ASSERT_EQ(closes.size(), 1u);
  EXPECT_EQ(closes[0].why, CloseReason::TimedOut);
  EXPECT_EQ(closes[0].bufferedBytes, 0u);
}

TEST_F(SocketServerTest, RequestTimeoutClosesAHalfRequestOnly) {
  SocketServerLimits limits;
  limits.idleTimeout = 1h;
  limits.requestTimeout = 200ms;
  SocketServer &server = start(limits);
  auto idle = Conn::toPath(path_);
  auto half = Conn::toPath(path_);
  const auto t0 = Clock::now();
  half->send("no end");
  EXPECT_TRUE(half->closedByServer());
  EXPECT_GE(Clock::now() - t0, 200ms);
  EXPECT_EQ(idle->request("ping"), "ping"); // idle, with nothing begun: no request timeout
  EXPECT_EQ(server.stats().timedOut, 1u);
  const auto closes = handler_.closes();
  ASSERT_EQ(closes.size(), 1u);
  EXPECT_EQ(closes[0].why, CloseReason::TimedOut);
  EXPECT_EQ(closes[0].bufferedBytes, 6u); // "no end": SocketClient::bufferedBytes() tells the kind
}

TEST_F(SocketServerTest, ClientLimitRefusesTheExtraOneAndAFreedSlotIsReused) {
  SocketServerLimits limits;
  limits.maxClients = 2;
  SocketServer &server = start(limits);
  auto a = Conn::toPath(path_);
  auto b = Conn::toPath(path_);
  ASSERT_EQ(a->request("a"), "a"); // both hold a slot now
  ASSERT_EQ(b->request("b"), "b");
  auto extra = Conn::toPath(path_);
  EXPECT_EQ(extra->readLine(), "full"); // onRefused's word, then closed
  EXPECT_TRUE(extra->closedByServer());
  EXPECT_EQ(server.stats().refused, 1u);
  EXPECT_EQ(server.stats().accepted, 2u);
  EXPECT_EQ(server.stats().connected, 2u);
  EXPECT_EQ(b->request("b again"), "b again"); // the two served are unaffected

  a->close();
  auto next = Conn::toPath(path_);
  EXPECT_EQ(next->request("next"), "next");
  EXPECT_EQ(server.stats().refused, 1u);
  EXPECT_EQ(server.stats().accepted, 3u);
}

TEST_F(SocketServerTest, OnAcceptFalseClosesAtOnceUncounted) {
  SocketServer &server = start();
  handler_.setAdmit(false);
  auto denied = Conn::toPath(path_);
  EXPECT_TRUE(denied->closedByServer());
  EXPECT_EQ(server.stats().accepted, 0u);
  EXPECT_EQ(server.stats().refused, 0u);
  EXPECT_TRUE(handler_.closes().empty()); // onClose is for admitted clients only
  handler_.setAdmit(true);
  EXPECT_EQ(Conn::toPath(path_)->request("welcome"), "welcome");
}

// Both clients connect and send before the server runs, so the first round accepts both and the second
// serves both: where B's request lands among A's shows how much A got in one round.
size_t positionOfTheSecondClientsRequest(LineHandler &handler, const std::filesystem::path &path,
                                         SocketServerLimits limits, std::string *aReplies) {
  SocketServer server(handler, options(limits));
  const int listenFd = listenUnix(path);
  auto a = Conn::toPath(path);
  auto b = Conn::toPath(path);
  std::string flood;
  for (int i = 0; i < 100; ++i) flood += "a\n";
  a->send(flood);
  b->send("b\n");
  server.start(listenFd);
  EXPECT_EQ(b->readLine(), "b");
  *aReplies = a->read(flood.size());
  const auto lines = handler.lines();
  const auto it = std::find_if(lines.begin(), lines.end(), [](const LineHandler::Line &l) { return l.text == "b"; });
  return static_cast<size_t>(it - lines.begin());
}

TEST_F(SocketServerTest, RequestBudgetServesTheSecondClientWithinTheFirstsRound) {
  SocketServerLimits limits;
  limits.maxRequestsPerRound = 4;
  limits.maxReadBytesPerRound = kUnlimited;
  std::string aReplies;
  EXPECT_EQ(positionOfTheSecondClientsRequest(handler_, path_, limits, &aReplies), 4u);
  EXPECT_EQ(aReplies.size(), 200u); // and every one of A's is answered, in the rounds after
  EXPECT_EQ(handler_.lineCount(), 101u);
}

TEST_F(SocketServerTest, ReadBudgetServesTheSecondClientWithinTheFirstsRound) {
  SocketServerLimits limits;
  limits.maxReadBytesPerRound = 20; // ten of A's requests
  std::string aReplies;
  EXPECT_EQ(positionOfTheSecondClientsRequest(handler_, path_, limits, &aReplies), 10u);
  EXPECT_EQ(aReplies.size(), 200u);
}

TEST_F(SocketServerTest, AFloodingClientDoesNotStarveAPoller) {
  SocketServerLimits limits;
  limits.maxRequestsPerRound = 16;
  start(limits);
  auto flooder = Conn::toPath(path_);
  std::atomic<bool> keepFlooding{true};
  std::atomic<size_t> floodedBytes{0};
  std::thread flood([&] {
    std::string chunk;
    for (int i = 0; i < 4096; ++i) chunk += "#\n"; // requests without a reply
    try {
      while (keepFlooding) {
        flooder->send(chunk);
        floodedBytes += chunk.size();
      }
    } catch (const std::exception &) { // the server went away: the assertions below tell
    }
  });
  auto poller = Conn::toPath(path_);
  // The flood is on and far ahead: tens of thousands of its requests wait in the socket.
  ASSERT_TRUE(eventually([&] { return floodedBytes > 2 * handler_.lineCount() + 100'000; }));
  const size_t before = handler_.lineCount();
  int answers = 0;
  for (int i = 0; i < 20; ++i)
    if (poller->request("ping " + std::to_string(i)) == "ping " + std::to_string(i)) ++answers;
  const size_t after = handler_.lineCount();
  keepFlooding = false;
  flood.join(); // its last send completes: the server still reads it
  EXPECT_EQ(answers, 20);
  // The poller, answered as fast as it asks, used up its own budget at least once, so the flood had
  // at least one round of 16 between the pings.
  EXPECT_GE(after - before, 20u + 16u);
}

TEST_F(SocketServerTest, AClientThatDoesNotReadIsPausedNotClosed) {
  SocketServer &server = start(); // maxHeldOutputBytes 64 KiB
  auto lazy = Conn::toPath(path_);
  constexpr int kRequests = 64; // 2 MiB of replies: more than the socket buffers and the 64 KiB held
  std::string requests;
  for (int i = 0; i < kRequests; ++i) requests += "big\n";
  lazy->send(requests);
  // It stops being answered (and read) while its replies wait, and other clients go on.
  size_t last = 0;
  ASSERT_TRUE(eventually([&] {
    const size_t now = handler_.lineCount();
    const bool stable = now == last && now > 0;
    last = now;
    if (!stable) std::this_thread::sleep_for(200ms);
    return stable;
  }));
  EXPECT_LT(handler_.lineCount(), static_cast<size_t>(kRequests));
  EXPECT_EQ(Conn::toPath(path_)->request("other"), "other");
  EXPECT_TRUE(eventually([&] { return handler_.closes().size() == 1u; })); // "other" left; the lazy one stays
  EXPECT_EQ(server.stats().connected, 1u);
  // Once it reads, it gets everything.
  EXPECT_EQ(lazy->read(kRequests * kBigReplyBytes).size(), kRequests * kBigReplyBytes);
  EXPECT_EQ(handler_.lineCount(), static_cast<size_t>(kRequests) + 1);
  EXPECT_EQ(handler_.closes().size(), 1u);
}

TEST_F(SocketServerTest, WithNothingHeldAClientThatDoesNotReadIsClosed) {
  SocketServerLimits limits;
  limits.maxHeldOutputBytes = 0;
  start(limits);
  auto lazy = Conn::toPath(path_);
  std::string requests;
  for (int i = 0; i < 64; ++i) requests += "big\n";
  lazy->send(requests);
  ASSERT_TRUE(eventually([&] { return !handler_.closes().empty(); }));
  EXPECT_EQ(handler_.closes()[0].why, CloseReason::SendFailed);
}

TEST_F(SocketServerTest, HandlerCloseAndHandlerFaultsCloseOnlyThatClient) {
  SocketServer &server = start();
  auto closing = Conn::toPath(path_);
  closing->send("close\nnever answered\n");
  EXPECT_EQ(closing->readLine(), "bye"); // sent before close() goes out first
  EXPECT_TRUE(closing->closedByServer());
  auto throwing = Conn::toPath(path_);
  auto bystander = Conn::toPath(path_);
  throwing->send("throw\n");
  EXPECT_TRUE(throwing->closedByServer());
  EXPECT_EQ(bystander->request("fine"), "fine");
  EXPECT_TRUE(eventually([&] { return handler_.closes().size() == 2; }));
  const auto closes = handler_.closes();
  ASSERT_EQ(closes.size(), 2u);
  EXPECT_EQ(closes[0].why, CloseReason::Protocol);
  EXPECT_EQ(closes[1].why, CloseReason::HandlerFailed);
  EXPECT_EQ(server.stats().connected, 1u);
}

TEST_F(SocketServerTest, PeerClosingGetsItsRepliesAndHalfARequestIsDropped) {
  start();
  auto c = Conn::toPath(path_);
  c->send("whole\nhal");
  ::shutdown(c->fd(), SHUT_WR);
  EXPECT_EQ(c->readLine(), "whole");
  EXPECT_TRUE(c->closedByServer());
  ASSERT_TRUE(eventually([&] { return handler_.closes().size() == 1; }));
  EXPECT_EQ(handler_.closes()[0].why, CloseReason::PeerClosed);
  ASSERT_EQ(handler_.lineCount(), 1u);
}

TEST_F(SocketServerTest, StopWakesABlockedLoopPromptly) {
  SocketServerLimits limits;
  limits.idleTimeout = 24h; // poll() waits its longest
  SocketServer &server = start(limits);
  auto c = Conn::toPath(path_);
  ASSERT_EQ(c->request("ping"), "ping");
  std::this_thread::sleep_for(50ms); // back in poll()
  const auto t0 = Clock::now();
  server.stop();
  EXPECT_LT(Clock::now() - t0, 2s); // a bound for a loaded machine; it takes microseconds
  EXPECT_FALSE(server.running());
  EXPECT_TRUE(c->closedByServer());
  const auto closes = handler_.closes();
  ASSERT_EQ(closes.size(), 1u);
  EXPECT_EQ(closes[0].why, CloseReason::Stopped);
  server.stop(); // idempotent

  SocketServer empty(handler_, options()); // no client: poll() without a timeout
  empty.start(listenUnix(dir_.path() / "empty.sock"));
  std::this_thread::sleep_for(50ms);
  const auto t1 = Clock::now();
  empty.stop();
  EXPECT_LT(Clock::now() - t1, 2s);
}

// Lowers RLIMIT_NOFILE to the descriptors open now, so the next one (accept's) fails with EMFILE;
// restores it when destroyed.
class DescriptorLimit {
public:
  DescriptorLimit() {
    if (::getrlimit(RLIMIT_NOFILE, &saved_) != 0) return;
    const int probe = ::open("/dev/null", O_RDONLY | O_CLOEXEC); // the lowest free descriptor
    if (probe < 0) return;
    ::close(probe);
    rlimit low = saved_;
    low.rlim_cur = static_cast<rlim_t>(probe);
    lowered_ = ::setrlimit(RLIMIT_NOFILE, &low) == 0;
  }
  ~DescriptorLimit() { restore(); }
  DescriptorLimit(const DescriptorLimit &) = delete;
  DescriptorLimit &operator=(const DescriptorLimit &) = delete;

  [[nodiscard]] bool lowered() const { return lowered_; }
  void restore() {
    if (std::exchange(lowered_, false)) (void)::setrlimit(RLIMIT_NOFILE, &saved_);
  }

private:
  rlimit saved_{};
  bool lowered_ = false;
};

size_t countOf(const std::string &text, const std::string &what) {
  size_t n = 0;
  for (size_t at = text.find(what); at != std::string::npos; at = text.find(what, at + what.size())) ++n;
  return n;
}

// The default logger writes into a string while it lives.
class CapturedLog {
public:
  CapturedLog() : previous_(spdlog::default_logger()) {
    spdlog::set_default_logger(
        std::make_shared<spdlog::logger>("capture", std::make_shared<spdlog::sinks::ostream_sink_mt>(text_)));
  }
  ~CapturedLog() { spdlog::set_default_logger(previous_); }
  CapturedLog(const CapturedLog &) = delete;
  CapturedLog &operator=(const CapturedLog &) = delete;
  // Only once nothing logs any more (the sink's lock is not the stream's).
  [[nodiscard]] std::string text() const { return text_.str(); }

private:
  std::shared_ptr<spdlog::logger> previous_;
  std::ostringstream text_;
};

TEST_F(SocketServerTest, AcceptBacksOffWhenOutOfDescriptors) {
  const CapturedLog log;
  SocketServerLimits limits;
  limits.acceptBackoff = 200ms;
  SocketServer &server = start(limits);

  // The client's socket exists before the limit; connect() needs no new descriptor, accept() does.
  const int fd = ::socket(AF_UNIX, SOCK_STREAM | SOCK_CLOEXEC, 0);
  ASSERT_GE(fd, 0);
  Conn c(fd);
  {
    DescriptorLimit limit;
    if (!limit.lowered()) {
      const int err = errno;
      server.stop(); // before the log goes back
      GTEST_SKIP() << "cannot lower RLIMIT_NOFILE here: " << std::strerror(err);
    }
    sockaddr_un addr{};
    addr.sun_family = AF_UNIX;
    std::strncpy(addr.sun_path, path_.c_str(), sizeof addr.sun_path - 1);
    ASSERT_EQ(::connect(fd, reinterpret_cast<const sockaddr *>(&addr), sizeof addr), 0) << std::strerror(errno);
    std::this_thread::sleep_for(1s);
    EXPECT_EQ(server.stats().accepted, 0u);
  }
  // With descriptors again, the connection that waited is served.
  EXPECT_EQ(c.request("served"), "served");
  EXPECT_EQ(server.stats().accepted, 1u);
  server.stop();
  // One try per back-off, about 5 in that second (and one more at most once it ended): a loop spinning
  // on accept() would have logged thousands.
  const std::string warnings = log.text();
  const size_t tries = countOf(warnings, "test: accept: Too many open files; not accepting for 200 ms");
  EXPECT_GE(tries, 2u) << warnings;
  EXPECT_LE(tries, 10u) << warnings.substr(0, 2000);
}

// What the Modbus server promises: once a client is connected, a request allocates nothing in the server.
class FixedReplyHandler : public SocketHandler {
public:
  bool onAccept(const SocketPeer &) override { return true; }
  std::string onRefused(const SocketPeer &) override { return {}; }
  Consumed onData(SocketClient &client, std::span<const uint8_t> input) override {
    if (input.size() < 8) return {};
    client.send(input.first(8));
    return {8, true};
  }
  void onClose(SocketClient &, CloseReason, int) override {}
};

TEST_F(SocketServerTest, ARequestAllocatesNothingOnceTheClientIsConnected) {
  FixedReplyHandler fixed;
  SocketServerLimits limits;
  limits.maxHeldOutputBytes = 0;
  limits.outputReserveBytes = 8;
  SocketServer server(fixed, options(limits));
  server.start(listenUnix(path_));
  auto c = Conn::toPath(path_);
  char reply[8];
  auto roundTrip = [&] {
    if (::send(c->fd(), "12345678", 8, MSG_NOSIGNAL) != 8) return false;
    size_t got = 0;
    while (got < 8) {
      const ssize_t n = ::recv(c->fd(), reply + got, 8 - got, 0);
      if (n <= 0) return false;
      got += static_cast<size_t>(n);
    }
    return std::memcmp(reply, "12345678", 8) == 0;
  };
  ASSERT_TRUE(roundTrip());
  const test::AllocationCounter counter;
  for (int i = 0; i < 200; ++i) ASSERT_TRUE(roundTrip()) << i;
  EXPECT_EQ(counter.global().allocations, 0u);
}

} // namespace
} // namespace ici::net
