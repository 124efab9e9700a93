// The Modbus TCP server (drivers/plc) against a fake daemon: mbpoll as the PLC, a libmodbus client for
// exact exception codes, raw sockets for garbage, half-open connections and the allowlist.
// Sockets on loopback only; ctest runs inside `unshare --net` (scripts/test.sh).

#include <arpa/inet.h>
#include <netinet/in.h>
#include <poll.h>
#include <sys/socket.h>
#include <sys/wait.h>
#include <unistd.h>

#include <atomic>
#include <chrono>
#include <cstdio>
#include <fstream>
#include <map>
#include <mutex>
#include <regex>
#include <string>
#include <thread>
#include <vector>

#include <gtest/gtest.h>
#include <modbus.h>
#include <spdlog/spdlog.h>

#include "config/schema.h"
#include "drivers/plc/modbus_server.h"
#include "tests/unit/temp_dir.h"

namespace ici {
namespace {

using namespace std::chrono_literals;
namespace map = modbus_map;

// A thread-safe daemon stand-in: idle ─start→ scanning ─stop→ idle; abort → fault; reset → idle.
class FakePlc : public PlcHandler {
public:
  PlcCommandResult start(uint32_t partId, uint16_t recipe) override {
    std::lock_guard lock(mutex_);
    if (state_ != 0) return PlcCommandResult::rejected(PlcResult::WrongState, "not idle");
    state_ = 1;
    partId_ = partId;
    recipe_ = recipe;
    ++accepted_;
    return PlcCommandResult::accepted();
  }
  PlcCommandResult stop() override {
    std::lock_guard lock(mutex_);
    if (state_ != 1) return PlcCommandResult::rejected(PlcResult::WrongState, "not scanning");
    state_ = 0;
    ++scans_;
    ++accepted_;
    return PlcCommandResult::accepted();
  }
  PlcCommandResult abort() override {
    std::lock_guard lock(mutex_);
    if (state_ == 0) return PlcCommandResult::rejected(PlcResult::WrongState, "no scan");
    state_ = 3;
    ++accepted_;
    return PlcCommandResult::accepted();
  }
  PlcCommandResult reset() override {
    std::lock_guard lock(mutex_);
    if (state_ != 3) return PlcCommandResult::rejected(PlcResult::WrongState, "no fault");
    state_ = 0;
    ++accepted_;
    return PlcCommandResult::accepted();
  }
  PlcSnapshot snapshot() override {
    std::lock_guard lock(mutex_);
    PlcSnapshot s;
    s.state = state_;
    s.acceptedCommands = accepted_;
    s.faultCode = state_ == 3 ? 8 : 0;
    s.partId = partId_;
    s.framesAcquired = 70000; // > 16 bits: high word 1, low word 4464
    s.framesDropped = 3;
    s.tilesPublished = 12;
    s.meanConfidenceMilli = 876;
    s.coveragePermille = 991;
    s.verdict = scans_ > 0 ? 1 : 0;
    s.cameraConnected = true;
    s.uptimeS = 0x12345;
    s.scansCompleted = scans_;
    s.recipe = recipe_;
    return s;
  }
  bool recipeExists(uint16_t recipe) override { return recipe < 3; }

  int state() {
    std::lock_guard lock(mutex_);
    return state_;
  }
  uint32_t partId() {
    std::lock_guard lock(mutex_);
    return partId_;
  }

private:
  std::mutex mutex_;
  int state_ = 0;
  uint32_t partId_ = 0;
  uint16_t recipe_ = 0;
  uint64_t accepted_ = 0;
  uint32_t scans_ = 0;
};

ModbusConfig testConfig() {
  ModbusConfig c;
  c.port = 0; // any free port
  c.cpuTemperaturePath.clear();
  return c;
}

struct MbpollRun {
  int status = -1;
  std::string output;
};

MbpollRun mbpoll(int port, const std::string &args) {
  const std::string cmd = "mbpoll -m tcp -p " + std::to_string(port) + " -0 -1 -o 5 " + args + " 2>&1";
  MbpollRun r;
  FILE *p = ::popen(cmd.c_str(), "r");
  if (!p) return r;
  char buf[512];
  while (size_t n = std::fread(buf, 1, sizeof buf, p)) r.output.append(buf, n);
  const int st = ::pclose(p);
  r.status = WIFEXITED(st) ? WEXITSTATUS(st) : -1;
  return r;
}

// mbpoll's "[ref]: value" lines.
std::map<int, long> values(const std::string &output) {
  std::map<int, long> v;
  static const std::regex line(R"(\[(\d+)\]:\s+(-?\d+))");
  for (auto it = std::sregex_iterator(output.begin(), output.end(), line); it != std::sregex_iterator(); ++it)
    v[std::stoi((*it)[1])] = std::stol((*it)[2]);
  return v;
}

std::map<int, long> readInputs(int port, int first, int count) {
  const MbpollRun r = mbpoll(port, "-t 3 -r " + std::to_string(first) + " -c " + std::to_string(count) + " 127.0.0.1");
  EXPECT_EQ(r.status, 0) << r.output;
  return values(r.output);
}

// A libmodbus client connected to the server.
struct Client {
  explicit Client(int port) : ctx(modbus_new_tcp("127.0.0.1", port)) {
    modbus_set_response_timeout(ctx, 5, 0);
    connected = modbus_connect(ctx) == 0;
  }
  ~Client() {
    modbus_close(ctx);
    modbus_free(ctx);
  }
  Client(const Client &) = delete;
  Client &operator=(const Client &) = delete;

