// The control socket (daemon/control/control_server.h): the protocol as a client sees it, bad clients,
// many clients, the socket file's life cycle.

#include <poll.h>
#include <sys/socket.h>
#include <sys/stat.h>
#include <sys/un.h>
#include <unistd.h>

#include <atomic>
#include <chrono>
#include <cstring>
#include <fstream>
#include <mutex>
#include <optional>
#include <stdexcept>
#include <string>
#include <thread>
#include <utility>
#include <vector>

#include <gtest/gtest.h>

#include "daemon/control/control_client.h"
#include "daemon/control/control_server.h"
#include "daemon/control/json.h"
#include "tests/unit/temp_dir.h"

namespace ici {
namespace {

using namespace std::chrono_literals;
namespace fs = std::filesystem;

// A bound on waiting for something that must happen; reaching it fails the test (not a timing assertion).
constexpr auto kPatience = 10s;

// Records every call; answers with what the test set. Thread-safe: called from the server's thread.
class FakeHandler : public ControlHandler {
public:
  CommandResult start(std::optional<uint32_t> partId) override {
    return command(partId ? "start " + std::to_string(*partId) : std::string("start"));
  }
  CommandResult stop() override { return command("stop"); }
  CommandResult abort() override { return command("abort"); }
  CommandResult reset() override { return command("reset"); }
  std::string statusJson() override {
    std::lock_guard lock(mutex_);
    calls_.emplace_back("status");
    if (std::exchange(throwNext_, false)) throw std::runtime_error("status exploded");
    return status_;
  }
  std::string healthJson() override {
    std::lock_guard lock(mutex_);
    calls_.emplace_back("health");
    return R"({"uptime_s":12,"camera":{"state":"connected"}})";
  }

  void setResult(CommandResult r) {
    std::lock_guard lock(mutex_);
    result_ = std::move(r);
  }
  void setStatus(std::string s) {
    std::lock_guard lock(mutex_);
    status_ = std::move(s);
  }
  void throwNext() {
    std::lock_guard lock(mutex_);
    throwNext_ = true;
  }
  std::vector<std::string> calls() const {
    std::lock_guard lock(mutex_);
    return calls_;
  }

private:
  CommandResult command(std::string call) {
    std::lock_guard lock(mutex_);
    calls_.push_back(std::move(call));
    return result_;
  }

  mutable std::mutex mutex_;
  std::vector<std::string> calls_;
  CommandResult result_ = CommandResult::accepted();
  std::string status_ = R"({"state":"idle","scan_id":"","part_id":0,"frames":0,"dropped":0,"tiles":0,"fault":""})";
  bool throwNext_ = false;
};

// A client that speaks raw bytes, for what ControlClient would never send.
class RawClient {
public:
  explicit RawClient(const fs::path &path) {
    fd_ = ::socket(AF_UNIX, SOCK_STREAM | SOCK_CLOEXEC, 0);
    sockaddr_un addr{};
    addr.sun_family = AF_UNIX;
    std::strncpy(addr.sun_path, path.c_str(), sizeof addr.sun_path - 1);
    if (fd_ < 0 || ::connect(fd_, reinterpret_cast<const sockaddr *>(&addr), sizeof addr) != 0)
      throw std::runtime_error("connect " + path.string() + ": " + std::strerror(errno));
  }
  ~RawClient() { close(); }
  RawClient(const RawClient &) = delete;
  RawClient &operator=(const RawClient &) = delete;

