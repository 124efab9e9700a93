#include "drivers/plc/modbus_server.h"

#include <arpa/inet.h>
#include <netinet/in.h>
#include <sys/socket.h>
#include <unistd.h>

#include <algorithm>
#include <cerrno>
#include <chrono>
#include <system_error>

#include <modbus.h>
#include <fmt/ranges.h>
#include <spdlog/spdlog.h>

#include "drivers/net/socket_server.h"

namespace ici {
namespace {

constexpr size_t kMbapBytes = ModbusRequestHandler::kMbapBytes;
constexpr size_t kMaxAduBytes = ModbusRequestHandler::kMaxAduBytes;
constexpr int kListenBacklog = 64;

std::string errnoText(int err) { return std::error_code(err, std::generic_category()).message(); }

uint16_t be16(const uint8_t *p) { return static_cast<uint16_t>((p[0] << 8) | p[1]); }

net::SocketServerOptions socketOptions(const ModbusConfig &c) {
  net::SocketServerOptions o;
  o.logName = "modbus";
  o.threadName = "ici-modbus";
  net::SocketServerLimits &l = o.limits;
  l.maxClients = static_cast<size_t>(std::max(c.maxClients, 1)); // start() refuses less than 1
  l.idleTimeout = std::chrono::duration_cast<std::chrono::nanoseconds>(std::chrono::duration<double>(c.clientTimeoutS));
  l.requestTimeout = std::chrono::milliseconds(c.requestTimeoutMs);
  // So a client pipelining requests cannot starve the others.
  l.maxRequestsPerRound = 16;
  l.maxReadBytesPerRound = net::kUnlimited; // bounded by the buffer and the request budget
  l.maxInputBytes = 2 * kMaxAduBytes;
  // A reply goes out whole or the client is closed: a client that does not read its replies is gone or broken.
  l.maxHeldOutputBytes = 0;
  l.outputReserveBytes = kMaxAduBytes;
  return o;
}

} // namespace

// The Modbus TCP framing on the socket server: each client's byte stream cut into requests by their MBAP
// length fields, each answered by the one ModbusRequestHandler (the registers every client shares), and
// the allowlist. Runs on the socket server's thread.
class ModbusServer::Protocol : public net::SocketHandler {
public:
  explicit Protocol(ModbusServer &server) : s_(server) {}

  // The registers start afresh with every start().
  void reset() { handler_.emplace(s_.handler_, s_.requestCounters_, s_.config_.cpuTemperaturePath); }

  bool onAccept(const net::SocketPeer &peer) override {
    const auto &allow = s_.allow_;
    if (allow.empty() ||
        std::any_of(allow.begin(), allow.end(), [&](const Ipv4Net &n) { return n.matches(peer.ipv4); }))
      return true;
    s_.clientsDenied_.fetch_add(1, std::memory_order_relaxed);
    spdlog::warn("modbus: refusing {}: not in modbus.allow", peer.host);
    return false;
  }

  std::string onRefused(const net::SocketPeer &peer) override {
    spdlog::warn("modbus: refusing {}: {} clients already connected (modbus.max_clients)", peer.host,
                 s_.config_.maxClients);
    return {};
  }

  net::Consumed onData(net::SocketClient &c, std::span<const uint8_t> input) override {
    if (input.size() < kMbapBytes) return {};
    const uint16_t protocol = be16(input.data() + 2), length = be16(input.data() + 4);
    if (protocol != 0 || length < 2 || length > kMaxAduBytes - 6) {
      s_.clientsBadFrames_.fetch_add(1, std::memory_order_relaxed);
      spdlog::warn("modbus: closing {}: not Modbus TCP (protocol id {}, length {})", c.peer().name, protocol, length);
      c.close();
      return {};
    }
    const size_t total = 6 + size_t{length};
    if (input.size() < total) return {};
    ModbusRequestHandler::Reply reply;
    // Framing was checked above, so there is always a reply.
    const size_t n = handler_->handle(input.first(total), reply, c.peer().name);
    c.send(std::span<const uint8_t>(reply.data(), n));
    return {total, true};
  }

