#pragma once
// ici-web's own configuration (docs/web.md): one YAML file read through the typed schema
// (config/schema.h), so an unknown key, a wrong type or a value out of range is refused with FILE:LINE
// and the key. Plain values; loaded once at start.

#include <optional>
#include <string>
#include <vector>

#include "config/schema.h"

namespace ici::web {

struct WebConfig {
  std::string bind = "127.0.0.1"; // numeric IPv4 or IPv6 address; never all interfaces unless asked
  int port = 8080;
  int ddsDomain = 0;
  std::string ddsConfig;         // Cyclone XML; "" = CYCLONEDDS_URI when set, else the built-in loopback XML
  std::string source;            // only this daemon's samples; "" = every daemon
  int tileDepth = 64;            // tiles the DDS reader buffers while ici-web is busy
  int maxClients = 8;            // live event streams (browsers) at once; more are refused with 503
  double clientDeadlineS = 10.0; // longest one read or write of a connection may wait; idle keep-alive
  int recentScans = 10;          // assembled scans kept on disk and listed
  std::string dataDir;           // where those scans are assembled; "" = $STATE_DIRECTORY, else /tmp/ici-web-<uid>
  double staleAfterS = 5.0;      // a daemon without Health for this long is shown as gone
  int maxTilePx = 128;           // live view: a tile is sent as every step-th cell, step = ceil(side / this)
  int maxLiveTiles = 4096;       // tiles of the running scan kept for a browser that joins late
};

void declareWebConfig(config::Schema &s, WebConfig *c);
// Cross-field checks (the bind address is a numeric address); throws config::ConfigError naming the key.
void validateWebConfig(const WebConfig &c);
// Loads FILE (or the defaults when nullopt) and applies "key=value" overrides. Throws ConfigError.
WebConfig loadWebConfig(const std::optional<std::string> &path, const std::vector<std::string> &overrides);
// The data directory a config resolves to.
std::string resolveDataDir(const WebConfig &c);

} // namespace ici::web
