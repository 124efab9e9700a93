#include "tools/web/web_config.h"

#include <arpa/inet.h>
#include <unistd.h>

#include <cstdlib>

namespace ici::web {

using config::ConfigError;

void declareWebConfig(config::Schema &s, WebConfig *c) {
  s.text("bind", &c->bind, {},
         "address the HTTP server listens on (numeric IPv4 or IPv6); 0.0.0.0 or :: only when set here on purpose");
  s.integer("port", &c->port, 1, 65535, "TCP port of the HTTP server");
  s.integer("dds.domain", &c->ddsDomain, 0, 230, "DDS domain id (the daemon's dds.domain)");
  s.text("dds.config", &c->ddsConfig, {},
         "Cyclone DDS XML file; empty = CYCLONEDDS_URI when set, else the built-in loopback configuration");
  s.text("dds.source", &c->source, {}, "show only this daemon (its dds.source); empty = every daemon");
  s.integer("dds.tile_depth", &c->tileDepth, 1, 4096, "tiles the DDS reader buffers while ici-web is busy");
  s.integer("max_clients", &c->maxClients, 1, 256,
            "live event streams (browsers) served at once; one more is answered 503 at once");
  s.number("client_deadline_s", &c->clientDeadlineS, 0.1, 3600,
           "longest a connection's read or write may wait (a browser that stops reading is dropped after it), "
           "and how long an idle keep-alive connection is kept");
  s.integer("recent_scans", &c->recentScans, 1, 1000,
            "scans assembled from the bus kept on disk, listed with their previews and downloads");
  s.text("data_dir", &c->dataDir, {},
         "where the recent scans are assembled; empty = $STATE_DIRECTORY (systemd), else /tmp/ici-web-<uid>");
  s.number("stale_after_s", &c->staleAfterS, 0.1, 3600,
           "a daemon with no Health sample for this long is shown as gone");
  s.integer("live.max_tile_px", &c->maxTilePx, 8, 4096,
            "a live tile is sent as every step-th cell, step = ceil(tile side / this)");
  s.integer("live.max_tiles", &c->maxLiveTiles, 1, 1 << 18,
            "tiles of the running scan kept for a browser that connects mid-scan; later ones are only streamed");
}

void validateWebConfig(const WebConfig &c) {
  in6_addr a6{};
  in_addr a4{};
  if (inet_pton(AF_INET, c.bind.c_str(), &a4) != 1 && inet_pton(AF_INET6, c.bind.c_str(), &a6) != 1)
    throw ConfigError("bind: '" + c.bind + "' is not a numeric IPv4 or IPv6 address");
}

WebConfig loadWebConfig(const std::optional<std::string> &path, const std::vector<std::string> &overrides) {
  WebConfig c;
  config::Schema s;
  declareWebConfig(s, &c);
  YAML::Node root = path ? config::loadYamlFile(*path) : YAML::Node(YAML::NodeType::Map);
  s.load(root, path.value_or("(defaults)"));
  if (!overrides.empty()) {
    YAML::Node o(YAML::NodeType::Map);
    config::applyOverrides(o, overrides);
    s.load(o, "--set");
  }
  validateWebConfig(c);
  return c;
}

std::string resolveDataDir(const WebConfig &c) {
  if (!c.dataDir.empty()) return c.dataDir;
  if (const char *state = std::getenv("STATE_DIRECTORY"); state && *state) return state;
  return "/tmp/ici-web-" + std::to_string(getuid());
}

} // namespace ici::web
