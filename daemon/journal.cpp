#include "daemon/journal.h"

#include <sys/uio.h>
#include <unistd.h>

#include <cstdlib>
#include <string>
#include <vector>

// The entries are the daemon's, not this wrapper's: no CODE_FILE/CODE_LINE/CODE_FUNC of journal.cpp.
#define SD_JOURNAL_SUPPRESS_LOCATION
#include <systemd/sd-journal.h>

namespace ici::journal {

namespace {

constexpr const char *kJournalSocket = "/run/systemd/journal/socket";

} // namespace

bool available() {
  static const bool there = [] {
    const char *stream = std::getenv("JOURNAL_STREAM");
    return (stream && *stream) || ::access(kJournalSocket, F_OK) == 0;
  }();
  return there;
}

bool send(int priority, std::string_view message, std::initializer_list<Field> fields) {
  if (!available()) return false;
  // Each iovec is one NAME=value item; values may hold any byte but a newline is kept out of MESSAGE
  // by the callers (one log line each), and sd_journal_sendv encodes the rest.
  std::vector<std::string> items;
  items.reserve(3 + fields.size());
  items.push_back("MESSAGE=" + std::string(message));
  items.push_back("PRIORITY=" + std::to_string(priority));
  items.emplace_back("SYSLOG_IDENTIFIER=icid");
  for (const Field &f : fields) items.push_back(std::string(f.name) + "=" + std::string(f.value));
  std::vector<iovec> iov(items.size());
  for (size_t i = 0; i < items.size(); ++i) iov[i] = {items[i].data(), items[i].size()};
  return sd_journal_sendv(iov.data(), static_cast<int>(iov.size())) == 0;
}

} // namespace ici::journal
