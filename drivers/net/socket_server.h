#pragma once
// One poll loop for the daemon's stream-socket servers, the control socket (AF_UNIX, daemon/control) and
// Modbus TCP (drivers/plc). SocketServer owns its thread, the wake eventfd, the listening socket it is
// handed (bound and listening, any stream family), accept with back-off, the client table and its limit,
// each client's buffers and deadlines, the per-round budgets and every close; SocketServerLimits holds
// every number. The protocol is a SocketHandler: it frames what a client sent and queues the replies,
// and touches no socket.
//
// A round: poll() (until the earliest deadline; not at all while a client has requests left from a round
// whose budget ran out); then every ready client is served (held replies sent, buffered requests
// answered, more read, within the budgets), a client past its deadline closed, and last new connections
// accepted, so a slot freed in a round is free for a connection waiting in it.
//
// Threading. SocketServer is thread-bound to its owner (start(), stop(), the destructor). Its thread calls
// the SocketHandler, one call at a time, with a SocketClient valid for that call. stats() is thread-safe.

#include <atomic>
#include <chrono>
#include <cstddef>
#include <cstdint>
#include <limits>
#include <memory>
#include <span>
#include <string>
#include <string_view>
#include <thread>
#include <vector>

namespace ici::net {

inline constexpr size_t kUnlimited = std::numeric_limits<size_t>::max();

// Every timeout, limit and buffer size of a SocketServer, in one place.
struct SocketServerLimits {
  size_t maxClients = 16; // served at once; a further connection is refused (SocketHandler::onRefused)
  // A client without a request for this long (since it was accepted or its last request) is closed.
  std::chrono::nanoseconds idleTimeout = std::chrono::seconds(30);
  // A request begun (a byte of it received) must be complete within this, else the client is closed;
  // zero: no such limit, only idleTimeout.
  std::chrono::nanoseconds requestTimeout{0};
  // Fairness: what one client gets per round before the next is served. Requests left over are answered
  // in the next round, without waiting in poll().
  size_t maxRequestsPerRound = kUnlimited;
  size_t maxReadBytesPerRound = 16 * 1024;
  // Received and not yet consumed, per client: the largest request the protocol can frame must fit.
  size_t maxInputBytes = 16 * 1024;
  // Replies the client has not taken yet, kept for it: at this many it is neither read nor answered until
  // it takes some (the socket is polled for writing meanwhile). 0: nothing is kept: a reply that cannot be
  // sent whole at once closes the client (CloseReason::SendFailed).
  size_t maxHeldOutputBytes = 64 * 1024;
  size_t outputReserveBytes = 4096; // reserved per client, so replies up to this size allocate nothing
  int maxAcceptsPerRound = 64;
  // accept() failing for another reason than a connection that went away (EMFILE, ENFILE, ENOBUFS): the
  // listening socket stays readable, so it is left out of poll() this long instead of spinning on accept().
  std::chrono::milliseconds acceptBackoff{100};
};

// Who connected, from accept().
struct SocketPeer {
  static constexpr size_t kHostBytes = 16; // "255.255.255.255" and its NUL (INET_ADDRSTRLEN)
  static constexpr size_t kNameBytes = 24; // host, ':', port

  bool inet = false;          // AF_INET; otherwise a local (AF_UNIX) peer
  uint32_t ipv4 = 0;          // inet: host order
  uint16_t port = 0;          // inet
  char host[kHostBytes] = {}; // inet: "a.b.c.d"; else ""
  char name[kNameBytes] = {}; // "a.b.c.d:port", or "local": names the client in the log
};

// Why a client is closed (SocketHandler::onClose).
enum class CloseReason {
  PeerClosed,    // it finished sending (EOF) and has every reply; a request it left incomplete is dropped
  ReadFailed,    // recv() failed (error: errno), or poll() said the descriptor is invalid
  SendFailed,    // send() failed (error: errno), or a reply was only partly taken with maxHeldOutputBytes 0 (error 0)
  TimedOut,      // idleTimeout or requestTimeout passed (SocketClient::bufferedBytes() tells which kind)
  Protocol,      // the handler called SocketClient::close()
  HandlerFailed, // a handler call threw; the server logged it
  Stopped,       // SocketServer::stop()
};

// What onData made of the front of a client's input.
struct Consumed {
  size_t bytes = 0;     // taken from the front; 0: no complete frame there yet (wait for more bytes)
  bool request = false; // they were a request (answered or refused): restarts the idle timeout and counts
                        // against maxRequestsPerRound; false for bytes dropped without a reply
};

class SocketServer;

// One connected client, lent to the handler for the duration of a call. Owned by the SocketServer.
class SocketClient {
public:
  // Which of the server's maxClients slots this client has, stable while it is connected: an index into
  // whatever per-client state the handler keeps.
  [[nodiscard]] size_t slot() const { return slot_; }
  [[nodiscard]] const SocketPeer &peer() const { return peer_; }
  // Received bytes not yet consumed (a request begun, when the handler consumes every complete one).
  [[nodiscard]] size_t bufferedBytes() const { return inLen_; }
  // Queues a reply; the server sends it when the call returns. From onClose: a last word, sent once, best
  // effort, and only when nothing else is waiting for the client and it has not hung up.
  void send(std::span<const uint8_t> bytes);
  void send(std::string_view text);
  // Closes the client once the call returns (after sending what was queued before): CloseReason::Protocol.
  void close() { closeRequested_ = true; }

private:
  friend class SocketServer;