  void send(std::string_view bytes) {
    for (size_t sent = 0; sent < bytes.size();) {
      const ssize_t n = ::send(fd_, bytes.data() + sent, bytes.size() - sent, MSG_NOSIGNAL);
      if (n <= 0) throw std::runtime_error(std::string("send: ") + std::strerror(errno));
      sent += static_cast<size_t>(n);
    }
  }
  // The next reply line; nothing on end of stream (or reset) or when none comes within kPatience.
  std::optional<std::string> readLine() {
    const auto deadline = std::chrono::steady_clock::now() + kPatience;
    while (true) {
      if (const size_t nl = buf_.find('\n'); nl != std::string::npos) {
        std::string line = buf_.substr(0, nl);
        buf_.erase(0, nl + 1);
        return line;
      }
      const auto left =
          std::chrono::duration_cast<std::chrono::milliseconds>(deadline - std::chrono::steady_clock::now());
      pollfd p{fd_, POLLIN, 0};
      if (left.count() <= 0 || ::poll(&p, 1, static_cast<int>(left.count())) <= 0) return std::nullopt;
      char b[4096];
      const ssize_t n = ::recv(fd_, b, sizeof b, 0);
      if (n <= 0) {
        eof_ = true;
        return std::nullopt;
      }
      buf_.append(b, static_cast<size_t>(n));
    }
  }
  // True when the server closed the connection (after any lines still in flight).
  bool closedByServer() {
    while (readLine()) {
    }
    return eof_;
  }
  std::string request(std::string_view line) {
    send(std::string(line) + "\n");
    return readLine().value_or("<no reply>");
  }
  void shutdownWrite() { ::shutdown(fd_, SHUT_WR); }
  void close() {
    if (fd_ >= 0) ::close(fd_);
    fd_ = -1;
  }

private:
  int fd_ = -1;
  std::string buf_;
  bool eof_ = false;
};

std::optional<bool> okOf(const std::string &reply) {
  const auto v = json::member(reply, "ok");
  return v ? json::ObjectReader::asBool(*v) : std::nullopt;
}

std::string errorOf(const std::string &reply) {
  const auto v = json::member(reply, "error");
  return v ? json::ObjectReader::asString(*v).value_or("<not a string>") : "<no error>";
}

std::string stringOf(const std::string &reply, std::string_view key) {
  const auto v = json::member(reply, key);
  return v ? json::ObjectReader::asString(*v).value_or("<not a string>") : "<absent>";
}

class ControlServerTest : public ::testing::Test {
protected:
  ControlServerTest() : dir_("ctl"), socket_(dir_.path() / "icid.sock") {}

  ControlServer &startServer(ControlServerOptions options = {}) {
    options.socketPath = socket_;
    server_ = std::make_unique<ControlServer>(handler_, options);
    server_->start();
    return *server_;
  }

