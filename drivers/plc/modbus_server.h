#pragma once
// The Modbus TCP server a PLC talks to (DESIGN §6, docs/modbus.md): icid is the server, the PLC the
// client. Holding registers carry commands, input registers report state and the last scan.
//
// Register map (0-based addresses, 32-bit values high word first; docs/modbus.md has the details):
//
//   holding 0      command, executed when written: 1 start, 2 stop, 3 abort, 4 reset
//   holding 1–2    part id (uint32), handed to start (the daemon latches it only when the start is accepted)
//   holding 3      recipe (config profile) index, checked with PlcHandler::recipeExists when written
//   input 0        state: 0 idle, 1 scanning, 2 processing, 3 fault
//   input 1        heartbeat: the server's own counter, +1 every 500 ms (wraps)
//   input 2        accepted commands (the daemon's count, every source; low 16 bits, wraps)
//   input 3        fault code (0 none)
//   input 4–5      part id of the current or last scan
//   input 6–7      frames acquired       ┐
//   input 8–9      frames dropped        ├ current or last scan, low 32 bits
//   input 10–11    tiles published       ┘
//   input 12       mean confidence ×1000 of the last scan
//   input 13       coverage ‰ of the last scan
//   -- the project's own --
//   input 14       verdict of the scan in 4–5: 0 none (also while it runs), 1 pass, 2 fail
//   input 15       camera connected: 0 / 1
//   input 16–17    daemon uptime, s
//   input 18–19    holding-register writes this server refused (illegal value, unknown recipe, wrong state)
//   input 20       result of the last holding-register write (PlcResult: 0 ok, else why it was refused)
//   input 21–22    scans completed
//   input 23       recipe of the current or last scan
//   input 24       CPU temperature ×10 °C (int16), 0x8000 when unreadable
//
// Exceptions: an unsupported function code (coils, discrete inputs, anything but 3, 4, 6, 16) → 01
// ILLEGAL FUNCTION; an address range outside the map → 02 ILLEGAL DATA ADDRESS; a bad quantity or a
// malformed request, a command value other than 1..4, an unknown recipe → 03 ILLEGAL DATA VALUE; a
// command the daemon rejects in its state → 04 SERVER DEVICE FAILURE with the reason in input 20.
// A write answered with an exception changes nothing: none of its registers is stored.
//
// Clients. Several at once (at most maxClients, a further one is accepted and closed at once), each
// with an idle timeout (no complete request for clientTimeoutS → closed) and a request timeout (a
// request begun must be complete within requestTimeoutMs → closed). A client sending bytes that are not
// Modbus TCP (protocol id ≠ 0, impossible length) is closed. Requests of one client are answered in
// order; no client waits on another, except for the PlcHandler call in progress. An allowlist of IPv4
// addresses / CIDRs limits who may connect; others are accepted and closed.
//
// Threading. ModbusServer is thread-bound to its owner (start(), stop(), the destructor); it runs one
// thread of its own (the socket server's, drivers/net/socket_server.h, which owns the sockets, the
// timeouts and the per-round budget), which calls the PlcHandler. stats() and port() are thread-safe.
// The server is off the frame path; it allocates nothing per request once clients are connected.

#include <array>
#include <atomic>
#include <chrono>
#include <cstdint>
#include <memory>
#include <optional>
#include <span>
#include <stdexcept>
#include <string>
#include <string_view>
#include <utility>
#include <vector>

#include "config/schema.h"
#include "drivers/device.h"

namespace ici {

namespace net {
class SocketServer;
}

namespace modbus_map {
constexpr uint16_t kHoldingCommand = 0;
constexpr uint16_t kHoldingPartIdHigh = 1;
constexpr uint16_t kHoldingPartIdLow = 2;
constexpr uint16_t kHoldingRecipe = 3;
constexpr uint16_t kHoldingCount = 4;

constexpr uint16_t kInputState = 0;
constexpr uint16_t kInputHeartbeat = 1;
constexpr uint16_t kInputAcceptedCommands = 2;
constexpr uint16_t kInputFaultCode = 3;
constexpr uint16_t kInputPartId = 4;          // 2 registers
constexpr uint16_t kInputFramesAcquired = 6;  // 2
constexpr uint16_t kInputFramesDropped = 8;   // 2
constexpr uint16_t kInputTilesPublished = 10; // 2
constexpr uint16_t kInputMeanConfidence = 12; // ×1000
constexpr uint16_t kInputCoverage = 13;       // ‰
constexpr uint16_t kInputVerdict = 14;
constexpr uint16_t kInputCameraConnected = 15;
constexpr uint16_t kInputUptime = 16;           // 2, s
constexpr uint16_t kInputRejectedWrites = 18;   // 2
constexpr uint16_t kInputLastResult = 20;
constexpr uint16_t kInputScansCompleted = 21;   // 2
constexpr uint16_t kInputRecipe = 23;
constexpr uint16_t kInputCpuTemperature = 24;   // ×10 °C, int16
constexpr uint16_t kInputCount = 25;

constexpr uint16_t kTemperatureUnknown = 0x8000;
} // namespace modbus_map

enum class PlcCommand : uint16_t { Start = 1, Stop = 2, Abort = 3, Reset = 4 };

// Why a holding-register write was refused (input register 20). Values are part of the public interface.
enum class PlcResult : uint16_t {
  Ok = 0,
  IllegalCommand = 1, // command value not 1..4 (exception 03)
  UnknownRecipe = 2,  // recipe index the daemon does not have (exception 03)
  WrongState = 3,     // the command does not fit the daemon's state, e.g. start while scanning (exception 04)
  Unavailable = 4,    // the daemon cannot do it now, e.g. start without a camera (exception 04)
  Internal = 5,       // the daemon failed while executing it (exception 04)
};

struct PlcCommandResult {
  PlcResult result = PlcResult::Ok;
  std::string error; // why, in words, for the log

