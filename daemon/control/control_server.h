#pragma once
// The daemon's local control channel (DESIGN §6, docs/control.md): a line protocol on an AF_UNIX
// stream socket, spoken by ici-ctl and by anything that can write a line to a socket
// (`socat - UNIX-CONNECT:/run/icid/icid.sock`).
//
// Protocol. A request is one line of printable ASCII ending in '\n' (a '\r' before it is ignored), at
// most kMaxRequestBytes long, words separated by spaces or tabs:
//
//   start [PART_ID] [recipe=R]   PART_ID: decimal uint32; without it the daemon chooses (docs/control.md);
//                                R: recipe index (decimal uint16), without it recipe 0
//   stop | abort | reset | status | health
//
// Every request gets exactly one reply line, in request order: a JSON object whose first member is
// "ok":
//
//   {"ok":true}                                              start, stop, abort, reset accepted
//   {"ok":true,"state":"idle","scan_id":...}                 status / health: "ok" + the handler's members
//   {"ok":false,"error":"start: already scanning (state scanning)"}     rejected or bad request
//
// A line that is cut off by the client closing the connection is discarded, never executed (a
// crashed client must not start a scan with half a part id). A client is closed after idleTimeout
// without a complete request; at most maxClients are served at once, a further one gets an error line
// and is closed. Requests of one client are answered in order; clients never wait on each other.
//
// Threading. ControlServer is thread-bound to its owner (start(), stop(), the destructor); it runs one
// thread of its own (the socket server's, drivers/net/socket_server.h, which owns the sockets, the
// timeouts and the per-round budget), which calls the ControlHandler. stats() is thread-safe. The server
// is off the frame path: it allocates per request (strings), and nothing on it waits for a frame or a
// frame for it.

#include <sys/types.h>

#include <atomic>
#include <chrono>
#include <cstdint>
#include <filesystem>
#include <memory>
#include <optional>
#include <stdexcept>
#include <string>
#include <string_view>
#include <utility>

namespace ici {

namespace net {
class SocketServer;
}

// What a command came to. error says why it was rejected, in words, without the command name (the
// server prefixes it: "already scanning (state scanning)" → "start: already scanning (state scanning)").
struct CommandResult {
  bool ok = true;
  std::string error;

  [[nodiscard]] static CommandResult accepted() { return {true, {}}; }
  [[nodiscard]] static CommandResult rejected(std::string why) { return {false, std::move(why)}; }
};

// Implemented by the daemon. Called from the control server's own thread, one call at a time, so an
// implementation must be thread-safe with respect to the daemon's other threads (take its state lock,
// post to its command queue, read atomics) and should return promptly: while a handler call runs, no
// other control client is served. An exception thrown by a handler is answered as an error reply and
// logged; it does not stop the server.
class ControlHandler {
public:
  virtual ~ControlHandler() = default;
  virtual CommandResult start(std::optional<uint32_t> partId) = 0;
  // start with recipe=R. The default serves handlers without recipes: recipe 0 is start(partId), any
  // other is refused.
  virtual CommandResult startWithRecipe(std::optional<uint32_t> partId, uint16_t recipe) {
    if (recipe != 0) return CommandResult::rejected("no recipe " + std::to_string(recipe));
    return start(partId);
  }
  virtual CommandResult stop() = 0;
  virtual CommandResult abort() = 0;
  virtual CommandResult reset() = 0;
  // One complete JSON object ({"state":"idle",...}); its members are sent after "ok", so it must not
  // have an "ok" member of its own. Line breaks in it are sent as spaces.
  virtual std::string statusJson() = 0;
  virtual std::string healthJson() = 0;
};

// A control socket that cannot be set up: what() names the path and the cause.
class ControlError : public std::runtime_error {
public:
  using std::runtime_error::runtime_error;
};

struct ControlServerOptions {
  std::filesystem::path socketPath;                     // config key control.socket
  size_t maxClients = 16;                               // served at once; further ones are refused
  std::chrono::milliseconds idleTimeout{30'000};        // without a complete request → closed
  mode_t socketMode = 0660;                             // of the socket file, whatever the umask
};

// Counters since start(); monotonic.
struct ControlServerStats {
  uint64_t clientsAccepted = 0;
  uint64_t clientsRefused = 0;  // over maxClients
  uint64_t clientsTimedOut = 0; // closed after idleTimeout
  uint64_t requests = 0;        // complete request lines answered
  uint64_t badRequests = 0;     // answered with a protocol error (not a handler rejection)
};

class ControlServer {
public:
  static constexpr size_t kMaxRequestBytes = 4096; // one request line, without its '\n'

  // handler is borrowed: it must outlive the server (or at least its stop()).
  ControlServer(ControlHandler &handler, ControlServerOptions options);
  ~ControlServer(); // stop()
  ControlServer(const ControlServer &) = delete;
  ControlServer &operator=(const ControlServer &) = delete;

  // Creates the socket file and starts the thread. A socket file left by a daemon that died is
  // replaced; one that another process still listens on is not touched. Throws ControlError when the
  // directory is missing, the path is in use or is not a socket, or the socket cannot be created.
  void start();
  // Closes every client, joins the thread and removes the socket file. Idempotent; returns promptly.
  void stop();

  [[nodiscard]] bool running() const;
  [[nodiscard]] const std::filesystem::path &socketPath() const { return options_.socketPath; }
  [[nodiscard]] ControlServerStats stats() const;

private:
  class Protocol; // the line protocol, plugged into the socket server

  void removeSocketFile();

  ControlHandler &handler_;
  ControlServerOptions options_;
  bool listening_ = false; // start() created the socket file, so stop() removes it
  dev_t socketDev_ = 0;    // identity of the socket file we created, so stop() removes only our own
  ino_t socketIno_ = 0;

  std::atomic<uint64_t> requests_{0};
  std::atomic<uint64_t> badRequests_{0};
  // The poll loop, its thread and the clients' counters (drivers/net/socket_server.h).
  std::unique_ptr<Protocol> protocol_;
  std::unique_ptr<net::SocketServer> sockets_;
};

// Answers one request line (without its '\n') by calling the handler: the protocol above, without the
// socket. Used by the server's thread; public so that the protocol can be tested on its own.
// badRequest, when given, is set when the line was not a valid request.
[[nodiscard]] std::string answerRequest(ControlHandler &handler, std::string_view line, bool *badRequest = nullptr);

} // namespace ici