  void onClose(net::SocketClient &c, net::CloseReason why, int error) override {
    if (why == net::CloseReason::TimedOut)
      spdlog::info("modbus: closing {}: {}", c.peer().name,
                   c.bufferedBytes() > 0 ? "request not completed in time" : "idle");
    else if (why == net::CloseReason::SendFailed)
      spdlog::info("modbus: closing {}: reply not sent: {}", c.peer().name,
                   error != 0 ? errnoText(error) : "partial write");
  }

private:
  ModbusServer &s_;
  std::optional<ModbusRequestHandler> handler_;
};

ModbusServer::ModbusServer(PlcHandler &handler, ModbusConfig config)
    : handler_(handler), config_(std::move(config)), protocol_(std::make_unique<Protocol>(*this)),
      sockets_(std::make_unique<net::SocketServer>(*protocol_, socketOptions(config_))) {}

ModbusServer::~ModbusServer() { stop(); }

bool ModbusServer::running() const { return sockets_->running(); }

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
  // libmodbus only opens the listening socket (its context keeps no socket of its own); requests are
  // framed by the Protocol on the socket server and answered by the ModbusRequestHandler.
  const int listenFd = modbus_tcp_listen(ctx, kListenBacklog);
  const int listenErr = errno;
  modbus_free(ctx);
  if (listenFd < 0) {
    if (listenErr == EADDRINUSE)
      throw ModbusError(fmt::format("modbus {}: the port is in use (another icid? set modbus.port)", where));
    throw ModbusError(fmt::format("modbus {}: listen: {}", where, errnoText(listenErr)));
  }
  sockaddr_in bound{};
  socklen_t boundLen = sizeof bound;
  if (::getsockname(listenFd, reinterpret_cast<sockaddr *>(&bound), &boundLen) != 0) {
    const int err = errno;
    ::close(listenFd);
    throw ModbusError(fmt::format("modbus {}: getsockname: {}", where, errnoText(err)));
  }
  port_ = ntohs(bound.sin_port);

  requestCounters_.requests = requestCounters_.commandsAccepted = requestCounters_.writesRefused = 0;
  for (auto &e : requestCounters_.exceptions) e = 0;
  clientsDenied_ = clientsBadFrames_ = 0;
  protocol_->reset();
  try {
    sockets_->start(listenFd); // owns listenFd from here on, also when it throws
  } catch (const std::system_error &e) {
    throw ModbusError(fmt::format("modbus {}: {}", where, e.what()));
  }
  spdlog::info("modbus: listening on {}:{}{}", config_.bind, port(),
               allow_.empty() ? "" : fmt::format(" (clients from {} only)", fmt::join(config_.allow, ", ")));
}

void ModbusServer::stop() { sockets_->stop(); }

DeviceHealth ModbusServer::deviceHealth() const {
  if (!running()) return {false, "modbus: not serving"};
  const ModbusServerStats s = stats();
  return {true, "modbus " + config_.bind + ":" + std::to_string(port()) + ": " + std::to_string(s.clientsConnected) +
                    " client(s), " + std::to_string(s.requests) + " requests"};
}

ModbusServerStats ModbusServer::stats() const {
  ModbusServerStats s;
  const ModbusRequestCounters &r = requestCounters_;
  s.requests = r.requests.load(std::memory_order_relaxed);
  for (size_t i = 0; i < s.exceptions.size(); ++i) s.exceptions[i] = r.exceptions[i].load(std::memory_order_relaxed);
  s.commandsAccepted = r.commandsAccepted.load(std::memory_order_relaxed);
  s.writesRefused = r.writesRefused.load(std::memory_order_relaxed);
  const net::SocketServerStats n = sockets_->stats();
  s.clientsAccepted = n.accepted;
  s.clientsRefused = n.refused;
  s.clientsDenied = clientsDenied_.load(std::memory_order_relaxed);
  s.clientsTimedOut = n.timedOut;
  s.clientsBadFrames = clientsBadFrames_.load(std::memory_order_relaxed);
  s.clientsConnected = n.connected;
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