  [[nodiscard]] bool ok() const { return result == PlcResult::Ok; }
  [[nodiscard]] static PlcCommandResult accepted() { return {}; }
  [[nodiscard]] static PlcCommandResult rejected(PlcResult why, std::string text = {}) {
    return {why, std::move(text)};
  }
};

// What the input registers show; the server adds the heartbeat, the rejected count, the last result
// and the CPU temperature itself.
struct PlcSnapshot {
  int state = 0;          // 0 idle, 1 scanning, 2 processing, 3 fault (DaemonState)
  uint64_t acceptedCommands = 0;
  uint16_t faultCode = 0; // FaultCode
  // Current scan while one runs, else the last one.
  uint32_t partId = 0;
  uint64_t framesAcquired = 0, framesDropped = 0, tilesPublished = 0;
  uint16_t meanConfidenceMilli = 0; // last finished scan
  uint16_t coveragePermille = 0;    // last finished scan
  uint16_t verdict = 0;             // of the scan in partId: 0 none (also while it runs), 1 pass, 2 fail
  bool cameraConnected = false;
  uint32_t uptimeS = 0;
  uint32_t scansCompleted = 0;
  uint16_t recipe = 0;
};

// Implemented by the daemon. Called from the server's own thread, one call at a time, so it must be
// thread-safe with respect to the daemon's other threads, and should return promptly: while it runs
// no Modbus client is served. An exception thrown by a command is answered as exception 04 with
// PlcResult::Internal; one thrown by snapshot() as exception 04.
class PlcHandler {
public:
  virtual ~PlcHandler() = default;
  // partId is holding 1–2 and recipe holding 3 as they are after the write that carries the command.
  virtual PlcCommandResult start(uint32_t partId, uint16_t recipe) = 0;
  virtual PlcCommandResult stop() = 0;
  virtual PlcCommandResult abort() = 0;
  virtual PlcCommandResult reset() = 0;
  virtual PlcSnapshot snapshot() = 0;
  [[nodiscard]] virtual bool recipeExists(uint16_t recipe) = 0;
};

// A Modbus server that cannot be set up: what() names the address and the cause.
class ModbusError : public std::runtime_error {
public:
  using std::runtime_error::runtime_error;
};

// Config keys modbus.* (docs/modbus.md, docs/config.md). Plain values.
struct ModbusConfig {
  bool enabled = true;            // read by the daemon (no server when false); ModbusServer ignores it
  std::string bind = "127.0.0.1"; // IPv4 address to listen on; 0.0.0.0 = every interface
  int port = 1502;                // 0 = any free port (tests; ModbusServer::port() tells which)
  std::vector<std::string> allow; // IPv4 addresses or CIDRs (10.0.0.0/8); empty = anyone
  int maxClients = 16;
  double clientTimeoutS = 60.0; // no complete request for this long → closed
  int requestTimeoutMs = 1000;  // a request begun must be complete within this
  std::string cpuTemperaturePath = "/sys/class/thermal/thermal_zone0/temp"; // millidegrees C
};

// Declares the keys under `prefix` ("modbus": modbus.enabled, modbus.bind, ...) bound to cfg;
// defaults are cfg's current values.
void declareModbusConfig(config::Schema &schema, ModbusConfig *cfg, const std::string &prefix = "modbus");
// Checks a schema cannot express (bind and allow entries are IPv4). Throws config::ConfigError naming the key.
void validateModbusConfig(const ModbusConfig &cfg, const std::string &prefix = "modbus");

// One allowlist entry; matches(a) for a host-order IPv4 address.
struct Ipv4Net {
  uint32_t address = 0; // host order, already masked
  uint32_t mask = 0;
  [[nodiscard]] bool matches(uint32_t a) const { return (a & mask) == address; }
};
// "a.b.c.d" or "a.b.c.d/n" (0 ≤ n ≤ 32); false for anything else.
[[nodiscard]] bool parseIpv4Net(const std::string &text, Ipv4Net *out);

// Counters since start(); monotonic except clientsConnected.
struct ModbusServerStats {
  uint64_t requests = 0;                  // complete requests answered (normally or with an exception)
  std::array<uint64_t, 5> exceptions{};   // [code] for codes 1..4; [0] unused
  uint64_t commandsAccepted = 0;          // command writes the daemon accepted
  uint64_t writesRefused = 0;             // holding writes answered with exception 03/04 (input 18–19)
  uint64_t clientsAccepted = 0;
  uint64_t clientsRefused = 0;  // over maxClients
  uint64_t clientsDenied = 0;   // not in the allowlist
  uint64_t clientsTimedOut = 0; // idle or request timeout
  uint64_t clientsBadFrames = 0; // closed for sending something that is not Modbus TCP
  uint64_t clientsConnected = 0;
};

// Counters of the request handler; updated on the server's thread, read from any (ModbusServer::stats()).
struct ModbusRequestCounters {
  std::atomic<uint64_t> requests{0};                // complete requests answered
  std::array<std::atomic<uint64_t>, 5> exceptions{}; // [code] for codes 1..4; [0] unused
  std::atomic<uint64_t> commandsAccepted{0};
  std::atomic<uint64_t> writesRefused{0};
};

// One Modbus TCP request turned into its reply with no socket involved: the register map, the checks and
// the PlcHandler calls described above. The server's thread feeds it every complete request of every
// client; the fuzz target (tests/fuzz/fuzz_modbus.cpp) and the unit tests call it directly. Thread-bound
// to its caller; allocates nothing per request.
class ModbusRequestHandler {
public:
  static constexpr size_t kMbapBytes = 7;          // transaction id, protocol id, length, unit id
  static constexpr size_t kMaxAduBytes = 7 + 253;  // MBAP + the largest PDU, for a request and a reply
  using Reply = std::array<uint8_t, kMaxAduBytes>;

