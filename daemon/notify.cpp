#include "daemon/notify.h"

#include <cstdint>
#include <cstdlib>
#include <string>

#include <systemd/sd-daemon.h>

namespace ici {

namespace {

// The notify protocol is newline-separated KEY=VALUE lines: a newline inside the status text would
// start a line of its own (e.g. a forged READY=1 or MAINPID=). Control characters become spaces.
std::string oneLine(std::string_view text) {
  std::string line(text);
  for (char &c : line) {
    if (static_cast<unsigned char>(c) < 0x20 || c == 0x7f) {
      c = ' ';
    }
  }
  return line;
}

} // namespace

Notifier::Notifier() : enabled_(std::getenv("NOTIFY_SOCKET") != nullptr) {}

bool Notifier::send(std::string_view message) const {
  if (!enabled_) {
    return false;
  }
  const std::string text(message); // sd_notify wants a NUL-terminated string
  // unset_environment = 0: NOTIFY_SOCKET stays for the next call (and for other threads).
  return ::sd_notify(0, text.c_str()) > 0;
}

bool Notifier::ready() const { return send("READY=1"); }
bool Notifier::status(std::string_view text) const { return send("STATUS=" + oneLine(text)); }
bool Notifier::readyWithStatus(std::string_view text) const {
  return send("READY=1\nSTATUS=" + oneLine(text));
}
bool Notifier::watchdog() const { return send("WATCHDOG=1"); }
bool Notifier::stopping() const { return send("STOPPING=1"); }
bool Notifier::extendTimeout(std::chrono::microseconds extra) const {
  return send("EXTEND_TIMEOUT_USEC=" + std::to_string(extra.count() > 0 ? extra.count() : 0));
}

std::optional<std::chrono::microseconds> Notifier::watchdogInterval() {
  uint64_t usec = 0;
  // > 0: WATCHDOG_USEC is set and WATCHDOG_PID (if set) is us; 0: off or meant for another process;
  // < 0: malformed variables, which we treat as off too (systemd itself never sets them so).
  if (::sd_watchdog_enabled(0, &usec) <= 0 || usec == 0) {
    return std::nullopt;
  }
  return std::chrono::microseconds(static_cast<int64_t>(usec));
}

std::optional<std::chrono::microseconds> Notifier::watchdogPingPeriod() {
  const auto interval = watchdogInterval();
  if (!interval) {
    return std::nullopt;
  }
  return *interval / 2;
}

} // namespace ici
