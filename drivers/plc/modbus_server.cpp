#include "drivers/plc/modbus_server.h"

#include <pthread.h>
#include <arpa/inet.h>
#include <fcntl.h>
#include <netinet/in.h>
#include <netinet/tcp.h>
#include <poll.h>
#include <sys/eventfd.h>
#include <sys/socket.h>
#include <unistd.h>

#include <algorithm>
#include <cerrno>
#include <charconv>
#include <chrono>
#include <cmath>
#include <cstring>
#include <optional>
#include <system_error>

#include <modbus.h>
#include <fmt/ranges.h>
#include <spdlog/spdlog.h>

namespace ici {
namespace {

using Clock = std::chrono::steady_clock;
namespace map = modbus_map;

constexpr size_t kMbapBytes = ModbusRequestHandler::kMbapBytes;
constexpr size_t kMaxAduBytes = ModbusRequestHandler::kMaxAduBytes;
constexpr size_t kClientBufferBytes = 2 * kMaxAduBytes;
// Answer at most this many requests of one client per poll round, so a client pipelining requests
// cannot starve the others.
constexpr int kMaxRequestsPerRound = 16;
constexpr int kMaxAcceptsPerRound = 64;
constexpr int kListenBacklog = 64;
constexpr int64_t kMaxPollMs = 3'600'000;
constexpr auto kHeartbeatPeriod = std::chrono::milliseconds(500);
constexpr auto kTemperaturePeriod = std::chrono::seconds(1); // re-read the thermal zone at most this often
constexpr auto kAcceptBackoff = std::chrono::milliseconds(100);
constexpr uint16_t kMaxReadRegisters = 125; // Modbus spec quantities
constexpr uint16_t kMaxWriteRegisters = 123;

std::string errnoText(int err) { return std::error_code(err, std::generic_category()).message(); }

uint16_t be16(const uint8_t *p) { return static_cast<uint16_t>((p[0] << 8) | p[1]); }
void putBe16(uint8_t *p, uint16_t v) {
  p[0] = static_cast<uint8_t>(v >> 8);
  p[1] = static_cast<uint8_t>(v);
}

// The reply's MBAP header: the request's transaction and unit id, the length of the reply's PDU + 1.
size_t finishReply(const uint8_t *adu, size_t pduBytes, ModbusRequestHandler::Reply &reply) {
  reply[0] = adu[0];
  reply[1] = adu[1];
  putBe16(&reply[2], 0);
  putBe16(&reply[4], static_cast<uint16_t>(pduBytes + 1));
  reply[6] = adu[6];
  return kMbapBytes + pduBytes;
}


} // namespace

bool parseIpv4Net(const std::string &text, Ipv4Net *out) {
  const size_t slash = text.find('/');
  const std::string host = text.substr(0, slash);
  in_addr a{};
  if (host.empty() || ::inet_pton(AF_INET, host.c_str(), &a) != 1) return false;
  int bits = 32;
  if (slash != std::string::npos) {
    const char *b = text.data() + slash + 1, *e = text.data() + text.size();
    const auto r = std::from_chars(b, e, bits);
    if (b == e || r.ec != std::errc() || r.ptr != e || bits < 0 || bits > 32) return false;
  }
  const uint32_t mask = bits == 0 ? 0u : ~uint32_t{0} << (32 - bits);
  out->mask = mask;
  out->address = ntohl(a.s_addr) & mask;
  return true;
}

void declareModbusConfig(config::Schema &s, ModbusConfig *c, const std::string &prefix) {
  const std::string k = prefix.empty() ? "" : prefix + ".";
  s.boolean(k + "enabled", &c->enabled, "serve the PLC over Modbus TCP (docs/modbus.md)");
  s.text(k + "bind", &c->bind, {}, "IPv4 address the Modbus TCP server listens on; 0.0.0.0 = every interface");
  s.integer(k + "port", &c->port, 0, 65535, "Modbus TCP port; 0 = any free port");
  s.texts(k + "allow", &c->allow, 256,
          "IPv4 addresses or CIDRs (\"192.168.10.0/24\") of the PLCs that may connect; empty = anyone who can "
          "reach the bind address");
  s.integer(k + "max_clients", &c->maxClients, 1, 1024, "Modbus clients served at once; a further one is closed");
  s.number(k + "client_timeout_s", &c->clientTimeoutS, 0.01, 86400,
           "a client sending no complete request for this long is closed");
  s.integer(k + "request_timeout_ms", &c->requestTimeoutMs, 1, 600000,
            "a request begun must be complete within this, else the client is closed");
  s.text(k + "cpu_temperature_path", &c->cpuTemperaturePath, {},
         "file with the CPU temperature in millidegrees Celsius (input register 24); empty = none");
}

void validateModbusConfig(const ModbusConfig &c, const std::string &prefix) {
  const std::string k = prefix.empty() ? "" : prefix + ".";
  in_addr a{};
  if (::inet_pton(AF_INET, c.bind.c_str(), &a) != 1)
    throw config::ConfigError(
        fmt::format("{}bind: '{}' is not an IPv4 address (expected a.b.c.d, e.g. 127.0.0.1)", k, c.bind));
  for (size_t i = 0; i < c.allow.size(); ++i) {
    Ipv4Net net;
    if (!parseIpv4Net(c.allow[i], &net))
      throw config::ConfigError(fmt::format("{}allow[{}]: '{}' is not an IPv4 address or CIDR (expected a.b.c.d or "
                                            "a.b.c.d/n with n 0..32)",
                                            k, i, c.allow[i]));
  }
}

ModbusRequestHandler::ModbusRequestHandler(PlcHandler &handler, ModbusRequestCounters &counters,
                                           std::string cpuTemperaturePath)
    : handler_(handler), counters_(counters), cpuTemperaturePath_(std::move(cpuTemperaturePath)),
      started_(Clock::now()) {}

size_t ModbusRequestHandler::handle(std::span<const uint8_t> request, Reply &reply, std::string_view peer) {
  const size_t total = request.size();
  if (total < kMbapBytes + 1 || total > kMaxAduBytes) return 0;
  const uint8_t *adu = request.data();
  if (be16(adu + 2) != 0 || 6 + size_t{be16(adu + 4)} != total) return 0;
  counters_.requests.fetch_add(1, std::memory_order_relaxed);
  const uint8_t *pdu = adu + kMbapBytes;
  const size_t pduLen = total - kMbapBytes;
  switch (pdu[0]) {
  case MODBUS_FC_READ_HOLDING_REGISTERS:
  case MODBUS_FC_READ_INPUT_REGISTERS: {
    if (pduLen != 5) return exception(adu, MODBUS_EXCEPTION_ILLEGAL_DATA_VALUE, reply);
    const uint16_t address = be16(pdu + 1), count = be16(pdu + 3);
    const bool input = pdu[0] == MODBUS_FC_READ_INPUT_REGISTERS;
    if (count < 1 || count > kMaxReadRegisters) return exception(adu, MODBUS_EXCEPTION_ILLEGAL_DATA_VALUE, reply);
    if (address + count > (input ? map::kInputCount : map::kHoldingCount))
      return exception(adu, MODBUS_EXCEPTION_ILLEGAL_DATA_ADDRESS, reply);
    if (input && !refreshInputs()) return exception(adu, MODBUS_EXCEPTION_SLAVE_OR_SERVER_FAILURE, reply);
    const uint16_t *registers = input ? input_.data() : holding_.data();
    uint8_t *out = reply.data() + kMbapBytes;
    out[0] = pdu[0];
    out[1] = static_cast<uint8_t>(2 * count);
    for (uint16_t i = 0; i < count; ++i) putBe16(out + 2 + 2 * i, registers[address + i]);
    return finishReply(adu, 2 + 2 * size_t{count}, reply);
  }
  case MODBUS_FC_WRITE_SINGLE_REGISTER: {
    if (pduLen != 5) return exception(adu, MODBUS_EXCEPTION_ILLEGAL_DATA_VALUE, reply);
    const uint16_t address = be16(pdu + 1);
    const uint16_t value = be16(pdu + 3);
    if (address >= map::kHoldingCount) return exception(adu, MODBUS_EXCEPTION_ILLEGAL_DATA_ADDRESS, reply);
    return write(adu, address, &value, 1, reply, peer);
  }
  case MODBUS_FC_WRITE_MULTIPLE_REGISTERS: {
    const uint16_t address = pduLen >= 6 ? be16(pdu + 1) : 0, count = pduLen >= 6 ? be16(pdu + 3) : 0;
    const size_t bytes = pduLen >= 6 ? pdu[5] : 0;
    if (pduLen < 6 || count < 1 || count > kMaxWriteRegisters || bytes != 2u * count || pduLen != 6 + bytes)
      return exception(adu, MODBUS_EXCEPTION_ILLEGAL_DATA_VALUE, reply);
    if (address + count > map::kHoldingCount) return exception(adu, MODBUS_EXCEPTION_ILLEGAL_DATA_ADDRESS, reply);
    std::array<uint16_t, map::kHoldingCount> values{};
    for (uint16_t i = 0; i < count; ++i) values[i] = be16(pdu + 6 + 2 * i);
    return write(adu, address, values.data(), count, reply, peer);
  }
  default: // coils, discrete inputs, diagnostics, ...: this server has holding and input registers only
    return exception(adu, MODBUS_EXCEPTION_ILLEGAL_FUNCTION, reply);
  }
}

size_t ModbusRequestHandler::exception(const uint8_t *adu, uint8_t code, Reply &reply) {
  counters_.exceptions[code].fetch_add(1, std::memory_order_relaxed);
  reply[kMbapBytes] = static_cast<uint8_t>(adu[kMbapBytes] | 0x80);
  reply[kMbapBytes + 1] = code;
  return finishReply(adu, 2, reply);
}

// A write to holding registers [address, address + count): checked and executed as a whole, and
// stored only when nothing refused it, so an exception answer always means "no effect".
size_t ModbusRequestHandler::write(const uint8_t *adu, uint16_t address, const uint16_t *values, uint16_t count,
                                   Reply &reply, std::string_view peer) {
  std::array<uint16_t, map::kHoldingCount> next = holding_;
  std::copy_n(values, count, next.begin() + address);
  const bool hasCommand = address == map::kHoldingCommand;
  const bool hasRecipe = address + count > map::kHoldingRecipe;
  const uint16_t command = next[map::kHoldingCommand];
  const uint16_t recipe = next[map::kHoldingRecipe];

  PlcCommandResult result;
  try {
    if (hasCommand && (command < 1 || command > 4)) {
      result = PlcCommandResult::rejected(PlcResult::IllegalCommand, fmt::format("command {} is not 1..4", command));
    } else if ((hasRecipe || (hasCommand && command == uint16_t(PlcCommand::Start))) && !handler_.recipeExists(recipe)) {
      result = PlcCommandResult::rejected(PlcResult::UnknownRecipe, fmt::format("no recipe {}", recipe));
    } else if (hasCommand) {
      result = execute(static_cast<PlcCommand>(command),
                       (uint32_t{next[map::kHoldingPartIdHigh]} << 16) | next[map::kHoldingPartIdLow], recipe);
    }
  } catch (const std::exception &e) {
    result = PlcCommandResult::rejected(PlcResult::Internal, e.what());
  } catch (...) {
    result = PlcCommandResult::rejected(PlcResult::Internal, "unknown exception");
  }
  lastResult_ = result.result;
  if (!result.ok()) {
    counters_.writesRefused.fetch_add(1, std::memory_order_relaxed);
    spdlog::info("modbus: {}: write of holding {}..{} refused: {}", peer, address, address + count - 1,
                 result.error.empty() ? "rejected" : result.error);
    const bool badValue = result.result == PlcResult::IllegalCommand || result.result == PlcResult::UnknownRecipe;
    return exception(adu, badValue ? MODBUS_EXCEPTION_ILLEGAL_DATA_VALUE : MODBUS_EXCEPTION_SLAVE_OR_SERVER_FAILURE,
                     reply);
  }
  if (hasCommand) counters_.commandsAccepted.fetch_add(1, std::memory_order_relaxed);
  holding_ = next;
  // The reply echoes the function code and address, then the value (06) or the quantity (16).
  const uint8_t *pdu = adu + kMbapBytes;
  std::copy_n(pdu, 5, reply.data() + kMbapBytes);
  return finishReply(adu, 5, reply);
}

PlcCommandResult ModbusRequestHandler::execute(PlcCommand command, uint32_t partId, uint16_t recipe) {
  switch (command) {
  case PlcCommand::Start: return handler_.start(partId, recipe);
  case PlcCommand::Stop: return handler_.stop();
  case PlcCommand::Abort: return handler_.abort();
  case PlcCommand::Reset: return handler_.reset();
  }
  return PlcCommandResult::rejected(PlcResult::IllegalCommand);
}

bool ModbusRequestHandler::refreshInputs() {
  PlcSnapshot p;
  try {
    p = handler_.snapshot();
  } catch (const std::exception &e) {
    spdlog::error("modbus: snapshot: {}", e.what());
    return false;
  } catch (...) {
    spdlog::error("modbus: snapshot: unknown exception");
    return false;
  }
  uint16_t *r = input_.data();
  auto put32 = [r](uint16_t at, uint64_t v) { // low 32 bits, high word first
    r[at] = static_cast<uint16_t>(v >> 16);
    r[at + 1] = static_cast<uint16_t>(v);
  };
  const auto now = Clock::now();
  r[map::kInputState] = static_cast<uint16_t>(p.state);
  r[map::kInputHeartbeat] = static_cast<uint16_t>((now - started_) / kHeartbeatPeriod);
  r[map::kInputAcceptedCommands] = static_cast<uint16_t>(p.acceptedCommands);
  r[map::kInputFaultCode] = p.faultCode;
  put32(map::kInputPartId, p.partId);
  put32(map::kInputFramesAcquired, p.framesAcquired);
  put32(map::kInputFramesDropped, p.framesDropped);
  put32(map::kInputTilesPublished, p.tilesPublished);
  r[map::kInputMeanConfidence] = p.meanConfidenceMilli;
  r[map::kInputCoverage] = p.coveragePermille;
  r[map::kInputVerdict] = p.verdict;
  r[map::kInputCameraConnected] = p.cameraConnected ? 1 : 0;
  put32(map::kInputUptime, p.uptimeS);
  put32(map::kInputRejectedWrites, counters_.writesRefused.load(std::memory_order_relaxed));
  r[map::kInputLastResult] = static_cast<uint16_t>(lastResult_);
  put32(map::kInputScansCompleted, p.scansCompleted);
  r[map::kInputRecipe] = p.recipe;
  r[map::kInputCpuTemperature] = cpuTemperature(now);
  return true;
}

// ×10 °C as int16 in a uint16, or kTemperatureUnknown; read without allocating, at most once per period.
uint16_t ModbusRequestHandler::cpuTemperature(Clock::time_point now) {
  if (temperatureReadAt_ && now - *temperatureReadAt_ < kTemperaturePeriod) return temperature_;
  temperatureReadAt_ = now;
  temperature_ = map::kTemperatureUnknown;
  if (cpuTemperaturePath_.empty()) return temperature_;
  const int fd = ::open(cpuTemperaturePath_.c_str(), O_RDONLY | O_CLOEXEC);
  if (fd < 0) return temperature_;
  char text[32];
  const ssize_t n = ::read(fd, text, sizeof text - 1);
  ::close(fd);
  if (n <= 0) return temperature_;
  const char *end = text + n;
  while (end > text && (end[-1] == '\n' || end[-1] == ' ')) --end;
  long milli = 0;
  const auto res = std::from_chars(text, end, milli);
  if (res.ec != std::errc() || res.ptr != end || text == end) return temperature_;
  const long tenths = std::lround(static_cast<double>(milli) / 100.0);
  if (tenths < -32767 || tenths > 32767) return temperature_;
  temperature_ = static_cast<uint16_t>(static_cast<int16_t>(tenths));
  return temperature_;
}

// The server's thread: one poll() over the wake eventfd, the listening socket and every client.
// Owns the request handler (the registers) and the clients; frames each client's byte stream into
// requests and sends the handler's replies.
class ModbusServer::Loop {
public:
  explicit Loop(ModbusServer &server)
      : s_(server), handler_(server.handler_, server.requestCounters_, server.config_.cpuTemperaturePath) {
    const auto cap = static_cast<size_t>(s_.config_.maxClients);
    clients_.reserve(cap);
    fds_.reserve(cap + 2);
    idleTimeout_ = std::chrono::duration_cast<Clock::duration>(std::chrono::duration<double>(s_.config_.clientTimeoutS));
    requestTimeout_ = std::chrono::milliseconds(s_.config_.requestTimeoutMs);
  }

