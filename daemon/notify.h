#pragma once
// Telling systemd how the daemon is doing (DESIGN §6: Type=notify with a watchdog). A thin wrapper of
// libsystemd's sd_notify(3); libsystemd is included in notify.cpp only (STYLE.md habit 1).
//
// Every call is a no-op returning false when the process was not started with NOTIFY_SOCKET (a run
// from a shell, a test): the daemon calls it unconditionally. NOTIFY_SOCKET is looked at once, in the
// constructor.
// Thread-safety: thread-safe. The object holds no mutable state and sd_notify opens a fresh socket
// per call, so any thread may call any method, concurrently (e.g. the watchdog thread pings while the
// control thread updates the status). Under NotifyAccess=main every thread of the main process
// qualifies. Do not change the environment (setenv) while another thread is in a call.
// Each call is a few system calls and a small allocation: for state changes and watchdog pings,
// never on the per-frame path.

#include <chrono>
#include <optional>
#include <string_view>

namespace ici {

class Notifier {
public:
  Notifier();

  // Whether NOTIFY_SOCKET was set at construction (whether the calls below send anything).
  [[nodiscard]] bool enabled() const noexcept { return enabled_; }

  // Each returns true when the message was sent, false when disabled or sending failed (systemd
  // then never sees it; the caller may log, but there is nobody else to tell).
  bool ready() const;                        // READY=1: start-up done, serving
  bool status(std::string_view text) const;  // STATUS=text: one line for `systemctl status`
  bool readyWithStatus(std::string_view text) const; // both in one datagram
  bool watchdog() const;                     // WATCHDOG=1: the keep-alive ping
  bool stopping() const;                     // STOPPING=1: shutdown has begun
  // EXTEND_TIMEOUT_USEC: a slow start or stop asks for `extra` more before systemd gives up.
  bool extendTimeout(std::chrono::microseconds extra) const;

  // The watchdog timeout systemd enforces (WatchdogSec= of the unit, passed as WATCHDOG_USEC, and
  // meant for this process per WATCHDOG_PID), or nullopt when the watchdog is off. Ping at least
  // twice per interval (sd_watchdog_enabled(3)); watchdogPingPeriod() is that half.
  [[nodiscard]] static std::optional<std::chrono::microseconds> watchdogInterval();
  [[nodiscard]] static std::optional<std::chrono::microseconds> watchdogPingPeriod();

private:
  bool send(std::string_view message) const;

  bool enabled_;
};

} // namespace ici
