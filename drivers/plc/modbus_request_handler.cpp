// The Modbus request handler (the register map, without a socket) and the modbus.* config keys:
// drivers/plc/modbus_server.h. The fuzz target (tests/fuzz) builds this file without the server.
#include "drivers/plc/modbus_server.h"

#include <arpa/inet.h>
#include <fcntl.h>
#include <netinet/in.h>
#include <unistd.h>

#include <algorithm>
#include <charconv>
#include <chrono>
#include <cmath>
#include <cstring>

#include <modbus.h>
#include <spdlog/spdlog.h>

namespace ici {
namespace {

using Clock = std::chrono::steady_clock;
namespace map = modbus_map;

constexpr size_t kMbapBytes = ModbusRequestHandler::kMbapBytes;
constexpr size_t kMaxAduBytes = ModbusRequestHandler::kMaxAduBytes;
constexpr auto kHeartbeatPeriod = std::chrono::milliseconds(500);
constexpr auto kTemperaturePeriod = std::chrono::seconds(1); // re-read the thermal zone at most this often
constexpr uint16_t kMaxReadRegisters = 125;                  // Modbus spec quantities
constexpr uint16_t kMaxWriteRegisters = 123;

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
    } else if ((hasRecipe || (hasCommand && command == uint16_t(PlcCommand::Start))) &&
               !handler_.recipeExists(recipe)) {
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

} // namespace ici
