#pragma once
// Structured journal entries for the daemon's scan and fault log lines (docs/daemon.md "Logs"): the same
// text as the console line, as MESSAGE, plus fields a person or a collector selects on (journalctl
// SCAN_ID=… PART_ID=… VERDICT=… FAULT=…). A thin wrapper of libsystemd's sd_journal_sendv(3); libsystemd
// is included in journal.cpp only (STYLE.md habit 1).
//
// journald is "there" when the process runs with JOURNAL_STREAM set (systemd connected its output to the
// journal) or the journal's socket /run/systemd/journal/socket exists; looked at once, on first use.
// Otherwise every call is a no-op returning false: the daemon calls it unconditionally.
// Thread-safety: thread-safe (each call is one datagram on libsystemd's socket). A few system calls and
// small allocations: for scan starts, verdicts and faults, never on the per-frame path.

#include <initializer_list>
#include <string_view>

namespace ici::journal {

struct Field {
  std::string_view name; // upper case, digits and _ (journal field names)
  std::string_view value;
};

// syslog priorities (the journal's PRIORITY field).
inline constexpr int kError = 3, kWarning = 4, kInfo = 6;

[[nodiscard]] bool available();

// One entry: MESSAGE=message, PRIORITY, SYSLOG_IDENTIFIER=icid and the fields. True when sent.
bool send(int priority, std::string_view message, std::initializer_list<Field> fields);

} // namespace ici::journal
