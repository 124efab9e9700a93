#include "drivers/dds/dds_config.h"

#include <unistd.h>

#include <cctype>
#include <cstdlib>
#include <fstream>
#include <sstream>
#include <stdexcept>

#include "drivers/dds/loopback_xml.h" // generated from config/cyclonedds-loopback.xml

namespace ici {

using config::ConfigError;

void declareDdsConfig(config::Schema &s, DdsConfig *c, const std::string &prefix) {
  const std::string k = prefix.empty() ? "" : prefix + ".";
  s.boolean(k + "enabled", &c->enabled,
            "publish tiles, scan events and health over DDS (docs/dds.md); false = no DDS participant at all");
  s.integer(k + "domain", &c->domain, 0, 230, "DDS domain id");
  s.text(k + "config", &c->config, {},
         "Cyclone DDS XML file; empty = CYCLONEDDS_URI when set, else the built-in loopback configuration "
         "(config/cyclonedds-loopback.xml: lo only, no multicast, peers 127.0.0.1)");
  s.text(k + "source", &c->source, {}, "key of every sample, naming this daemon on the bus; empty = the host name");
  s.integer(k + "tile_history", &c->tileHistory, 1, 1024,
            "keep-last depth of the Tile writer: tiles kept for reliable repair to a reader that fell behind");
  s.integer(k + "queue", &c->queue, 1, 256,
            "tiles waiting for the publisher thread; when full the tile is not published (counted in health)");
  s.integer(k + "max_blocking_ms", &c->maxBlockingMs, 0, 1000,
            "longest one tile write may wait for a slow reader's acknowledgements before the tile is dropped");
  s.number(k + "health_period_s", &c->healthPeriodS, 0.05, 3600,
           "Health is published this often, and whenever the state changes");
  s.boolean(k + "ros2", &c->ros2,
            "also publish each tile for ROS 2 tools: sensor_msgs/msg/PointCloud2 (x, y, z in m, confidence, "
            "intensity) on rt/<ros2_prefix>/points and sensor_msgs/msg/Image on rt/<ros2_prefix>/height, "
            "/confidence (32FC1), /albedo (mono8) and /normals (32FC3), stamped with the acquisition time");
  s.text(k + "ros2_prefix", &c->ros2Prefix, {}, "ROS 2 namespace of the topics (without rt/ and slashes at the ends)");
  s.text(k + "ros2_frame_id", &c->ros2FrameId, {},
         "header.frame_id of the ROS 2 messages: the TF frame of the object grid (x along the camera's "
         "columns, y along transport, z up toward the camera; metres)");
}

void validateDdsConfig(const DdsConfig &c, const std::string &prefix) {
  const std::string k = prefix.empty() ? "" : prefix + ".";
  if (c.source.size() > 64) throw ConfigError(k + "source: '" + c.source + "' is longer than 64 characters");
  if (c.ros2Prefix.empty() || c.ros2Prefix.front() == '/' || c.ros2Prefix.back() == '/')
    throw ConfigError(k + "ros2_prefix: '" + c.ros2Prefix + "' (expected a name like icid or line1/icid)");
  for (char ch : c.ros2Prefix) {
    if (!(std::isalnum(static_cast<unsigned char>(ch)) || ch == '_' || ch == '/'))
      throw ConfigError(k + "ros2_prefix: '" + c.ros2Prefix + "' (expected letters, digits, _ and /)");
  }
  // tf2 refuses a frame id with a leading slash; ROS names are letters, digits, _ and / separators.
  const std::string &f = c.ros2FrameId;
  bool frameOk = !f.empty() && f.size() <= 64 && f.front() != '/' && f.back() != '/' &&
                 !std::isdigit(static_cast<unsigned char>(f.front()));
  for (size_t i = 0; frameOk && i < f.size(); ++i) {
    const auto ch = static_cast<unsigned char>(f[i]);
    frameOk = std::isalnum(ch) || ch == '_' || (ch == '/' && f[i + 1] != '/');
  }
  if (!frameOk)
    throw ConfigError(k + "ros2_frame_id: '" + f +
                      "' (expected a TF frame name like icid or line1/icid: letters, "
                      "digits, _ and single / separators, not starting with / or a digit, at most 64 characters)");
}

const std::string &loopbackDdsXml() {
  static const std::string xml(kLoopbackDdsXml);
  return xml;
}

DdsXml resolveDdsXml(const std::string &configPath) {
  if (!configPath.empty()) {
    std::ifstream in(configPath);
    if (!in) throw std::runtime_error("dds.config: cannot read " + configPath);
    std::stringstream text;
    text << in.rdbuf();
    return {text.str(), configPath};
  }
  if (const char *uri = std::getenv("CYCLONEDDS_URI"); uri && *uri) return {"", std::string("CYCLONEDDS_URI=") + uri};
  return {loopbackDdsXml(), "built-in loopback (config/cyclonedds-loopback.xml)"};
}

std::string defaultDdsSource() {
  char host[256] = {};
  if (::gethostname(host, sizeof host - 1) != 0 || host[0] == '\0') return "icid";
  std::string s(host);
  return s.size() > 64 ? s.substr(0, 64) : s;
}

} // namespace ici