  // errno after a failed call, 0 after a successful one.
  int readInputs(int address, int count, uint16_t *out) {
    errno = 0;
    return modbus_read_input_registers(ctx, address, count, out) == count ? 0 : errno;
  }
  int readHolding(int address, int count, uint16_t *out) {
    errno = 0;
    return modbus_read_registers(ctx, address, count, out) == count ? 0 : errno;
  }
  int writeOne(int address, uint16_t value) {
    errno = 0;
    return modbus_write_register(ctx, address, value) == 1 ? 0 : errno;
  }
  int writeMany(int address, std::vector<uint16_t> v) {
    errno = 0;
    return modbus_write_registers(ctx, address, static_cast<int>(v.size()), v.data()) == static_cast<int>(v.size())
               ? 0
               : errno;
  }

  modbus_t *ctx;
  bool connected = false;
};

// A plain TCP socket to the server, optionally from another loopback source address.
int rawConnect(int port, const char *source = nullptr) {
  const int fd = ::socket(AF_INET, SOCK_STREAM | SOCK_CLOEXEC, 0);
  if (fd < 0) return -1;
  if (source) {
    sockaddr_in src{};
    src.sin_family = AF_INET;
    ::inet_pton(AF_INET, source, &src.sin_addr);
    if (::bind(fd, reinterpret_cast<sockaddr *>(&src), sizeof src) != 0) {
      ::close(fd);
      return -1;
    }
  }
  sockaddr_in addr{};
  addr.sin_family = AF_INET;
  addr.sin_port = htons(static_cast<uint16_t>(port));
  ::inet_pton(AF_INET, "127.0.0.1", &addr.sin_addr);
  if (::connect(fd, reinterpret_cast<sockaddr *>(&addr), sizeof addr) != 0) {
    ::close(fd);
    return -1;
  }
  return fd;
}

void sendAll(int fd, const std::vector<uint8_t> &bytes) {
  ASSERT_EQ(::send(fd, bytes.data(), bytes.size(), MSG_NOSIGNAL), static_cast<ssize_t>(bytes.size()));
}

// Waits up to `timeout` for bytes or the end; returns bytes read, 0 at EOF/reset, -1 when nothing came.
ssize_t recvWait(int fd, uint8_t *buf, size_t size, std::chrono::milliseconds timeout) {
  pollfd p{fd, POLLIN, 0};
  if (::poll(&p, 1, static_cast<int>(timeout.count())) <= 0) return -1;
  const ssize_t n = ::recv(fd, buf, size, 0);
  return n < 0 ? 0 : n; // ECONNRESET counts as closed
}

// Reads until the server closes the connection (true) or the timeout passes (false).
bool closedWithin(int fd, std::chrono::milliseconds timeout) {
  const auto end = std::chrono::steady_clock::now() + timeout;
  uint8_t buf[512];
  while (std::chrono::steady_clock::now() < end) {
    const auto left = std::chrono::duration_cast<std::chrono::milliseconds>(end - std::chrono::steady_clock::now());
    const ssize_t n = recvWait(fd, buf, sizeof buf, std::max(left, 1ms));
    if (n == 0) return true;
  }
  return false;
}

std::vector<uint8_t> readInputsFrame(uint16_t tid, uint16_t address, uint16_t count) {
  return {uint8_t(tid >> 8), uint8_t(tid), 0, 0, 0, 6, 1, 4, uint8_t(address >> 8), uint8_t(address),
          uint8_t(count >> 8), uint8_t(count)};
}

template <class Pred> bool eventually(Pred pred, std::chrono::milliseconds timeout = 5000ms) {
  const auto end = std::chrono::steady_clock::now() + timeout;
  while (!pred()) {
    if (std::chrono::steady_clock::now() > end) return false;
    std::this_thread::sleep_for(5ms);
  }
  return true;
}

class ModbusServerTest : public ::testing::Test {
protected:
  void startServer(ModbusConfig c = testConfig()) {
    // spdlog's registry before the server thread logs, as icid's main sets up logging before any thread:
    // built lazily by whichever thread logs first, its guard is checked in uninstrumented libspdlog, so
    // ThreadSanitizer would see no order between its construction and the other thread's reads.
    spdlog::default_logger();
    server_ = std::make_unique<ModbusServer>(plc_, std::move(c));
    server_->start();
    port_ = server_->port();
    ASSERT_GT(port_, 0);
  }
  void TearDown() override {
    if (server_) server_->stop();
  }