  test::TempDir dir_;
  fs::path socket_;
  FakeHandler handler_;
  std::unique_ptr<ControlServer> server_;
};

TEST_F(ControlServerTest, EachCommandReachesTheHandlerWithItsArgument) {
  startServer();
  RawClient c(socket_);
  EXPECT_EQ(c.request("start"), R"({"ok":true})");
  EXPECT_EQ(c.request("start 42"), R"({"ok":true})");
  EXPECT_EQ(c.request("start 4294967295"), R"({"ok":true})");
  EXPECT_EQ(c.request("start   007"), R"({"ok":true})");
  EXPECT_EQ(c.request("stop"), R"({"ok":true})");
  EXPECT_EQ(c.request("abort"), R"({"ok":true})");
  EXPECT_EQ(c.request("reset"), R"({"ok":true})");
  EXPECT_EQ(handler_.calls(),
            (std::vector<std::string>{"start", "start 42", "start 4294967295", "start 7", "stop", "abort", "reset"}));
}

TEST_F(ControlServerTest, StartTakesARecipeInEitherOrder) {
  startServer();
  RawClient c(socket_);
  // FakeHandler keeps ControlHandler's default startWithRecipe: recipe 0 is a plain start, others refused.
  EXPECT_EQ(c.request("start 42 recipe=0"), R"({"ok":true})");
  EXPECT_EQ(c.request("start recipe=0 43"), R"({"ok":true})");
  EXPECT_EQ(c.request("start recipe=0"), R"({"ok":true})");
  EXPECT_EQ(c.request("start 44 recipe=2"), R"j({"ok":false,"error":"start: no recipe 2"})j");
  EXPECT_EQ(handler_.calls(), (std::vector<std::string>{"start 42", "start 43", "start"}));
}

TEST_F(ControlServerTest, StatusAndHealthAreTheHandlersObjectAfterOk) {
  startServer();
  RawClient c(socket_);
  const std::string status = c.request("status");
  EXPECT_EQ(status,
            R"({"ok":true,"state":"idle","scan_id":"","part_id":0,"frames":0,"dropped":0,"tiles":0,"fault":""})");
  const std::string health = c.request("health");
  EXPECT_EQ(okOf(health), true);
  ASSERT_TRUE(json::member(health, "camera"));
  EXPECT_EQ(*json::member(health, "camera"), R"({"state":"connected"})");
  EXPECT_EQ(handler_.calls(), (std::vector<std::string>{"status", "health"}));

  // Line breaks in the handler's JSON do not break the one-line framing.
  handler_.setStatus("{\n  \"state\": \"scanning\",\n  \"note\": \"a\\nb\"\n}\n");
  const std::string multi = c.request("status");
  EXPECT_EQ(stringOf(multi, "state"), "scanning");
  EXPECT_EQ(stringOf(multi, "note"), "a\nb");
  EXPECT_EQ(c.request("status").find('\n'), std::string::npos);

  handler_.setStatus("{}");
  EXPECT_EQ(c.request("status"), R"({"ok":true})");
}

TEST_F(ControlServerTest, RejectionPassesThroughWithTheCommandName) {
  startServer();
  handler_.setResult(CommandResult::rejected("already scanning (state scanning)"));
  RawClient c(socket_);
  EXPECT_EQ(c.request("start 3"), R"j({"ok":false,"error":"start: already scanning (state scanning)"})j");
  handler_.setResult(CommandResult::rejected("not scanning (state idle) \"quoted\""));
  const std::string r = c.request("stop");
  EXPECT_EQ(okOf(r), false);
  EXPECT_EQ(errorOf(r), "stop: not scanning (state idle) \"quoted\"");
  EXPECT_EQ(handler_.calls(), (std::vector<std::string>{"start 3", "stop"}));
}

TEST_F(ControlServerTest, HandlerFaultsAreErrorRepliesAndTheServerGoesOn) {
  startServer();
  RawClient c(socket_);
  handler_.throwNext();
  const std::string thrown = c.request("status");
  EXPECT_EQ(okOf(thrown), false);
  EXPECT_NE(errorOf(thrown).find("status exploded"), std::string::npos) << thrown;

  handler_.setStatus(R"({"state":"idle")"); // not a complete object
  EXPECT_EQ(okOf(c.request("status")), false);
  handler_.setStatus(R"({"ok":false,"state":"idle"})"); // would make "ok" ambiguous
  EXPECT_EQ(okOf(c.request("status")), false);
  handler_.setStatus(R"({"state":"idle"})");
  EXPECT_EQ(c.request("status"), R"({"ok":true,"state":"idle"})");
}

TEST_F(ControlServerTest, BadRequestsNameWhatIsWrongAndNeverReachTheHandler) {
  ControlServer &server = startServer();
  RawClient c(socket_);
  struct Case {
    std::string request, errorContains;
  };
  const std::vector<Case> cases = {
      {"", "empty request"},
      {"   \t ", "empty request"},
      {"launch", "unknown command 'launch'"},
      {"START", "unknown command 'START'"},
      {"start abc", "start: bad part id 'abc'"},
      {"start -1", "start: bad part id '-1'"},
      {"start +1", "start: bad part id '+1'"},
      {"start 4294967296", "start: bad part id '4294967296'"},
      {"start 12x", "start: bad part id '12x'"},
      {"start 1 2", "start: too many arguments"},
      {"start 1 recipe=x", "start: bad recipe 'recipe=x'"},
      {"start recipe=", "start: bad recipe 'recipe='"},
      {"start recipe=65536", "start: bad recipe"},
      {"start recipe=1 recipe=1", "start: bad recipe"},
      {"start 1 recipe=0 2", "start: too many arguments"},
      {"stop now", "stop: takes no argument (got 'now')"},
      {"status please", "status: takes no argument"},
      {std::string("st\0tus", 6), "byte 0x00 at offset 2"},
      {"\xde\xad\xbe\xef", "byte 0xde at offset 0"},
      {"stop\x1b[A", "byte 0x1b at offset 4"},
      {std::string(200, 'x'), "unknown command 'xxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxx...'"},
  };
  for (const Case &k : cases) {
    const std::string reply = c.request(k.request);
    EXPECT_EQ(okOf(reply), false) << reply;
    EXPECT_NE(errorOf(reply).find(k.errorContains), std::string::npos) << "request '" << k.request << "': " << reply;
  }
  EXPECT_TRUE(handler_.calls().empty());
  EXPECT_EQ(okOf(c.request("status")), true); // the connection is still good
  EXPECT_EQ(server.stats().badRequests, cases.size());
  EXPECT_EQ(server.stats().requests, cases.size() + 1);
}

TEST_F(ControlServerTest, CrLfPipeliningAndSplitRequests) {
  startServer();
  RawClient c(socket_);
  EXPECT_EQ(c.request("stop\r"), R"({"ok":true})");
  c.send("abort\nreset\nstart 5\n");
  for (int i = 0; i < 3; ++i) EXPECT_EQ(c.readLine(), R"({"ok":true})");
  for (const char ch : std::string("start 77\n")) c.send(std::string(1, ch));
  EXPECT_EQ(c.readLine(), R"({"ok":true})");
  EXPECT_EQ(handler_.calls(), (std::vector<std::string>{"stop", "abort", "reset", "start 5", "start 77"}));
}

TEST_F(ControlServerTest, OverLongLinesAreRefusedAndTheConnectionRecovers) {
  startServer();
  RawClient c(socket_);
  // Exactly the limit is a request ("status" and trailing blanks); one byte more is not.
  EXPECT_EQ(okOf(c.request("status" + std::string(ControlServer::kMaxRequestBytes - 6, ' '))), true);
  const std::string tooLong = c.request("status" + std::string(ControlServer::kMaxRequestBytes - 5, ' '));
  EXPECT_EQ(okOf(tooLong), false);
  EXPECT_NE(errorOf(tooLong).find("longer than 4096 bytes"), std::string::npos) << tooLong;

  // An endless line: refused once as soon as it is too long, dropped up to its end, then business as usual.
  c.send(std::string(5000, 'a'));
  const auto refused = c.readLine();
  ASSERT_TRUE(refused);
  EXPECT_NE(errorOf(*refused).find("longer than"), std::string::npos);
  for (int i = 0; i < 20; ++i) c.send(std::string(3000, 'b'));
  c.send("stop\nstart 9\n"); // "…bbbstop" ends the long line; "start 9" is the next request
  EXPECT_EQ(c.readLine(), R"({"ok":true})");
  EXPECT_EQ(handler_.calls(), (std::vector<std::string>{"status", "start 9"}));
}

TEST_F(ControlServerTest, ALineCutOffByTheClientClosingIsNotExecuted) {
  startServer();
  {
    RawClient c(socket_);
    c.send("start 123"); // no '\n': a client that died mid-request
  }
  {
    RawClient c(socket_);
    c.send("stop\nabo"); // one complete request, then half a one
    c.shutdownWrite();
    EXPECT_EQ(c.readLine(), R"({"ok":true})"); // replies still come after the client stops sending
    EXPECT_TRUE(c.closedByServer());
  }
  RawClient later(socket_);
  EXPECT_EQ(okOf(later.request("status")), true);
  EXPECT_EQ(handler_.calls(), (std::vector<std::string>{"stop", "status"}));
}

TEST_F(ControlServerTest, SilentAndHalfSpokenClientsNeverStallAPoller) {
  startServer();
  RawClient silent(socket_);
  RawClient halfLine(socket_);
  halfLine.send("sta");
  RawClient flood(socket_);
  flood.send(std::string(3000, 'z')); // mid-line, under the limit
  RawClient poller(socket_);
  int answers = 0;
  for (int i = 0; i < 20; ++i) { // 10 Hz
    if (okOf(poller.request("status")) == true) ++answers;
    std::this_thread::sleep_for(100ms);
  }
  EXPECT_EQ(answers, 20);
  EXPECT_EQ(handler_.calls(), std::vector<std::string>(20, "status"));
  halfLine.send("tus\n"); // the half-spoken client was only waiting for itself
  EXPECT_EQ(okOf(halfLine.readLine().value_or("")), true);
}

TEST_F(ControlServerTest, IdleClientsAreClosed) {
  ControlServerOptions options;
  options.idleTimeout = 200ms;
  ControlServer &server = startServer(options);
  RawClient silent(socket_);
  RawClient active(socket_);
  EXPECT_EQ(okOf(active.request("status")), true);
  // The server tells it why and closes it; no assertion on when.
  const auto goodbye = silent.readLine();
  ASSERT_TRUE(goodbye);
  EXPECT_NE(errorOf(*goodbye).find("no complete request"), std::string::npos) << *goodbye;
  EXPECT_TRUE(silent.closedByServer());
  EXPECT_GE(server.stats().clientsTimedOut, 1u);
}

TEST_F(ControlServerTest, TwentyClientsAtOnce) {
  ControlServerOptions options;
  options.maxClients = 32;
  startServer(options);
  constexpr int kClients = 20, kRequests = 10;
  std::atomic<int> answers{0};
  std::vector<std::thread> threads;
  for (int t = 0; t < kClients; ++t) {
    threads.emplace_back([&, t] {
      ControlClient client(socket_, 5s);
      for (int i = 0; i < kRequests; ++i) {
        const std::string reply = client.request(i % 2 ? "status" : "start " + std::to_string(t), kPatience);
        if (okOf(reply) == true) ++answers;
      }
    });
  }
  for (auto &t : threads) t.join();
  EXPECT_EQ(answers.load(), kClients * kRequests);
  EXPECT_EQ(handler_.calls().size(), static_cast<size_t>(kClients * kRequests));
}

TEST_F(ControlServerTest, ClientsBeyondTheLimitAreRefusedAndAFreedSlotIsReused) {
  ControlServer &server = startServer(); // default limit: 16
  std::vector<std::unique_ptr<RawClient>> served;
  for (int i = 0; i < 16; ++i) {
    served.push_back(std::make_unique<RawClient>(socket_));
    ASSERT_EQ(okOf(served.back()->request("status")), true) << "client " << i; // it holds a slot now
  }
  for (int i = 0; i < 4; ++i) {
    RawClient extra(socket_);
    const auto line = extra.readLine();
    ASSERT_TRUE(line) << "refused client " << i << " got no word";
    EXPECT_NE(errorOf(*line).find("too many control clients"), std::string::npos) << *line;
    EXPECT_TRUE(extra.closedByServer());
  }
  EXPECT_EQ(server.stats().clientsRefused, 4u);
  for (auto &c : served) EXPECT_EQ(okOf(c->request("status")), true); // the 16 are unaffected

  served[3]->close();
  RawClient next(socket_);
  EXPECT_EQ(okOf(next.request("status")), true);
}

TEST_F(ControlServerTest, StaleSocketIsReplaced) {
  { // what a daemon that crashed leaves: a socket file nobody listens on
    const int fd = ::socket(AF_UNIX, SOCK_STREAM, 0);
    sockaddr_un addr{};
    addr.sun_family = AF_UNIX;
    std::strncpy(addr.sun_path, socket_.c_str(), sizeof addr.sun_path - 1);
    ASSERT_EQ(::bind(fd, reinterpret_cast<const sockaddr *>(&addr), sizeof addr), 0);
    ASSERT_EQ(::listen(fd, 1), 0);
    ::close(fd);
  }
  ASSERT_TRUE(fs::is_socket(socket_));
  startServer();
  RawClient c(socket_);
  EXPECT_EQ(okOf(c.request("status")), true);
}

TEST_F(ControlServerTest, SocketInUseIsRefusedAndLeftAlone) {
  startServer();
  FakeHandler other;
  ControlServer second(other, ControlServerOptions{.socketPath = socket_});
  try {
    second.start();
    FAIL() << "a second server took over a socket in use";
  } catch (const ControlError &e) {
    EXPECT_EQ(std::string(e.what()), "control socket " + socket_.string() + " is in use by another icid");
  }
  second.stop();
  RawClient c(socket_); // the first one still owns it
  EXPECT_EQ(okOf(c.request("status")), true);
  EXPECT_TRUE(other.calls().empty());
}

TEST_F(ControlServerTest, SetupErrorsNameThePathAndTheCause) {
  { std::ofstream(socket_) << "not a socket"; }
  ControlServer onFile(handler_, ControlServerOptions{.socketPath = socket_});
  try {
    onFile.start();
    FAIL();
  } catch (const ControlError &e) {
    EXPECT_NE(std::string(e.what()).find("exists and is not a socket"), std::string::npos) << e.what();
  }
  EXPECT_TRUE(fs::is_regular_file(socket_)); // someone's file is never deleted

  const fs::path missing = dir_.path() / "no-such-dir" / "icid.sock";
  ControlServer noDir(handler_, ControlServerOptions{.socketPath = missing});
  try {
    noDir.start();
    FAIL();
  } catch (const ControlError &e) {
    EXPECT_EQ(std::string(e.what()), "control socket " + missing.string() + ": directory " +
                                         missing.parent_path().string() + " does not exist");
  }

  ControlServer tooLong(handler_, ControlServerOptions{.socketPath = dir_.path() / std::string(120, 's')});
  try {
    tooLong.start();
    FAIL();
  } catch (const ControlError &e) {
    EXPECT_NE(std::string(e.what()).find("path too long"), std::string::npos) << e.what();
  }
}

TEST_F(ControlServerTest, SocketModeIgnoresTheUmaskAndTheFileGoesOnStop) {
  for (const mode_t mask : {mode_t{0}, mode_t{077}, mode_t{022}}) {
    const mode_t old = ::umask(mask);
    startServer();
    ::umask(old);
    struct stat st {};
    ASSERT_EQ(::stat(socket_.c_str(), &st), 0);
    EXPECT_TRUE(S_ISSOCK(st.st_mode));
    EXPECT_EQ(st.st_mode & 07777, 0660u) << "umask " << mask;
    server_->stop();
    EXPECT_FALSE(fs::exists(fs::symlink_status(socket_))) << "socket file left after stop()";
    server_->stop(); // idempotent
  }
}

TEST_F(ControlServerTest, StopWhileClientsAreConnected) {
  ControlServer &server = startServer();
  RawClient idle(socket_);
  RawClient midLine(socket_);
  midLine.send("start 4");
  RawClient talking(socket_);
  EXPECT_EQ(okOf(talking.request("status")), true);
  std::atomic<bool> keepPolling{true};
  std::thread poller([&] { // requests while stop() runs: answered or cut off, never hung
    try {
      ControlClient c(socket_, 5s);
      while (keepPolling) (void)c.request("status", kPatience);
    } catch (const ControlError &) {
    }
  });
  std::this_thread::sleep_for(20ms);
  server.stop();
  keepPolling = false;
  poller.join();
  EXPECT_FALSE(server.running());
  EXPECT_TRUE(idle.closedByServer());
  EXPECT_TRUE(midLine.closedByServer());
  EXPECT_TRUE(talking.closedByServer());
  EXPECT_FALSE(fs::exists(fs::symlink_status(socket_)));
  for (const auto &call : handler_.calls()) EXPECT_EQ(call, "status");
  EXPECT_THROW(ControlClient(socket_, 1s), ControlConnectError);

  startServer(); // the path is free again
  RawClient again(socket_);
  EXPECT_EQ(okOf(again.request("status")), true);
}

TEST_F(ControlServerTest, ClientReportsNoDaemonAndTimeouts) {
  try {
    ControlClient c(socket_, 1s);
    FAIL();
  } catch (const ControlConnectError &e) {
    EXPECT_EQ(std::string(e.what()),
              "no icid listening on " + socket_.string() + " (connect: No such file or directory)");
  }
  startServer();
  ControlClient c(socket_, 5s);
  EXPECT_EQ(c.request("status", kPatience).substr(0, 11), R"({"ok":true,)");
  EXPECT_EQ(c.request("stop", kPatience), R"({"ok":true})");
}

TEST(ControlAnswerRequest, IsTheProtocolWithoutTheSocket) {
  FakeHandler h;
  bool bad = false;
  EXPECT_EQ(answerRequest(h, "start 1", &bad), R"({"ok":true})");
  EXPECT_FALSE(bad);
  EXPECT_EQ(okOf(answerRequest(h, "nope", &bad)), false);
  EXPECT_TRUE(bad);
  h.setResult(CommandResult::rejected(""));
  EXPECT_EQ(answerRequest(h, "reset", &bad), R"({"ok":false,"error":"reset: rejected"})");
  EXPECT_FALSE(bad); // a rejection is not a bad request
}

} // namespace
} // namespace ici