  // handler and counters are borrowed. cpuTemperaturePath: input register 24's source; empty = none.
  ModbusRequestHandler(PlcHandler &handler, ModbusRequestCounters &counters, std::string cpuTemperaturePath);

  // request: one ADU, the MBAP header and the PDU its length field announces. Writes the reply to `reply`
  // and returns its length; 0 when the bytes are not one Modbus TCP request (shorter than a header and a
  // function code, protocol id ≠ 0, length field other than the bytes given): nothing to answer, and the
  // caller closes the connection. `peer` names the client in the log.
  [[nodiscard]] size_t handle(std::span<const uint8_t> request, Reply &reply, std::string_view peer = {});

private:
  size_t exception(const uint8_t *adu, uint8_t code, Reply &reply);
  size_t write(const uint8_t *adu, uint16_t address, const uint16_t *values, uint16_t count, Reply &reply,
               std::string_view peer);
  PlcCommandResult execute(PlcCommand command, uint32_t partId, uint16_t recipe);
  bool refreshInputs();
  uint16_t cpuTemperature(std::chrono::steady_clock::time_point now);

  PlcHandler &handler_;
  ModbusRequestCounters &counters_;
  std::string cpuTemperaturePath_;
  std::chrono::steady_clock::time_point started_;
  std::array<uint16_t, modbus_map::kHoldingCount> holding_{};
  std::array<uint16_t, modbus_map::kInputCount> input_{};
  PlcResult lastResult_ = PlcResult::Ok;
  std::optional<std::chrono::steady_clock::time_point> temperatureReadAt_;
  uint16_t temperature_ = modbus_map::kTemperatureUnknown;
};

// The Device lifecycle (drivers/device.h) of the PLC server: start() binds and serves, stop() closes every
// client and the listening socket; open() and close() have nothing to do.
class ModbusServer final : public Device {
public:
  // handler is borrowed: it must outlive the server (or at least its stop()).
  ModbusServer(PlcHandler &handler, ModbusConfig config);
  ~ModbusServer() override; // stop()

  // Listens and starts the thread. Throws ModbusError when the address is invalid or in use, or
  // config::ConfigError for an invalid allowlist.
  void start() override;
  // Closes every client and joins the thread. Idempotent; returns promptly.
  void stop() override;
  [[nodiscard]] DeviceHealth deviceHealth() const override;

  [[nodiscard]] bool running() const;
  [[nodiscard]] int port() const { return port_.load(std::memory_order_relaxed); } // the bound port
  [[nodiscard]] ModbusServerStats stats() const;
  // stats() as one JSON object ({"requests":..,"exceptions":{"1":..},..}) for the daemon's health.
  [[nodiscard]] std::string statsJson() const;

private:
  class Protocol; // the framing and the allowlist, plugged into the socket server

  PlcHandler &handler_;
  ModbusConfig config_;
  std::vector<Ipv4Net> allow_;
  std::atomic<int> port_{0};

  ModbusRequestCounters requestCounters_;
  std::atomic<uint64_t> clientsDenied_{0};
  std::atomic<uint64_t> clientsBadFrames_{0};
  // The poll loop, its thread and the clients' counters (drivers/net/socket_server.h).
  std::unique_ptr<Protocol> protocol_;
  std::unique_ptr<net::SocketServer> sockets_;
};

} // namespace ici