  void run() {
    while (true) {
      const auto now = Clock::now();
      const bool accepting = now >= acceptPausedUntil_;
      fds_.clear();
      fds_.push_back({s_.wakeFd_, POLLIN, 0});
      fds_.push_back({accepting ? s_.listenFd_ : -1, POLLIN, 0});
      for (const Client &c : clients_) fds_.push_back({c.fd, POLLIN, 0});
      if (::poll(fds_.data(), fds_.size(), pollTimeoutMs(now, accepting)) < 0) {
        if (errno == EINTR) continue;
        spdlog::error("modbus: poll: {}", errnoText(errno));
        std::this_thread::sleep_for(kAcceptBackoff); // ENOMEM: wait for memory rather than spin
        continue;
      }
      if (fds_[0].revents != 0) break; // stop()

      const auto t = Clock::now();
      for (size_t i = 0; i < clients_.size(); ++i) {
        Client &c = clients_[i];
        if (fds_[i + 2].revents != 0 || pending(c)) service(c, t);
        if (c.fd >= 0 && t >= c.deadline()) {
          s_.clientsTimedOut_.fetch_add(1, std::memory_order_relaxed);
          spdlog::info("modbus: closing {}: {}", c.peer, c.len > 0 ? "request not completed in time" : "idle");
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
  struct Client {
    int fd = -1;
    char peer[INET_ADDRSTRLEN + 8] = {}; // "a.b.c.d:port", for the log
    std::array<uint8_t, kClientBufferBytes> buf{};
    size_t len = 0;                   // bytes of buf received, not yet answered
    Clock::time_point idleDeadline;   // last complete request + idle timeout
    Clock::time_point requestDeadline; // first byte of the pending request + request timeout (when len > 0)

    [[nodiscard]] Clock::time_point deadline() const {
      return len > 0 ? std::min(idleDeadline, requestDeadline) : idleDeadline;
    }
  };

  int pollTimeoutMs(Clock::time_point now, bool accepting) const {
    std::optional<Clock::time_point> next;
    if (!accepting) next = acceptPausedUntil_;
    for (const Client &c : clients_) {
      if (pending(c)) return 0;
      if (!next || c.deadline() < *next) next = c.deadline();
    }
    if (!next) return -1;
    if (*next <= now) return 0;
    const auto ms = std::chrono::ceil<std::chrono::milliseconds>(*next - now).count();
    return static_cast<int>(std::min<int64_t>(ms, kMaxPollMs));
  }

  // A complete request (or bytes that cannot begin one) is waiting in the buffer.
  static bool pending(const Client &c) {
    if (c.fd < 0 || c.len < kMbapBytes) return false;
    const uint16_t protocol = be16(c.buf.data() + 2), length = be16(c.buf.data() + 4);
    return protocol != 0 || length < 2 || length > kMaxAduBytes - 6 || c.len >= 6 + size_t{length};
  }

  void service(Client &c, Clock::time_point now) {
    int answered = 0;
    while (c.fd >= 0) {
      answerBuffered(c, now, answered);
      // Leave the rest for the next round (poll() does not wait while a request is buffered).
      if (c.fd < 0 || answered >= kMaxRequestsPerRound || c.len == c.buf.size()) return;
      const ssize_t n = ::recv(c.fd, c.buf.data() + c.len, c.buf.size() - c.len, MSG_DONTWAIT);
      if (n == 0) { // the client closed; a request it left incomplete is never executed
        closeClient(c);
        return;
      }
      if (n < 0) {
        if (errno == EINTR) continue;
        if (errno != EAGAIN && errno != EWOULDBLOCK) closeClient(c);
        return;
      }
      if (c.len == 0) c.requestDeadline = now + requestTimeout_;
      c.len += static_cast<size_t>(n);
    }
  }

  void answerBuffered(Client &c, Clock::time_point now, int &answered) {
    size_t begin = 0;
    while (c.fd >= 0 && c.len - begin >= kMbapBytes && answered < kMaxRequestsPerRound) {
      const uint8_t *adu = c.buf.data() + begin;
      const uint16_t protocol = be16(adu + 2), length = be16(adu + 4);
      if (protocol != 0 || length < 2 || length > kMaxAduBytes - 6) {
        s_.clientsBadFrames_.fetch_add(1, std::memory_order_relaxed);
        spdlog::warn("modbus: closing {}: not Modbus TCP (protocol id {}, length {})", c.peer, protocol, length);
        closeClient(c);
        return;
      }
      const size_t total = 6 + size_t{length};
      if (c.len - begin < total) break;
      answer(c, adu, total);
      ++answered;
      begin += total;
      c.idleDeadline = now + idleTimeout_;
      c.requestDeadline = now + requestTimeout_; // for whatever follows it in the buffer
    }
    if (c.fd < 0 || begin == 0) return;
    std::memmove(c.buf.data(), c.buf.data() + begin, c.len - begin);
    c.len -= begin;
  }

  void answer(Client &c, const uint8_t *adu, size_t total) {
    ModbusRequestHandler::Reply reply;
    const size_t n = handler_.handle({adu, total}, reply, c.peer);
    // Framing was checked by the caller, so there is always a reply. It goes out whole or the client is
    // closed: a client that does not read its replies is gone or broken.
    const ssize_t sent = n == 0 ? -1 : ::send(c.fd, reply.data(), n, MSG_NOSIGNAL | MSG_DONTWAIT);
    if (sent != static_cast<ssize_t>(n)) {
      spdlog::info("modbus: closing {}: reply not sent: {}", c.peer, sent < 0 ? errnoText(errno) : "partial write");
      closeClient(c);
    }
  }

  void acceptAll(Clock::time_point now) {
    for (int k = 0; k < kMaxAcceptsPerRound; ++k) {
      sockaddr_in addr{};
      socklen_t addrLen = sizeof addr;
      const int fd =
          ::accept4(s_.listenFd_, reinterpret_cast<sockaddr *>(&addr), &addrLen, SOCK_NONBLOCK | SOCK_CLOEXEC);
      if (fd < 0) {
        if (errno == EINTR || errno == ECONNABORTED) continue;
        if (errno == EAGAIN || errno == EWOULDBLOCK) return;
        spdlog::warn("modbus: accept: {}; not accepting for {} ms", errnoText(errno), kAcceptBackoff.count());
        acceptPausedUntil_ = now + kAcceptBackoff;
        return;
      }
      char host[INET_ADDRSTRLEN] = "?";
      ::inet_ntop(AF_INET, &addr.sin_addr, host, sizeof host);
      const uint32_t peer = ntohl(addr.sin_addr.s_addr);
      if (!s_.allow_.empty() &&
          std::none_of(s_.allow_.begin(), s_.allow_.end(), [peer](const Ipv4Net &n) { return n.matches(peer); })) {
        s_.clientsDenied_.fetch_add(1, std::memory_order_relaxed);
        spdlog::warn("modbus: refusing {}: not in modbus.allow", host);
        ::close(fd);
        continue;
      }
      if (clients_.size() >= static_cast<size_t>(s_.config_.maxClients)) {
        s_.clientsRefused_.fetch_add(1, std::memory_order_relaxed);
        spdlog::warn("modbus: refusing {}: {} clients already connected (modbus.max_clients)", host,
                     s_.config_.maxClients);
        ::close(fd);
        continue;
      }
      const int one = 1; // replies are single small segments: send them now
      (void)::setsockopt(fd, IPPROTO_TCP, TCP_NODELAY, &one, sizeof one);
      Client &c = clients_.emplace_back();
      c.fd = fd;
      std::snprintf(c.peer, sizeof c.peer, "%s:%u", host, unsigned{ntohs(addr.sin_port)});
      c.idleDeadline = now + idleTimeout_;
      s_.clientsAccepted_.fetch_add(1, std::memory_order_relaxed);
      s_.clientsConnected_.fetch_add(1, std::memory_order_relaxed);
    }
  }

  void closeClient(Client &c) {
    if (c.fd < 0) return;
    ::close(c.fd);
    c.fd = -1;
    s_.clientsConnected_.fetch_sub(1, std::memory_order_relaxed);
  }

  ModbusServer &s_;
  ModbusRequestHandler handler_;
  Clock::duration idleTimeout_{};
  Clock::duration requestTimeout_{};
  std::vector<Client> clients_;
  std::vector<pollfd> fds_;
  Clock::time_point acceptPausedUntil_{};
};

ModbusServer::ModbusServer(PlcHandler &handler, ModbusConfig config) : handler_(handler), config_(std::move(config)) {}

ModbusServer::~ModbusServer() { stop(); }

void ModbusServer::start() {
  if (running()) return;
  validateModbusConfig(config_);
  allow_.clear();
  for (const std::string &a : config_.allow) {
    Ipv4Net n;
    (void)parseIpv4Net(a, &n); // validated above
    allow_.push_back(n);
  }
  if (config_.maxClients < 1) throw ModbusError("modbus: max_clients must be at least 1");
  const std::string where = fmt::format("{}:{}", config_.bind, config_.port);

  modbus_t *ctx = modbus_new_tcp(config_.bind.c_str(), config_.port);
  if (!ctx) throw ModbusError(fmt::format("modbus {}: {}", where, modbus_strerror(errno)));
  auto fail = [&](const std::string &what, int err) {
    if (listenFd_ >= 0) ::close(listenFd_);
    if (wakeFd_ >= 0) ::close(wakeFd_);
    listenFd_ = wakeFd_ = -1;
    return ModbusError(fmt::format("modbus {}: {}: {}", where, what, errnoText(err)));
  };
  // libmodbus only opens the listening socket (its context keeps no socket of its own); requests are
  // framed and answered by the Loop and the ModbusRequestHandler.
  listenFd_ = modbus_tcp_listen(ctx, kListenBacklog);
  const int listenErr = errno;
  modbus_free(ctx);
  if (listenFd_ < 0) {
    ModbusError e = fail("listen", listenErr);
    if (listenErr == EADDRINUSE)
      throw ModbusError(fmt::format("modbus {}: the port is in use (another icid? set modbus.port)", where));
    throw e;
  }
  // Non-blocking: poll() may report a connection that is gone before accept() takes it.
  if (::fcntl(listenFd_, F_SETFL, ::fcntl(listenFd_, F_GETFL) | O_NONBLOCK) != 0) throw fail("fcntl", errno);
  sockaddr_in bound{};
  socklen_t boundLen = sizeof bound;
  if (::getsockname(listenFd_, reinterpret_cast<sockaddr *>(&bound), &boundLen) != 0) throw fail("getsockname", errno);
  port_ = ntohs(bound.sin_port);
  wakeFd_ = ::eventfd(0, EFD_NONBLOCK | EFD_CLOEXEC);
  if (wakeFd_ < 0) throw fail("eventfd", errno);

  requestCounters_.requests = requestCounters_.commandsAccepted = requestCounters_.writesRefused = 0;
  for (auto &e : requestCounters_.exceptions) e = 0;
  clientsAccepted_ = clientsRefused_ = clientsDenied_ = clientsTimedOut_ = clientsBadFrames_ = clientsConnected_ = 0;
  thread_ = std::thread([this] {
    pthread_setname_np(pthread_self(), "ici-modbus"); // shown by top -H, ps -L
    Loop(*this).run();
  });
  spdlog::info("modbus: listening on {}:{}{}", config_.bind, port(),
               allow_.empty() ? "" : fmt::format(" (clients from {} only)", fmt::join(config_.allow, ", ")));
}

void ModbusServer::stop() {
  if (thread_.joinable()) {
    const uint64_t one = 1;
    while (::write(wakeFd_, &one, sizeof one) < 0 && errno == EINTR) {
    }
    thread_.join();
  }
  if (listenFd_ >= 0) {
    ::close(listenFd_);
    listenFd_ = -1;
  }
  if (wakeFd_ >= 0) {
    ::close(wakeFd_);
    wakeFd_ = -1;
  }
}

ModbusServerStats ModbusServer::stats() const {
  ModbusServerStats s;
  const ModbusRequestCounters &r = requestCounters_;
  s.requests = r.requests.load(std::memory_order_relaxed);
  for (size_t i = 0; i < s.exceptions.size(); ++i) s.exceptions[i] = r.exceptions[i].load(std::memory_order_relaxed);
  s.commandsAccepted = r.commandsAccepted.load(std::memory_order_relaxed);
  s.writesRefused = r.writesRefused.load(std::memory_order_relaxed);
  s.clientsAccepted = clientsAccepted_.load(std::memory_order_relaxed);
  s.clientsRefused = clientsRefused_.load(std::memory_order_relaxed);
  s.clientsDenied = clientsDenied_.load(std::memory_order_relaxed);
  s.clientsTimedOut = clientsTimedOut_.load(std::memory_order_relaxed);
  s.clientsBadFrames = clientsBadFrames_.load(std::memory_order_relaxed);
  s.clientsConnected = clientsConnected_.load(std::memory_order_relaxed);
  return s;
}

std::string ModbusServer::statsJson() const {
  const ModbusServerStats s = stats();
  return fmt::format(R"({{"port":{},"requests":{},"exceptions":{{"1":{},"2":{},"3":{},"4":{}}},)"
                     R"("commands_accepted":{},"writes_refused":{},"clients_connected":{},"clients_accepted":{},)"
                     R"("clients_refused":{},"clients_denied":{},"clients_timed_out":{},"clients_bad_frames":{}}})",
                     port(), s.requests, s.exceptions[1], s.exceptions[2], s.exceptions[3], s.exceptions[4],
                     s.commandsAccepted, s.writesRefused, s.clientsConnected, s.clientsAccepted, s.clientsRefused,
                     s.clientsDenied, s.clientsTimedOut, s.clientsBadFrames);
}

} // namespace ici