  [[nodiscard]] size_t heldBytes() const { return out_.size() - outSent_; }

  int fd_ = -1;
  size_t slot_ = 0;
  SocketPeer peer_;
  std::vector<uint8_t> in_; // maxInputBytes, sized once per slot
  size_t inLen_ = 0;
  std::vector<uint8_t> out_; // queued replies, sent up to outSent_
  size_t outSent_ = 0;
  std::chrono::steady_clock::time_point idleDeadline_;
  std::chrono::steady_clock::time_point requestDeadline_; // while inLen_ > 0 and requestTimeout is set

  bool peerDone_ = false;       // EOF read: close once the replies are out
  bool more_ = false;           // the round's request budget ran out with requests buffered
  bool closeRequested_ = false; // close() during a handler call
};

// The protocol. Called on the server's thread only, one call at a time. A call that throws closes the
// client it is about (CloseReason::HandlerFailed); the server goes on.
class SocketHandler {
public:
  virtual ~SocketHandler() = default;
  // A connection was accepted. false: close it at once, unserved (an allowlist; the handler logs and
  // counts it). Called before the client limit is checked.
  virtual bool onAccept(const SocketPeer &peer) = 0;
  // maxClients are served already, so this connection is closed at once (counted in stats().refused).
  // What this returns (may be empty) is sent to it first, best effort: a line saying why.
  virtual std::string onRefused(const SocketPeer &peer) = 0;
  // input: the client's buffered bytes, never empty. Frames the request at its front and answers it with
  // client.send(), or says there is no complete one yet. Called again with what is left, while the round's
  // budget lasts and the client takes its replies.
  virtual Consumed onData(SocketClient &client, std::span<const uint8_t> input) = 0;
  // The client is being closed, once for every client onAccept admitted. error: the errno of a failed
  // recv()/send(), else 0.
  virtual void onClose(SocketClient &client, CloseReason why, int error) = 0;
};

// Counters since start(); monotonic except connected.
struct SocketServerStats {
  uint64_t accepted = 0; // admitted and served
  uint64_t refused = 0;  // over maxClients
  uint64_t timedOut = 0; // idle or request timeout
  uint64_t connected = 0;
};

struct SocketServerOptions {
  std::string logName;    // prefixes the server's own log lines: "<logName>: accept: ..."
  std::string threadName; // the thread's name in top -H / ps -L (at most 15 characters)
  SocketServerLimits limits;
  // Read what a client sent but nobody read before closing it: closing a socket with unread bytes resets
  // the connection, so the peer's next read fails with ECONNRESET instead of seeing the replies and a
  // clean EOF (the control socket wants that for a client that spoke too early).
  bool drainOnClose = false;
};

class SocketServer {
public:
  // handler is borrowed: it must outlive the server (or at least its stop()).
  SocketServer(SocketHandler &handler, SocketServerOptions options);
  ~SocketServer(); // stop()
  SocketServer(const SocketServer &) = delete;
  SocketServer &operator=(const SocketServer &) = delete;

  // Takes listenFd (bound, listening; made non-blocking here) and starts the thread. Throws
  // std::system_error ("eventfd: ...") when it cannot, std::logic_error while running; listenFd is closed
  // then too.
  void start(int listenFd);
  // Wakes the thread, closes every client (CloseReason::Stopped) and the listening socket, joins.
  // Idempotent; returns promptly.
  void stop();

  [[nodiscard]] bool running() const { return thread_.joinable(); }
  [[nodiscard]] SocketServerStats stats() const;

private:
  class Loop;

  SocketHandler &handler_;
  SocketServerOptions options_;
  int listenFd_ = -1;
  int wakeFd_ = -1;            // eventfd: stop() writes it to end the thread's poll()
  std::unique_ptr<Loop> loop_; // built by start(), run by thread_
  std::thread thread_;

  std::atomic<uint64_t> accepted_{0};
  std::atomic<uint64_t> refused_{0};
  std::atomic<uint64_t> timedOut_{0};
  std::atomic<uint64_t> connected_{0};
};

} // namespace ici::net