  FakePlc plc_;
  std::unique_ptr<ModbusServer> server_;
  int port_ = 0;
};

TEST_F(ModbusServerTest, MbpollRunsAScanCycle) {
  startServer();
  // The PLC's sequence: part id, then the command; then poll.
  MbpollRun r = mbpoll(port_, "-t 4 -r 1 127.0.0.1 0 1234");
  ASSERT_EQ(r.status, 0) << r.output;
  r = mbpoll(port_, "-t 4 -r 0 127.0.0.1 1");
  ASSERT_EQ(r.status, 0) << r.output;
  EXPECT_EQ(plc_.state(), 1);
  EXPECT_EQ(plc_.partId(), 1234u);

  auto in = readInputs(port_, 0, 14);
  ASSERT_EQ(in.size(), 14u);
  EXPECT_EQ(in[map::kInputState], 1);
  EXPECT_EQ(in[map::kInputAcceptedCommands], 1);
  EXPECT_EQ(in[map::kInputFaultCode], 0);
  EXPECT_EQ(in[map::kInputPartId], 0);
  EXPECT_EQ(in[map::kInputPartId + 1], 1234);
  EXPECT_EQ(in[map::kInputFramesAcquired], 1);
  EXPECT_EQ(in[map::kInputFramesAcquired + 1], 70000 - 65536);
  EXPECT_EQ(in[map::kInputFramesDropped + 1], 3);
  EXPECT_EQ(in[map::kInputTilesPublished + 1], 12);
  EXPECT_EQ(in[map::kInputMeanConfidence], 876);
  EXPECT_EQ(in[map::kInputCoverage], 991);

  r = mbpoll(port_, "-t 4 -r 0 127.0.0.1 2"); // stop
  ASSERT_EQ(r.status, 0) << r.output;
  in = readInputs(port_, 0, 25);
  ASSERT_EQ(in.size(), 25u);
  EXPECT_EQ(in[map::kInputState], 0);
  EXPECT_EQ(in[map::kInputAcceptedCommands], 2);
  EXPECT_EQ(in[map::kInputVerdict], 1);
  EXPECT_EQ(in[map::kInputCameraConnected], 1);
  EXPECT_EQ(in[map::kInputUptime], 1);
  EXPECT_EQ(in[map::kInputUptime + 1], 0x2345);
  EXPECT_EQ(in[map::kInputRejectedWrites + 1], 0);
  EXPECT_EQ(in[map::kInputLastResult], 0);
  EXPECT_EQ(in[map::kInputScansCompleted + 1], 1);
  EXPECT_EQ(in[map::kInputCpuTemperature], 0x8000); // no temperature file configured

  // Holding registers read back what was written.
  r = mbpoll(port_, "-t 4 -r 0 -c 4 127.0.0.1");
  ASSERT_EQ(r.status, 0) << r.output;
  auto h = values(r.output);
  EXPECT_EQ(h[0], 2);
  EXPECT_EQ(h[2], 1234);

  const auto s = server_->stats();
  EXPECT_EQ(s.commandsAccepted, 2u);
  EXPECT_GE(s.requests, 6u);
  EXPECT_EQ(s.exceptions[1] + s.exceptions[2] + s.exceptions[3] + s.exceptions[4], 0u);
}

TEST_F(ModbusServerTest, MbpollBadRequestsGetExceptions) {
  startServer();
  MbpollRun r = mbpoll(port_, "-t 3 -r 20 -c 10 127.0.0.1"); // 20..29: past input 24
  EXPECT_NE(r.status, 0);
  EXPECT_NE(r.output.find("Illegal data address"), std::string::npos) << r.output;
  r = mbpoll(port_, "-t 4 -r 4 127.0.0.1 1"); // holding 4 does not exist
  EXPECT_NE(r.output.find("Illegal data address"), std::string::npos) << r.output;
  r = mbpoll(port_, "-t 4 -r 0 127.0.0.1 7"); // no command 7
  EXPECT_NE(r.output.find("Illegal data value"), std::string::npos) << r.output;
  r = mbpoll(port_, "-t 4 -r 0 127.0.0.1 0");
  EXPECT_NE(r.output.find("Illegal data value"), std::string::npos) << r.output;
  r = mbpoll(port_, "-t 0 -r 0 127.0.0.1 1"); // a coil
  EXPECT_NE(r.output.find("Illegal function"), std::string::npos) << r.output;
  r = mbpoll(port_, "-t 1 -r 0 127.0.0.1"); // a discrete input
  EXPECT_NE(r.output.find("Illegal function"), std::string::npos) << r.output;

  // Start while scanning: rejected, counted, the new part id not latched.
  ASSERT_EQ(mbpoll(port_, "-t 4 -r 1 127.0.0.1 0 11").status, 0);
  ASSERT_EQ(mbpoll(port_, "-t 4 -r 0 127.0.0.1 1").status, 0);
  ASSERT_EQ(mbpoll(port_, "-t 4 -r 1 127.0.0.1 0 22").status, 0);
  r = mbpoll(port_, "-t 4 -r 0 127.0.0.1 1");
  EXPECT_NE(r.status, 0);
  EXPECT_NE(r.output.find("failure"), std::string::npos) << r.output;
  EXPECT_EQ(plc_.partId(), 11u);
  auto in = readInputs(port_, 0, 25);
  EXPECT_EQ(in[map::kInputState], 1);
  EXPECT_EQ(in[map::kInputPartId + 1], 11);
  EXPECT_EQ(in[map::kInputAcceptedCommands], 1);
  EXPECT_EQ(in[map::kInputRejectedWrites + 1], 3); // 7, 0, and the start
  EXPECT_EQ(in[map::kInputLastResult], static_cast<long>(PlcResult::WrongState));

  const auto s = server_->stats();
  EXPECT_EQ(s.writesRefused, 3u);
  EXPECT_EQ(s.exceptions[1], 2u);
  EXPECT_EQ(s.exceptions[2], 2u);
  EXPECT_EQ(s.exceptions[3], 2u);
  EXPECT_EQ(s.exceptions[4], 1u);
}

TEST_F(ModbusServerTest, LibmodbusClientSeesExactExceptionCodes) {
  startServer();
  Client c(port_);
  ASSERT_TRUE(c.connected);
  uint16_t regs[32] = {};
  EXPECT_EQ(c.readInputs(0, 25, regs), 0);
  EXPECT_EQ(c.readInputs(24, 1, regs), 0);
  EXPECT_EQ(c.readInputs(25, 1, regs), EMBXILADD);
  EXPECT_EQ(c.readInputs(10, 16, regs), EMBXILADD);
  EXPECT_EQ(c.readHolding(0, 4, regs), 0);
  EXPECT_EQ(c.readHolding(3, 2, regs), EMBXILADD);
  EXPECT_EQ(c.writeOne(4, 1), EMBXILADD);
  EXPECT_EQ(c.writeMany(2, {0, 0, 0}), EMBXILADD);
  EXPECT_EQ(c.writeOne(0, 5), EMBXILVAL);
  EXPECT_EQ(c.writeOne(3, 9), EMBXILVAL); // unknown recipe
  errno = 0;
  uint8_t bits[4];
  EXPECT_EQ(modbus_read_bits(c.ctx, 0, 1, bits), -1);
  EXPECT_EQ(errno, EMBXILFUN);
  errno = 0;
  EXPECT_EQ(modbus_write_bit(c.ctx, 0, 1), -1);
  EXPECT_EQ(errno, EMBXILFUN);

  // One write of holding 0..3: part id and recipe are taken with the command, as a whole.
  EXPECT_EQ(c.writeMany(0, {1, 0, 99, 7}), EMBXILVAL); // recipe 7 unknown: nothing stored, nothing started
  EXPECT_EQ(plc_.state(), 0);
  EXPECT_EQ(c.readHolding(0, 4, regs), 0);
  EXPECT_EQ(regs[2], 0);
  EXPECT_EQ(c.writeMany(0, {1, 1, 4321, 2}), 0);
  EXPECT_EQ(plc_.state(), 1);
  EXPECT_EQ(plc_.partId(), 65536u + 4321u);
  EXPECT_EQ(c.readInputs(map::kInputRecipe, 1, regs), 0);
  EXPECT_EQ(regs[0], 2);
  EXPECT_EQ(c.writeMany(0, {1, 0, 5, 0}), EMBXSFAIL); // already scanning: rejected whole
  EXPECT_EQ(plc_.partId(), 65536u + 4321u);
  EXPECT_EQ(c.readHolding(0, 4, regs), 0);
  EXPECT_EQ(regs[2], 4321);
  EXPECT_EQ(regs[3], 2);
  EXPECT_EQ(c.writeOne(0, 3), 0); // abort → fault
  EXPECT_EQ(c.readInputs(0, 4, regs), 0);
  EXPECT_EQ(regs[map::kInputState], 3);
  EXPECT_EQ(regs[map::kInputFaultCode], 8);
  EXPECT_EQ(c.writeOne(0, 1), EMBXSFAIL);
  EXPECT_EQ(c.writeOne(0, 4), 0); // reset
  EXPECT_EQ(plc_.state(), 0);
}

TEST_F(ModbusServerTest, MalformedRequestsOverRawTcp) {
  startServer();
  const int fd = rawConnect(port_);
  ASSERT_GE(fd, 0);
  uint8_t buf[300];
  // Quantity 0 → 03; two requests in one segment → two answers in order.
  std::vector<uint8_t> two = readInputsFrame(7, 0, 0);
  const auto second = readInputsFrame(8, 0, 2);
  two.insert(two.end(), second.begin(), second.end());
  sendAll(fd, two);
  size_t got = 0;
  while (got < 9 + 13) {
    const ssize_t n = recvWait(fd, buf + got, sizeof buf - got, 5000ms);
    ASSERT_GT(n, 0);
    got += static_cast<size_t>(n);
  }
  EXPECT_EQ(buf[1], 7);
  EXPECT_EQ(buf[7], 0x84);
  EXPECT_EQ(buf[8], 0x03);
  EXPECT_EQ(buf[9 + 1], 8);
  EXPECT_EQ(buf[9 + 7], 0x04);
  EXPECT_EQ(buf[9 + 8], 4); // byte count
  // A read with a PDU of the wrong length → 03, and the connection stays usable.
  sendAll(fd, {0, 9, 0, 0, 0, 5, 1, 4, 0, 0, 1});
  ASSERT_EQ(recvWait(fd, buf, sizeof buf, 5000ms), 9);
  EXPECT_EQ(buf[7], 0x84);
  EXPECT_EQ(buf[8], 0x03);
  // An unknown function code → 01.
  sendAll(fd, {0, 10, 0, 0, 0, 2, 1, 0x2b});
  ASSERT_EQ(recvWait(fd, buf, sizeof buf, 5000ms), 9);
  EXPECT_EQ(buf[7], 0x2b | 0x80);
  EXPECT_EQ(buf[8], 0x01);
  ::close(fd);
}

TEST_F(ModbusServerTest, GarbageAndHalfOpenClientsDoNotDisturbAPoller) {
  ModbusConfig cfg = testConfig();
  cfg.clientTimeoutS = 1.0;
  cfg.requestTimeoutMs = 300;
  startServer(cfg);

  std::atomic<int> answered{0}, failed{0};
  std::thread poller([&] {
    Client c(port_);
    if (!c.connected) {
      failed = 20;
      return;
    }
    uint16_t regs[14];
    for (int i = 0; i < 20; ++i) { // 10 Hz for 2 s
      (c.readInputs(0, 14, regs) == 0 ? answered : failed)++;
      std::this_thread::sleep_for(100ms);
    }
  });

  const int silent = rawConnect(port_);  // connects, sends nothing
  const int half = rawConnect(port_);    // half a frame, then nothing
  const int garbage = rawConnect(port_); // not Modbus TCP at all
  ASSERT_GE(silent, 0);
  ASSERT_GE(half, 0);
  ASSERT_GE(garbage, 0);
  sendAll(half, {0, 1, 0, 0, 0});
  const std::string http = "GET / HTTP/1.1\r\nHost: icid\r\n\r\n";
  sendAll(garbage, std::vector<uint8_t>(http.begin(), http.end()));

  EXPECT_TRUE(closedWithin(garbage, 5000ms));
  EXPECT_TRUE(closedWithin(half, 5000ms));   // request timeout
  EXPECT_TRUE(closedWithin(silent, 5000ms)); // idle timeout
  poller.join();
  EXPECT_EQ(answered.load(), 20);
  EXPECT_EQ(failed.load(), 0);

  const auto s = server_->stats();
  EXPECT_EQ(s.clientsBadFrames, 1u);
  EXPECT_GE(s.clientsTimedOut, 2u);
  ::close(silent);
  ::close(half);
  ::close(garbage);
}

TEST_F(ModbusServerTest, AClosedConnectionWithHalfARequestExecutesNothing) {
  startServer();
  const int fd = rawConnect(port_);
  ASSERT_GE(fd, 0);
  sendAll(fd, {0, 1, 0, 0, 0, 6, 1, 6, 0, 0, 0}); // write holding 0 = 1, missing the value's last byte
  ::close(fd);
  EXPECT_TRUE(eventually([&] { return server_->stats().clientsConnected == 0 && server_->stats().clientsAccepted == 1; }));
  EXPECT_EQ(plc_.state(), 0);
  EXPECT_EQ(server_->stats().requests, 0u);
}

TEST_F(ModbusServerTest, TwentyClientsAtOnce) {
  ModbusConfig cfg = testConfig();
  cfg.maxClients = 20;
  startServer(cfg);
  std::vector<std::unique_ptr<Client>> clients;
  for (int i = 0; i < 20; ++i) {
    clients.push_back(std::make_unique<Client>(port_));
    ASSERT_TRUE(clients.back()->connected);
  }
  std::vector<std::thread> threads;
  std::atomic<int> ok{0};
  for (auto &c : clients)
    threads.emplace_back([&ok, client = c.get()] {
      uint16_t regs[25];
      for (int k = 0; k < 10; ++k)
        if (client->readInputs(0, 25, regs) == 0 && regs[map::kInputUptime + 1] == 0x2345) ++ok;
    });
  for (auto &t : threads) t.join();
  EXPECT_EQ(ok.load(), 200);
  EXPECT_EQ(server_->stats().clientsConnected, 20u);

  // The 21st is accepted and closed at once; the others keep being served.
  const int extra = rawConnect(port_);
  ASSERT_GE(extra, 0);
  EXPECT_TRUE(closedWithin(extra, 5000ms));
  ::close(extra);
  EXPECT_EQ(server_->stats().clientsRefused, 1u);
  uint16_t regs[1];
  EXPECT_EQ(clients[0]->readInputs(0, 1, regs), 0);
  EXPECT_EQ(clients[19]->readInputs(0, 1, regs), 0);
}

TEST_F(ModbusServerTest, AllowlistRefusesOtherSources) {
  ModbusConfig cfg = testConfig();
  cfg.allow = {"127.0.0.1"};
  startServer(cfg);
  const int other = rawConnect(port_, "127.0.0.2");
  ASSERT_GE(other, 0) << "cannot bind 127.0.0.2 (loopback answers for 127/8)";
  (void)::send(other, readInputsFrame(1, 0, 1).data(), 12, MSG_NOSIGNAL);
  EXPECT_TRUE(closedWithin(other, 5000ms));
  ::close(other);
  EXPECT_EQ(server_->stats().clientsDenied, 1u);
  EXPECT_EQ(server_->stats().requests, 0u);

  Client ok(port_); // from 127.0.0.1
  ASSERT_TRUE(ok.connected);
  uint16_t regs[1];
  EXPECT_EQ(ok.readInputs(0, 1, regs), 0);
}

TEST_F(ModbusServerTest, AllowlistCidrAdmitsTheWholeNet) {
  ModbusConfig cfg = testConfig();
  cfg.allow = {"10.1.2.3", "127.0.0.0/8"};
  startServer(cfg);
  const int fd = rawConnect(port_, "127.0.0.2");
  ASSERT_GE(fd, 0);
  sendAll(fd, readInputsFrame(1, 0, 1));
  uint8_t buf[64];
  EXPECT_EQ(recvWait(fd, buf, sizeof buf, 5000ms), 11);
  ::close(fd);
  EXPECT_EQ(server_->stats().clientsDenied, 0u);
}

TEST_F(ModbusServerTest, HeartbeatAdvances) {
  startServer();
  Client c(port_);
  ASSERT_TRUE(c.connected);
  uint16_t first = 0, now = 0;
  ASSERT_EQ(c.readInputs(map::kInputHeartbeat, 1, &first), 0);
  EXPECT_TRUE(eventually(
      [&] { return c.readInputs(map::kInputHeartbeat, 1, &now) == 0 && now != first; }, 5000ms));
}

TEST_F(ModbusServerTest, CpuTemperatureFromTheThermalZone) {
  test::TempDir dir("modbus_temp");
  const auto path = dir.path() / "temp";
  std::ofstream(path) << "45678\n";
  ModbusConfig cfg = testConfig();
  cfg.cpuTemperaturePath = path.string();
  startServer(cfg);
  Client c(port_);
  ASSERT_TRUE(c.connected);
  uint16_t t = 0;
  ASSERT_EQ(c.readInputs(map::kInputCpuTemperature, 1, &t), 0);
  EXPECT_EQ(t, 457);
  server_->stop();

  std::ofstream(path) << "-5000\n";
  startServer(cfg);
  Client c2(port_);
  ASSERT_EQ(c2.readInputs(map::kInputCpuTemperature, 1, &t), 0);
  EXPECT_EQ(static_cast<int16_t>(t), -50);
}

TEST_F(ModbusServerTest, StopReturnsWithClientsConnected) {
  startServer();
  Client a(port_), b(port_);
  ASSERT_TRUE(a.connected && b.connected);
  const int half = rawConnect(port_);
  sendAll(half, {0, 1, 0});
  uint16_t r;
  ASSERT_EQ(a.readInputs(0, 1, &r), 0);
  server_->stop();
  EXPECT_FALSE(server_->running());
  EXPECT_NE(a.readInputs(0, 1, &r), 0);
  ::close(half);
  server_->stop(); // idempotent
}

TEST_F(ModbusServerTest, BindsEveryInterface) {
  ModbusConfig cfg = testConfig();
  cfg.bind = "0.0.0.0";
  startServer(cfg);
  Client c(port_);
  ASSERT_TRUE(c.connected);
  uint16_t r = 0;
  EXPECT_EQ(c.readInputs(map::kInputCameraConnected, 1, &r), 0);
  EXPECT_EQ(r, 1);
}

TEST_F(ModbusServerTest, PortInUseIsAnError) {
  startServer();
  ModbusConfig cfg = testConfig();
  cfg.port = port_;
  ModbusServer second(plc_, cfg);
  try {
    second.start();
    FAIL() << "a second server on port " << port_ << " started";
  } catch (const ModbusError &e) {
    EXPECT_NE(std::string(e.what()).find("in use"), std::string::npos) << e.what();
  }
}

// ModbusRequestHandler: the server's request logic, driven without sockets (as tests/fuzz/fuzz_modbus.cpp does).
std::vector<uint8_t> handleBytes(ModbusRequestHandler &h, std::vector<uint8_t> request) {
  ModbusRequestHandler::Reply reply{};
  const size_t n = h.handle(request, reply);
  return {reply.begin(), reply.begin() + static_cast<std::ptrdiff_t>(n)};
}

TEST(ModbusRequestHandlerTest, AnswersRequestsWithoutASocket) {
  FakePlc plc;
  ModbusRequestCounters counters;
  ModbusRequestHandler h(plc, counters, "");
  // Write part id 0x00010002 and recipe 2 (16), then start (06): replies echo the address and quantity/value.
  EXPECT_EQ(handleBytes(h, {0, 7, 0, 0, 0, 13, 5, 16, 0, 1, 0, 3, 6, 0, 1, 0, 2, 0, 2}),
            (std::vector<uint8_t>{0, 7, 0, 0, 0, 6, 5, 16, 0, 1, 0, 3}));
  EXPECT_EQ(handleBytes(h, {0, 8, 0, 0, 0, 6, 5, 6, 0, 0, 0, 1}), (std::vector<uint8_t>{0, 8, 0, 0, 0, 6, 5, 6, 0, 0, 0, 1}));
  EXPECT_EQ(plc.state(), 1);
  EXPECT_EQ(plc.partId(), 0x00010002u);
  // Input 0 (state: scanning) and 4–5 (part id).
  EXPECT_EQ(handleBytes(h, {0, 9, 0, 0, 0, 6, 5, 4, 0, 0, 0, 1}), (std::vector<uint8_t>{0, 9, 0, 0, 0, 5, 5, 4, 2, 0, 1}));
  EXPECT_EQ(handleBytes(h, {0, 9, 0, 0, 0, 6, 5, 4, 0, 4, 0, 2}),
            (std::vector<uint8_t>{0, 9, 0, 0, 0, 7, 5, 4, 4, 0, 1, 0, 2}));
  // Start again: refused (04), and the holding registers keep what they had.
  EXPECT_EQ(handleBytes(h, {0, 10, 0, 0, 0, 13, 5, 16, 0, 0, 0, 3, 6, 0, 1, 0, 9, 0, 9}),
            (std::vector<uint8_t>{0, 10, 0, 0, 0, 3, 5, 0x90, 4}));
  EXPECT_EQ(handleBytes(h, {0, 11, 0, 0, 0, 6, 5, 3, 0, 0, 0, 4}),
            (std::vector<uint8_t>{0, 11, 0, 0, 0, 11, 5, 3, 8, 0, 1, 0, 1, 0, 2, 0, 2}));
  // Coils: illegal function; a read past the map: illegal address.
  EXPECT_EQ(handleBytes(h, {0, 12, 0, 0, 0, 6, 5, 1, 0, 0, 0, 1}), (std::vector<uint8_t>{0, 12, 0, 0, 0, 3, 5, 0x81, 1}));
  EXPECT_EQ(handleBytes(h, {0, 13, 0, 0, 0, 6, 5, 4, 0, 24, 0, 2}), (std::vector<uint8_t>{0, 13, 0, 0, 0, 3, 5, 0x84, 2}));
  EXPECT_EQ(counters.requests, 8u);
  EXPECT_EQ(counters.commandsAccepted, 1u);
  EXPECT_EQ(counters.writesRefused, 1u);
  EXPECT_EQ(counters.exceptions[1] + counters.exceptions[2] + counters.exceptions[4], 3u);
}

TEST(ModbusRequestHandlerTest, BytesThatAreNotOneRequestGetNoReply) {
  FakePlc plc;
  ModbusRequestCounters counters;
  ModbusRequestHandler h(plc, counters, "");
  EXPECT_TRUE(handleBytes(h, {}).empty());
  EXPECT_TRUE(handleBytes(h, {0, 1, 0, 0, 0, 1, 5}).empty());                 // no function code
  EXPECT_TRUE(handleBytes(h, {0, 1, 0, 1, 0, 6, 5, 3, 0, 0, 0, 1}).empty());  // protocol id 1
  EXPECT_TRUE(handleBytes(h, {0, 1, 0, 0, 0, 7, 5, 3, 0, 0, 0, 1}).empty());  // length field one too many
  EXPECT_TRUE(handleBytes(h, std::vector<uint8_t>(300, 0)).empty());          // longer than any ADU
  EXPECT_EQ(counters.requests, 0u);
}

TEST(ModbusConfigTest, SchemaDeclaresTheKeys) {
  ModbusConfig cfg;
  config::Schema schema;
  declareModbusConfig(schema, &cfg);
  schema.load(config::parseYaml("modbus:\n  bind: 0.0.0.0\n  port: 1503\n  allow: [192.168.10.0/24, 10.0.0.7]\n"
                                "  max_clients: 4\n  client_timeout_s: 5\n  enabled: false\n",
                                "test.yaml"),
              "test.yaml");
  EXPECT_EQ(cfg.bind, "0.0.0.0");
  EXPECT_EQ(cfg.port, 1503);
  ASSERT_EQ(cfg.allow.size(), 2u);
  EXPECT_EQ(cfg.maxClients, 4);
  EXPECT_DOUBLE_EQ(cfg.clientTimeoutS, 5.0);
  EXPECT_FALSE(cfg.enabled);
  EXPECT_NO_THROW(validateModbusConfig(cfg));
  EXPECT_THROW(schema.load(config::parseYaml("modbus:\n  port: 70000\n", "t.yaml"), "t.yaml"), config::ConfigError);

  ModbusConfig defaults;
  EXPECT_EQ(defaults.bind, "127.0.0.1");
  EXPECT_EQ(defaults.port, 1502);
  EXPECT_TRUE(defaults.enabled);
  EXPECT_TRUE(defaults.allow.empty());
}

TEST(ModbusConfigTest, ValidationNamesTheBadEntry) {
  ModbusConfig cfg;
  cfg.bind = "localhost";
  try {
    validateModbusConfig(cfg);
    FAIL();
  } catch (const config::ConfigError &e) {
    EXPECT_NE(std::string(e.what()).find("modbus.bind"), std::string::npos) << e.what();
  }
  cfg.bind = "127.0.0.1";
  cfg.allow = {"10.0.0.1", "10.0.0.0/33"};
  try {
    validateModbusConfig(cfg);
    FAIL();
  } catch (const config::ConfigError &e) {
    EXPECT_NE(std::string(e.what()).find("modbus.allow[1]"), std::string::npos) << e.what();
  }
}

TEST(ModbusConfigTest, Ipv4Nets) {
  Ipv4Net n;
  ASSERT_TRUE(parseIpv4Net("192.168.10.77/24", &n));
  EXPECT_TRUE(n.matches(0xC0A80A01));
  EXPECT_FALSE(n.matches(0xC0A80B01));
  ASSERT_TRUE(parseIpv4Net("0.0.0.0/0", &n));
  EXPECT_TRUE(n.matches(0x01020304));
  ASSERT_TRUE(parseIpv4Net("10.0.0.5", &n));
  EXPECT_TRUE(n.matches(0x0A000005));
  EXPECT_FALSE(n.matches(0x0A000006));
  for (const char *bad : {"", "10.0.0", "10.0.0.1/", "10.0.0.1/-1", "10.0.0.1/8x", "host", "::1", "10.0.0.1/40"})
    EXPECT_FALSE(parseIpv4Net(bad, &n)) << bad;
}

} // namespace
} // namespace ici
